"""Nonlinear PCDS + loading-rig model: state layout, right-hand side, integrator.

The right-hand side implements the paper's eqs. (1)-(24) plus the loading rig of
Fig. 16, over three flat numpy arrays so that numba can compile it:

* ``x``: state vector, layout :data:`STATE_NAMES` (index constants ``X_*``);
* ``u``: input vector held over a control period, layout :data:`INPUT_NAMES`
  (``U_*``; already saturated by :mod:`plant_emulator.model.actuators`);
* ``p``: parameter vector, layout :data:`PVEC_NAMES` (``P_*``), made from
  :class:`~plant_emulator.model.params.PlantParams` by :func:`pack_params`.

Chamber oil is a state, not chamber pressure: ``N`` is the oil volume a chamber
holds, measured at zero gauge pressure (i.e. mass / reference density).  Every
flow is added to exactly one source and one sink node, so mass is conserved by
construction, and pressure follows from the fill ratio ``N / V`` through the bulk
modulus, with a smooth cavitation floor (see :func:`chamber_pressure`).  For a
blocked piston this is exactly ``dp/dt = beta_e Q / V`` (eqs. 21-22).

Every flow ``q_k`` of :data:`FLOW_NAMES` is also integrated into a state
``vol_<flow>_m3`` so that the chamber balances can be checked afterwards.

Friction on the three sliding contacts (motor + pump shaft, PCDS piston seal,
loading piston seal) is the LuGre bristle model of :mod:`plant_emulator.model.friction`
(stiction, Coulomb and Stribeck behaviour, no viscous damping at rest); each contact
adds one bristle state.  The pump's torque loss grows with the load pressure
(``pump.C_f``), and the bypass valves leak at null (``valve.x_null``).

All pressures are gauge pascal; all quantities SI.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from plant_emulator.model.friction import bristle_rate, stribeck_level
from plant_emulator.model.params import PlantParams
from hil_shared.protocol import command_limit_V

# --------------------------------------------------------------------------- flows
#: Every volume flow of the model, m^3/s, positive in the direction "source -> sink" given here.
FLOW_NAMES = (
    "pump_displacement",  # 0  chamber 2 -> chamber 1, D_p w (eqs. 6-7)
    "pump_internal_leak",  # 1  chamber 1 -> chamber 2, K_ip (p1 - p2) (eq. 8)
    "pump_external_leak1",  # 2  chamber 1 -> return (case drain), K_ep (p1 - p0) (eq. 9)
    "pump_external_leak2",  # 3  chamber 2 -> return (case drain), K_ep (p2 - p0) (eq. 10)
    "cylinder_internal_leak",  # 4  chamber 1 -> chamber 2, C_im (p1 - p2) (eqs. 21-22)
    "check_valve1",  # 5  tank -> chamber 1 (eq. 14)
    "check_valve2",  # 6  tank -> chamber 2 (eq. 15)
    "valve1_supply",  # 7  supply -> chamber 1, spool 1 open positive (eq. 18)
    "valve1_return",  # 8  chamber 1 -> return, spool 1 open negative (eq. 18)
    "valve2_supply",  # 9  supply -> chamber 2 (eq. 19)
    "valve2_return",  # 10 chamber 2 -> return (eq. 19)
    "relief1",  # 11 chamber 1 -> return
    "relief2",  # 12 chamber 2 -> return
    "tank_fill",  # 13 return reservoir -> tank (filling pump 4)
    "load_supply_a",  # 14 rig supply -> loading chamber a (rodless)
    "load_return_a",  # 15 loading chamber a -> return
    "load_supply_b",  # 16 rig supply -> loading chamber b (rod side)
    "load_return_b",  # 17 loading chamber b -> return
    "load_internal_leak",  # 18 loading chamber a -> loading chamber b
    "load_relief_a",  # 19 loading chamber a -> return
    "load_relief_b",  # 20 loading chamber b -> return
)
NQ = len(FLOW_NAMES)

#: (flow name, source node, sink node) for every flow; nodes "supply", "return",
#: "load_supply" are ideal pressure sources/sinks outside the state.
FLOW_ROUTES = (
    ("pump_displacement", "chamber2", "chamber1"),
    ("pump_internal_leak", "chamber1", "chamber2"),
    ("pump_external_leak1", "chamber1", "return"),
    ("pump_external_leak2", "chamber2", "return"),
    ("cylinder_internal_leak", "chamber1", "chamber2"),
    ("check_valve1", "tank", "chamber1"),
    ("check_valve2", "tank", "chamber2"),
    ("valve1_supply", "supply", "chamber1"),
    ("valve1_return", "chamber1", "return"),
    ("valve2_supply", "supply", "chamber2"),
    ("valve2_return", "chamber2", "return"),
    ("relief1", "chamber1", "return"),
    ("relief2", "chamber2", "return"),
    ("tank_fill", "return", "tank"),
    ("load_supply_a", "load_supply", "load_a"),
    ("load_return_a", "load_a", "return"),
    ("load_supply_b", "load_supply", "load_b"),
    ("load_return_b", "load_b", "return"),
    ("load_internal_leak", "load_a", "load_b"),
    ("load_relief_a", "load_a", "return"),
    ("load_relief_b", "load_b", "return"),
)

# --------------------------------------------------------------------------- states
_PHYSICAL_STATES = (
    "motor_current_A",  # armature current i (eq. 1)
    "current_pi_integral_V",  # integral part of the drive's current PI (K_PI, Fig. 3)
    "motor_speed_rad_s",  # w (eq. 4)
    "motor_angle_rad",  # shaft angle (for the encoder)
    "valve1_spool_m",  # x_v1 (eq. 17)
    "valve1_spool_velocity_m_s",
    "valve2_spool_m",  # x_v2 (eq. 17)
    "valve2_spool_velocity_m_s",
    "chamber1_oil_m3",  # oil held by the rodless side (cylinder + pipe + pump cavity), at 0 Pa gauge
    "chamber2_oil_m3",  # same, rod side
    "tank_oil_drawn_m3",  # net oil taken out of the pressurized tank (eq. 16 integral of q_tp)
    "piston_position_m",  # x_p, 0 = centred, + = extending (rodless chamber grows)
    "piston_velocity_m_s",
    "load_position_m",  # x_L, loading piston in the same axis and sign as x_p
    "load_velocity_m_s",
    "load_chamber_a_oil_m3",  # loading cylinder rodless chamber
    "load_chamber_b_oil_m3",  # loading cylinder rod chamber
    "load_valve_spool_m",
    "load_valve_spool_velocity_m_s",
    "load_pi_integral_m_s",  # integral of the rig's position error (m*s)
    "motor_bristle_rad",  # LuGre deflection of the shaft contacts (motor bearings, seal, pump gears)
    "piston_bristle_m",  # LuGre deflection of the PCDS piston and rod seals
    "load_bristle_m",  # LuGre deflection of the loading piston's seals
)
STATE_NAMES = _PHYSICAL_STATES + tuple(f"vol_{q}_m3" for q in FLOW_NAMES)
NX = len(STATE_NAMES)
(
    X_I, X_ZI, X_W, X_TH, X_XV1, X_VV1, X_XV2, X_VV2, X_N1, X_N2, X_VT,
    X_XP, X_VP, X_XL, X_VL, X_NLA, X_NLB, X_XVL, X_VVL, X_ZL,
    X_ZM, X_ZP, X_ZLD,
) = range(len(_PHYSICAL_STATES))  # fmt: skip
X_Q0 = len(_PHYSICAL_STATES)  # first flow integral

# --------------------------------------------------------------------------- inputs
INPUT_NAMES = (
    "current_ref_A",  # drive current reference K_V * U (already clipped to +-i_max)
    "valve1_spool_ref_m",  # spool reference K_a K_xv U_g (already clipped to +-x_max)
    "valve2_spool_ref_m",
    "load_position_ref_m",  # x_L reference of the rig's position loop
    "load_velocity_ref_m_s",  # its slope (for the rig's velocity feedforward)
    "current_limit_A",  # fault: drive torque limit / K_t (inf = none)
    "valve1_stuck",  # fault flag: 1 = spool 1 frozen where it is
    "valve2_stuck",
    "tank_lost",  # fault flag: 1 = tank vented to return pressure, no refill
)
NU = len(INPUT_NAMES)
U_IREF, U_XV1, U_XV2, U_XLREF, U_VLREF, U_ILIM, U_STUCK1, U_STUCK2, U_TANKLOST = range(NU)

# --------------------------------------------------------------------------- aux
_AUX_SCALARS = (
    "p1_Pa", "p2_Pa", "ptank_Pa", "pLa_Pa", "pLb_Pa",
    "V1_m3", "V2_m3", "VLa_m3", "VLb_m3",
    "force_N",  # A1 p1 - A2 p2 (eq. 24 F_g)
    "link_force_N",  # force carried by the mass-block link K(xp-xL) + B_p(vp-vL)
    "load_hydraulic_force_N",  # loading cylinder force on its piston, + along x
    "friction_N", "endstop_piston_N", "endstop_load_N",
    "current_ref_applied_A",  # after torque and speed limiting
    "armature_voltage_V", "motor_torque_Nm", "pump_torque_Nm",
    "load_valve_cmd_V",  # the rig controller's output
    "net_flow_chamber1_m3_s", "net_flow_chamber2_m3_s",
    "motor_friction_Nm",  # LuGre friction torque of motor + pump (incl. the pressure-dependent loss), opposing w
    "load_friction_N",  # LuGre seal friction of the loading piston
)  # fmt: skip
AUX_NAMES = _AUX_SCALARS + tuple(f"q_{q}_m3_s" for q in FLOW_NAMES)
NA = len(AUX_NAMES)
(
    A_P1, A_P2, A_PT, A_PLA, A_PLB, A_V1, A_V2, A_VLA, A_VLB, A_FORCE, A_FLINK, A_FLH,
    A_FRIC, A_STOPP, A_STOPL, A_IREF, A_UARM, A_TE, A_TP, A_ULV, A_QNET1, A_QNET2, A_TFRIC, A_FRICL,
) = range(len(_AUX_SCALARS))  # fmt: skip
A_Q0 = len(_AUX_SCALARS)

# --------------------------------------------------------------------------- parameters
PVEC_NAMES = (
    "beta_e", "p_floor", "p_knee",
    "Kt", "Ke", "R", "L", "J", "B_m", "i_max", "U_bus", "w_max", "w_band", "Kp_i", "Ki_i",
    "D_p", "K_ip", "K_ep",
    "A1", "A2", "stroke", "V01", "V02", "C_im", "p_relief", "K_relief",
    "m_t", "K", "B_p", "B_c", "F_f", "F_s", "v_s", "sigma0", "k_stop", "c_stop",
    "p_tank_set", "V_gas0", "kappa", "p_atm", "K_fill", "Q_fill_max",
    "K_cv", "p_crack", "p_cr_cv",
    "omega_v", "zeta_v", "x_max_v", "Kd_v", "p_s", "p_0", "p_cr_v", "x_null",
    "m_L", "B_cL", "F_fL", "F_sL", "V_dL", "C_imL", "p_sL", "p_reliefL",
    "omega_L", "zeta_L", "x_max_L", "Kd_L", "Kp_L", "Ki_L", "Kff_L",
    "T_c", "T_s", "w_s", "sigma0_m", "C_f", "rate_max",
    "supply_land", "tank_regulated",
)  # fmt: skip
NP = len(PVEC_NAMES)
(
    P_BETA, P_PFLOOR, P_PKNEE,
    P_KT, P_KE, P_R, P_L, P_J, P_BM, P_IMAX, P_UBUS, P_WMAX, P_WBAND, P_KPI, P_KII,
    P_DP, P_KIP, P_KEP,
    P_A1, P_A2, P_STROKE, P_V01, P_V02, P_CIM, P_PREL, P_KREL,
    P_MT, P_K, P_BP, P_BC, P_FF, P_FS, P_VS, P_SIG0, P_KSTOP, P_CSTOP,
    P_PTSET, P_VGAS0, P_KAPPA, P_PATM, P_KFILL, P_QFILLMAX,
    P_KCV, P_PCRACK, P_PCRCV,
    P_WV, P_ZV, P_XMAXV, P_KDV, P_PS, P_P0, P_PCRV, P_XNULL,
    P_ML, P_BCL, P_FFL, P_FSL, P_VDL, P_CIML, P_PSL, P_PRELL,
    P_WL, P_ZL, P_XMAXL, P_KDL, P_KPL, P_KIL, P_KFFL,
    P_TC, P_TS, P_WS, P_SIG0M, P_CF, P_RMAX,
    P_SUPPLY_LAND, P_TANKREG,
) = range(NP)  # fmt: skip

#: Full-scale command voltage of drive and valves (+-10 V; the DBC's CommandLimit).
U_FULL_SCALE_V = command_limit_V()


def pack_params(params: PlantParams) -> np.ndarray:
    """Model parameter vector (layout :data:`PVEC_NAMES`) from validated plant parameters.

    Derived values: ``Kd = Cd W sqrt(2/rho)`` (eq. 20), the dead volumes
    ``V0i = V_Pi + V_gi`` at the retracted end (eq. 23, so that the chamber volume
    is ``V0i + A_i (L/2 +- x_p)``), the cavitation floor in gauge pascal.
    """
    v = params.as_dict()
    kd_root = math.sqrt(2.0 / v["fluid.rho"])
    table = {
        "beta_e": v["fluid.beta_e"],
        "p_floor": v["fluid.p_cav_abs"] - v["fluid.p_atm"],
        "p_knee": v["fluid.p_cav_knee"],
        "Kt": v["motor.Kt"], "Ke": v["motor.Ke"], "R": v["motor.R"], "L": v["motor.L"],
        "J": v["motor.J"], "B_m": v["motor.B"], "i_max": v["motor.i_max"], "U_bus": v["motor.U_bus"],
        "w_max": v["motor.w_max"], "w_band": v["motor.w_band"], "Kp_i": v["drive.Kp_i"], "Ki_i": v["drive.Ki_i"],
        "D_p": v["pump.D_p"], "K_ip": v["pump.K_ip"], "K_ep": v["pump.K_ep"],
        "A1": v["cylinder.A1"], "A2": v["cylinder.A2"], "stroke": v["cylinder.stroke"],
        "V01": v["pump.V_P"] + v["cylinder.V_g1"], "V02": v["pump.V_P"] + v["cylinder.V_g2"],
        "C_im": v["cylinder.C_im"], "p_relief": v["cylinder.p_relief"], "K_relief": v["cylinder.K_relief"],
        "m_t": v["mass.m_t"], "K": v["mass.K"], "B_p": v["mass.B_p"], "B_c": v["mass.B_c"],
        "F_f": v["mass.F_f"], "F_s": v["mass.F_s"], "v_s": v["mass.v_s"], "sigma0": v["mass.sigma0"],
        "k_stop": v["endstop.k"], "c_stop": v["endstop.c"],
        "p_tank_set": v["tank.p_set"], "V_gas0": v["tank.V_gas0"], "kappa": v["tank.kappa"],
        "p_atm": v["fluid.p_atm"], "K_fill": v["tank.K_fill"], "Q_fill_max": v["tank.Q_fill_max"],
        "K_cv": v["check_valve.K_cv"], "p_crack": v["check_valve.p_crack"], "p_cr_cv": v["check_valve.p_cr"],
        "omega_v": v["valve.omega"], "zeta_v": v["valve.zeta"], "x_max_v": v["valve.x_max"],
        "Kd_v": v["valve.Cd"] * v["valve.W"] * kd_root, "p_s": v["valve.p_s"], "p_0": v["valve.p_0"],
        "p_cr_v": v["valve.p_cr"], "x_null": v["valve.x_null"],
        "m_L": v["loading.m_L"], "B_cL": v["loading.B_c"], "F_fL": v["loading.F_f"], "F_sL": v["loading.F_s"],
        "V_dL": v["loading.V_dead"],
        "C_imL": v["loading.C_im"], "p_sL": v["loading.p_s"], "p_reliefL": v["loading.p_relief"],
        "omega_L": v["loading.omega"], "zeta_L": v["loading.zeta"], "x_max_L": v["loading.x_max"],
        "Kd_L": v["valve.Cd"] * v["loading.W"] * kd_root,
        "Kp_L": v["loading.Kp"], "Ki_L": v["loading.Ki"], "Kff_L": v["loading.Kff"],
        "T_c": v["motor.T_c"], "T_s": v["motor.T_s"], "w_s": v["motor.w_s"], "sigma0_m": v["motor.sigma0"],
        "C_f": v["pump.C_f"], "rate_max": v["friction.rate_max"],
        "supply_land": v["valve.supply_land"], "tank_regulated": v["tank.regulated"],
    }  # fmt: skip
    return np.array([float(table[n]) for n in PVEC_NAMES], dtype=np.float64)


# --------------------------------------------------------------------------- elements
@njit(cache=True, inline="always")
def orifice(dp: float, p_cr: float) -> float:
    """Signed square-root law with a laminar region: ``dp / (dp^2 + p_cr^2)^(1/4)``.

    Equals ``sign(dp) sqrt(|dp|)`` for ``|dp| >> p_cr`` (eqs. 14-15, 18-19) and is
    linear with slope ``1/sqrt(p_cr)`` through zero: continuous, strictly monotone.
    Multiply by a flow coefficient (m^3/(s Pa^0.5)).
    """
    return dp / math.sqrt(math.sqrt(dp * dp + p_cr * p_cr))


@njit(cache=True, inline="always")
def chamber_pressure(oil: float, volume: float, beta: float, p_floor: float, knee: float) -> float:
    """Gauge pressure of a chamber of ``volume`` holding ``oil`` (m^3 at 0 Pa gauge).

    Linear bulk-modulus law ``beta (oil/volume - 1)`` (eqs. 21-22), passed through a
    softplus so that it never falls below the cavitation floor ``p_floor``: the
    effective bulk modulus falls smoothly to zero over ``knee`` above the floor
    (gas and vapour release), so a chamber that is emptied faster than it is filled
    cavitates instead of reaching unphysical negative pressures.
    """
    p_lin = beta * (oil / volume - 1.0)
    z = (p_lin - p_floor) / knee
    if z > 36.0:  # softplus(z) - z < 3e-16: skip exp/log1p in the normal range
        return p_lin
    return p_floor + knee * (max(z, 0.0) + math.log1p(math.exp(-abs(z))))


@njit(cache=True)
def oil_for_pressure(p: float, volume: float, beta: float, p_floor: float, knee: float) -> float:
    """Inverse of :func:`chamber_pressure` (``p`` must be above the floor)."""
    p_lin = p + knee * math.log1p(-math.exp(-(p - p_floor) / knee))
    return volume * (1.0 + p_lin / beta)


@njit(cache=True, inline="always")
def _metered(kd: float, opening: float, dp: float, p_cr: float) -> float:
    """Spool land flow ``kd * opening * orifice(dp)`` for ``opening >= 0`` (eqs. 18-19)."""
    if opening <= 0.0:
        return 0.0
    return kd * opening * orifice(dp, p_cr)


@njit(cache=True, inline="always")
def land_opening(x: float, x_null: float) -> float:
    """Effective opening of a metering land at spool position ``x`` (``x > 0`` opens it), with null leakage.

    ``(x + sqrt(x^2 + 4 x_null^2)) / 2``: the radial clearance of a zero-lapped spool
    passes as much as an opening ``x_null`` at null, the leakage falls off as
    ``x_null^2 / |x|`` as the land covers more, and an open land tends to ``x``.
    Smooth and increasing; ``x_null = 0`` is the ideal valve, ``max(x, 0)``.
    """
    if x_null <= 0.0:
        return x if x > 0.0 else 0.0
    return 0.5 * (x + math.sqrt(x * x + 4.0 * x_null * x_null))


@njit(cache=True, inline="always")
def _check_valve(k: float, dp_over_crack: float, p_cr: float) -> float:
    """One-way valve (eqs. 14-15): ``k orifice(dp - p_crack)`` when positive, else closed.

    Continuous at the cracking point (the laminar orifice law is zero there).
    """
    if dp_over_crack <= 0.0:
        return 0.0
    return k * orifice(dp_over_crack, p_cr)


@njit(cache=True, inline="always")
def _clip(v: float, lo: float, hi: float) -> float:
    return min(max(v, lo), hi)


@njit(cache=True, inline="always")
def _end_stop(pos: float, vel: float, half: float, k: float, c: float) -> float:
    """One-sided stiff spring-damper at +-half; pushes only, never pulls."""
    if pos > half:
        return -max(k * (pos - half) + c * vel, 0.0)
    if pos < -half:
        return max(k * (-half - pos) - c * vel, 0.0)
    return 0.0


# --------------------------------------------------------------------------- rhs
@njit(cache=True)
def evaluate(x: np.ndarray, u: np.ndarray, p: np.ndarray, dx: np.ndarray, aux: np.ndarray) -> None:
    """Fill ``dx`` (time derivative of ``x``) and ``aux`` (pressures, forces, flows).

    In-place kernel behind :func:`rhs`; the integrator calls it without allocating.
    """
    beta = p[P_BETA]
    pf = p[P_PFLOOR]
    knee = p[P_PKNEE]
    A1 = p[P_A1]
    A2 = p[P_A2]
    half = 0.5 * p[P_STROKE]
    p0 = p[P_P0]

    # ---- volumes and pressures (eqs. 21-23; loading cylinder mounted opposite)
    xp = x[X_XP]
    vp = x[X_VP]
    xl = x[X_XL]
    vl = x[X_VL]
    V1 = max(p[P_V01] + A1 * (half + xp), 1e-9)
    V2 = max(p[P_V02] + A2 * (half - xp), 1e-9)
    VLa = max(p[P_VDL] + A1 * (half - xl), 1e-9)
    VLb = max(p[P_VDL] + A2 * (half + xl), 1e-9)
    p1 = chamber_pressure(x[X_N1], V1, beta, pf, knee)
    p2 = chamber_pressure(x[X_N2], V2, beta, pf, knee)
    pLa = chamber_pressure(x[X_NLA], VLa, beta, pf, knee)
    pLb = chamber_pressure(x[X_NLB], VLb, beta, pf, knee)

    # ---- pressurized tank as gas accumulator (eq. 16), held by the filling pump
    vgas = max(p[P_VGAS0] + x[X_VT], 1e-3 * p[P_VGAS0])
    tank_lost = u[U_TANKLOST] > 0.5
    if tank_lost:
        pt = p0
        q_fill = 0.0
    elif p[P_TANKREG] > 0.5:  # the paper's rig: the tank is held at p_set (refill balances the draw below)
        pt = p[P_PTSET]
        q_fill = -1.0  # set to the check valves' draw once it is known
    else:
        pt = (p[P_PTSET] + p[P_PATM]) * (p[P_VGAS0] / vgas) ** p[P_KAPPA] - p[P_PATM]
        q_fill = _clip(p[P_KFILL] * (p[P_PTSET] - pt), 0.0, p[P_QFILLMAX])

    # ---- servo motor in torque mode (eqs. 1-4, Fig. 3)
    i = x[X_I]
    w = x[X_W]
    i_lim = min(p[P_IMAX], u[U_ILIM])
    wb = p[P_WBAND]
    up = i_lim * _clip(1.0 - (w - p[P_WMAX]) / wb, -1.0, 1.0)  # drive speed limit
    lo = -i_lim * _clip(1.0 - (-w - p[P_WMAX]) / wb, -1.0, 1.0)
    i_ref = _clip(_clip(u[U_IREF], -i_lim, i_lim), lo, up)
    e_i = i_ref - i
    v_un = p[P_KPI] * e_i + x[X_ZI]
    ubus = p[P_UBUS]
    u_arm = _clip(v_un, -ubus, ubus)
    windup = (v_un > ubus and e_i > 0.0) or (v_un < -ubus and e_i < 0.0)
    dx[X_ZI] = 0.0 if windup else p[P_KII] * e_i
    dx[X_I] = (u_arm - p[P_R] * i - p[P_KE] * w) / p[P_L]  # eqs. 1-2
    t_e = p[P_KT] * i  # eq. 3
    dp12 = p1 - p2
    t_pump = p[P_DP] * dp12
    # friction of motor bearings, shaft seal and pump gears (not in the paper's eq. 4, which has
    # only B w): LuGre with a Stribeck curve; the pump's Coulomb part grows with the load pressure
    # (torque loss C_f D_p |p1 - p2|, the Coulomb term of Wilson's pump loss model)
    g_m = stribeck_level(w, p[P_TC], p[P_TS], p[P_WS]) + p[P_CF] * p[P_DP] * abs(dp12)
    dx[X_ZM] = bristle_rate(w, x[X_ZM], g_m, p[P_SIG0M], p[P_RMAX])
    t_fric = p[P_SIG0M] * x[X_ZM]
    dx[X_W] = (t_e - p[P_BM] * w - t_fric - t_pump) / p[P_J]  # eq. 4 + friction torque
    dx[X_TH] = w

    # ---- bypass servo valves, 2nd-order spool (eq. 17); stroke limited in the flow law
    wv = p[P_WV]
    zv = p[P_ZV]
    xmax = p[P_XMAXV]
    if u[U_STUCK1] > 0.5:
        dx[X_XV1] = 0.0
        dx[X_VV1] = 0.0
    else:
        dx[X_XV1] = x[X_VV1]
        dx[X_VV1] = wv * wv * (u[U_XV1] - x[X_XV1]) - 2.0 * zv * wv * x[X_VV1]
    if u[U_STUCK2] > 0.5:
        dx[X_XV2] = 0.0
        dx[X_VV2] = 0.0
    else:
        dx[X_XV2] = x[X_VV2]
        dx[X_VV2] = wv * wv * (u[U_XV2] - x[X_XV2]) - 2.0 * zv * wv * x[X_VV2]
    xv1 = _clip(x[X_XV1], -xmax, xmax)
    xv2 = _clip(x[X_XV2], -xmax, xmax)
    kd = p[P_KDV]
    pcr = p[P_PCRV]
    ps = p[P_PS]
    xn = p[P_XNULL]

    # ---- flows (eqs. 6-15, 18-19); see FLOW_ROUTES for source and sink of each
    q = aux[A_Q0 : A_Q0 + NQ]
    q[0] = p[P_DP] * w  # eqs. 6-7 ideal displacement
    q[1] = p[P_KIP] * (p1 - p2)  # eq. 8
    q[2] = p[P_KEP] * (p1 - p0)  # eq. 9
    q[3] = p[P_KEP] * (p2 - p0)  # eq. 10
    q[4] = p[P_CIM] * (p1 - p2)  # eqs. 21-22 C_im
    kcv = p[P_KCV]
    q[5] = _check_valve(kcv, pt - p1 - p[P_PCRACK], p[P_PCRCV])  # eq. 14 (opens on pressure, not on w)
    q[6] = _check_valve(kcv, pt - p2 - p[P_PCRACK], p[P_PCRCV])  # eq. 15
    sl = p[P_SUPPLY_LAND]  # 0 on the paper's drain-only valves: the supply land is blocked
    q[7] = sl * _metered(kd, land_opening(xv1, xn), ps - p1, pcr)  # eq. 18, x_v1 > 0 (+ null leakage)
    q[8] = _metered(kd, land_opening(-xv1, xn), p1 - p0, pcr)  # eq. 18, x_v1 < 0
    q[9] = sl * _metered(kd, land_opening(xv2, xn), ps - p2, pcr)  # eq. 19, x_v2 > 0
    q[10] = _metered(kd, land_opening(-xv2, xn), p2 - p0, pcr)  # eq. 19, x_v2 < 0
    q[11] = p[P_KREL] * max(p1 - p[P_PREL], 0.0)
    q[12] = p[P_KREL] * max(p2 - p[P_PREL], 0.0)
    q[13] = q_fill if q_fill >= 0.0 else q[5] + q[6]  # a regulated tank is refilled as fast as it is drawn

    # ---- loading rig: valve-controlled cylinder under PI + feedforward position control
    e_l = u[U_XLREF] - xl
    u_lv_un = p[P_KPL] * e_l + p[P_KIL] * x[X_ZL] + p[P_KFFL] * u[U_VLREF]
    u_lv = _clip(u_lv_un, -U_FULL_SCALE_V, U_FULL_SCALE_V)
    lwind = (u_lv_un > U_FULL_SCALE_V and e_l > 0.0) or (u_lv_un < -U_FULL_SCALE_V and e_l < 0.0)
    dx[X_ZL] = 0.0 if lwind else e_l
    wl = p[P_WL]
    xmaxl = p[P_XMAXL]
    dx[X_XVL] = x[X_VVL]
    dx[X_VVL] = wl * wl * (xmaxl * u_lv / U_FULL_SCALE_V - x[X_XVL]) - 2.0 * p[P_ZL] * wl * x[X_VVL]
    xvl = _clip(x[X_XVL], -xmaxl, xmaxl)
    kdl = p[P_KDL]
    psl = p[P_PSL]
    # spool > 0: supply -> rod side b, a -> return: the loading piston moves towards +x
    q[14] = _metered(kdl, -xvl, psl - pLa, pcr)
    q[15] = _metered(kdl, xvl, pLa - p0, pcr)
    q[16] = _metered(kdl, xvl, psl - pLb, pcr)
    q[17] = _metered(kdl, -xvl, pLb - p0, pcr)
    q[18] = p[P_CIML] * (pLa - pLb)
    q[19] = p[P_KREL] * max(pLa - p[P_PRELL], 0.0)
    q[20] = p[P_KREL] * max(pLb - p[P_PRELL], 0.0)

    # ---- node balances (eqs. 11-13, 21-22 in mass form)
    qn1 = q[0] - q[1] - q[2] - q[4] + q[5] + q[7] - q[8] - q[11]
    qn2 = -q[0] + q[1] - q[3] + q[4] + q[6] + q[9] - q[10] - q[12]
    dx[X_N1] = qn1
    dx[X_N2] = qn2
    dx[X_VT] = q[5] + q[6] - q[13]  # eq. 13 out of the tank, minus refill
    dx[X_NLA] = q[14] - q[15] - q[18] - q[19]
    dx[X_NLB] = q[16] - q[17] + q[18] - q[20]
    for k in range(NQ):
        dx[X_Q0 + k] = q[k]

    # ---- mechanics (eq. 24 with the loading piston as a second body)
    f_g = A1 * p1 - A2 * p2
    f_link = p[P_K] * (xp - xl) + p[P_BP] * (vp - vl)
    # seal friction (eq. 24 F_f), LuGre; the loading cylinder has seals of the same type (v_s, sigma0)
    sig0 = p[P_SIG0]
    rmax = p[P_RMAX]
    dx[X_ZP] = bristle_rate(vp, x[X_ZP], stribeck_level(vp, p[P_FF], p[P_FS], p[P_VS]), sig0, rmax)
    dx[X_ZLD] = bristle_rate(vl, x[X_ZLD], stribeck_level(vl, p[P_FFL], p[P_FSL], p[P_VS]), sig0, rmax)
    f_fric = sig0 * x[X_ZP]
    f_fric_l = sig0 * x[X_ZLD]
    f_stop_p = _end_stop(xp, vp, half, p[P_KSTOP], p[P_CSTOP])
    f_lh = -(A1 * pLa - A2 * pLb)  # loading cylinder faces the PCDS: its extension is -x
    f_stop_l = _end_stop(xl, vl, half, p[P_KSTOP], p[P_CSTOP])
    dx[X_XP] = vp
    dx[X_VP] = (f_g - f_link - f_fric - p[P_BC] * vp + f_stop_p) / p[P_MT]
    dx[X_XL] = vl
    dx[X_VL] = (f_link + f_lh - f_fric_l - p[P_BCL] * vl + f_stop_l) / p[P_ML]

    aux[A_P1] = p1
    aux[A_P2] = p2
    aux[A_PT] = pt
    aux[A_PLA] = pLa
    aux[A_PLB] = pLb
    aux[A_V1] = V1
    aux[A_V2] = V2
    aux[A_VLA] = VLa
    aux[A_VLB] = VLb
    aux[A_FORCE] = f_g
    aux[A_FLINK] = f_link
    aux[A_FLH] = f_lh
    aux[A_FRIC] = f_fric
    aux[A_STOPP] = f_stop_p
    aux[A_STOPL] = f_stop_l
    aux[A_IREF] = i_ref
    aux[A_UARM] = u_arm
    aux[A_TE] = t_e
    aux[A_TP] = t_pump
    aux[A_ULV] = u_lv
    aux[A_QNET1] = qn1
    aux[A_QNET2] = qn2
    aux[A_TFRIC] = t_fric
    aux[A_FRICL] = f_fric_l


@njit(cache=True)
def rhs(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Pure right-hand side ``dx/dt = f(x, u, p)`` of the whole plant (eqs. 1-24)."""
    dx = np.empty(NX)
    aux = np.empty(NA)
    evaluate(x, u, p, dx, aux)
    return dx


@njit(cache=True)
def auxiliary(x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Derived quantities at ``x`` (layout :data:`AUX_NAMES`)."""
    dx = np.empty(NX)
    aux = np.empty(NA)
    evaluate(x, u, p, dx, aux)
    return aux


def rhs_ivp(t: float, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``solve_ivp``-compatible wrapper: ``solve_ivp(rhs_ivp, span, x0, args=(u, p))``."""
    return rhs(np.ascontiguousarray(x, dtype=np.float64), u, p)


# --------------------------------------------------------------------------- integrator
@njit(cache=True)
def advance(x: np.ndarray, u: np.ndarray, p: np.ndarray, dt: float, n: int, work: np.ndarray, aux: np.ndarray) -> bool:
    """Advance ``x`` in place by ``n`` classical RK4 steps of ``dt`` with ``u`` held.

    ``work`` is a preallocated ``(5, NX)`` scratch array.  On return ``aux`` holds
    the derived quantities at the final state.  No allocation, fixed operation
    order: the same inputs give the same trajectory bit for bit.  Returns False
    if any state became non-finite (numerical divergence).
    """
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xt = work[4]
    nx = x.shape[0]
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for _ in range(n):
        evaluate(x, u, p, k1, aux)
        for j in range(nx):
            xt[j] = x[j] + h2 * k1[j]
        evaluate(xt, u, p, k2, aux)
        for j in range(nx):
            xt[j] = x[j] + h2 * k2[j]
        evaluate(xt, u, p, k3, aux)
        for j in range(nx):
            xt[j] = x[j] + dt * k3[j]
        evaluate(xt, u, p, k4, aux)
        for j in range(nx):
            x[j] += h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    evaluate(x, u, p, k1, aux)
    for j in range(nx):
        if not math.isfinite(x[j]):
            return False
    return True


@njit(cache=True)
def simulate(
    x: np.ndarray, inputs: np.ndarray, p: np.ndarray, dt: float, n: int, record: np.ndarray
) -> None:
    """Run ``inputs.shape[0]`` control periods (row k of ``inputs`` held in period k).

    ``record[k]`` receives the aux vector at the end of period k.  Used by the
    benchmark and by batch studies; the emulator process uses :class:`Plant`.
    """
    work = np.empty((5, x.shape[0]))
    aux = np.empty(NA)
    for k in range(inputs.shape[0]):
        advance(x, inputs[k], p, dt, n, work, aux)
        for j in range(NA):
            record[k, j] = aux[j]


def rk4_stability_dt(x: np.ndarray, u: np.ndarray, p: np.ndarray, rel: float = 1e-7) -> tuple[float, np.ndarray]:
    """Largest stable RK4 step at operating point ``(x, u)`` from a finite-difference Jacobian.

    Returns ``(dt_max, eigenvalues)``; ``dt_max = 2.78 / max|lambda|`` (the real-axis
    limit of classical RK4, conservative for the lightly damped complex modes too).
    Only the physical states are perturbed (the flow integrals do not feed back).
    """
    n = X_Q0
    jac = np.empty((n, n))
    f0 = rhs(x, u, p)[:n]
    for j in range(n):
        h = rel * max(abs(x[j]), 1e-6)
        xp = x.copy()
        xp[j] += h
        jac[:, j] = (rhs(xp, u, p)[:n] - f0) / h
    lam = np.linalg.eigvals(jac)
    return 2.78 / float(np.max(np.abs(lam))), lam
