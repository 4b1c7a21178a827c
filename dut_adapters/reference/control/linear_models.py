"""The paper's linear PCDS models as continuous ``scipy.signal.TransferFunction`` objects.

Every function takes a :class:`LinearParams` (SI units, linearised at one
operating point) and returns a transfer function with coefficients computed in
plain numpy (highest power of ``s`` first, as scipy expects).  The formulas were
re-derived from the component equations of the paper (eqs. 1-4 motor, 6-10
pump, 17-20 valve, 21-24 cylinder and load) because several printed ones carry
typos; ``docs/controllers.md`` lists every difference.  Summary:

Sign conventions (used by the plant, the DUT and these models alike)
    * positive drive voltage -> positive motor speed -> the pump moves oil from
      chamber 2 (rod side) into chamber 1 (rodless side) -> force rises;
    * positive valve voltage -> positive spool -> the valve SUPPLIES its chamber
      from ``p_s`` (eqs. 18-19 as printed); negative drains it to ``p_0``;
    * ``x_p`` and ``x_L`` are positive in the extension direction;
      ``F = A1 p1 - A2 p2 = Z(s) (x_p - x_L)`` with ``Z(s) = m_t s^2 + B_p s + K``
      (eq. 24, Coulomb friction dropped in the linearisation).

Valve-loop models (eqs. 26-48): one chamber, its own valve, the other
chamber's pressure and ``x_L`` as inputs, pump flow not included (as in the
paper), cylinder cross-port leakage ``C_ce``:

    P1 = G1f (G1v U1 + G1p P2 - G1x X_L),   P2 = G2f (G2v U2 + G2p P1 + G2x X_L)

Pump-loop model (eqs. 53-61): valves and tank closed, lumped cross-port
leakage ``C_ip`` (pump internal + cylinder internal), motor as eq. 5, pump load
torque neglected (as in the paper):

    F = G3f (G3v U - G3x X_L)

:func:`pcds_state_space` builds the same systems directly from the component
equations (optionally with the pump load torque ``D_p (p1 - p2)`` acting on the
motor, which the paper neglects) so that tests can check the formulas.

It belongs to the reference controllers (their compensators take their gains
from these transfer functions); the plant's small-signal tests use it too, from
the test side.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

import numpy as np
from hil_shared.lazy import lazy_module

signal = lazy_module("scipy.signal")  # imported at first use: a PID DUT starts without scipy

__all__ = [
    "LinearParams",
    "flow_gains",
    "motor_speed_tf",
    "valve_spool_tf",
    "Z_poly",
    "G1v",
    "G1f",
    "G1x",
    "G1p",
    "G2v",
    "G2f",
    "G2x",
    "G2p",
    "G3v",
    "G3f",
    "G3x",
    "P1_over_Ug",
    "P1_over_P2",
    "P1_over_XL",
    "P2_over_Ug",
    "P2_over_P1",
    "P2_over_XL",
    "F_over_Ug",
    "F_over_XL",
    "D1_poly",
    "D2_poly",
    "D3_poly",
    "motor_den_poly",
    "motor_num_poly",
    "inv_motor_series",
    "series_div",
    "pcds_state_space",
    "truncate",
]


@dataclass(frozen=True)
class LinearParams:
    """Physical quantities the linear models need, SI units, at one operating point.

    ``p1``, ``p2`` are the operating chamber pressures used for the valve flow
    gains ``K1``, ``K2`` (eqs. 26-27); ``valve1_supplying`` / ``valve2_supplying``
    choose which side of the zero-lap valve the operating point sits on.
    ``C_ce`` is the cylinder cross-port leakage (eqs. 21-22, the paper's C_im /
    C_ce), ``C_ip`` the lumped cross-port leakage of the pump loop (eqs. 53-54).
    ``B_m`` is the motor's viscous friction (eq. 4's B_p; renamed because eq. 24
    uses B_p for the load damping).  ``K_II`` is the integral gain of the
    drive's current loop (V/(A s)); 0 gives the paper's proportional loop K_PI.
    """

    A1: float
    A2: float
    V1: float
    V2: float
    beta_e: float
    m_t: float
    B_p: float
    K: float
    C_ce: float
    C_ip: float
    D_p: float
    K_axv: float
    omega_v: float
    zeta_v: float
    K_d: float
    p_s: float
    p_0: float
    p1: float
    p2: float
    L: float
    R: float
    J: float
    K_c: float
    K_t: float
    K_PI: float
    K_f: float
    K_V: float
    B_m: float = 0.0
    K_II: float = 0.0
    valve1_supplying: bool = True
    valve2_supplying: bool = True

    def with_(self, **changes) -> "LinearParams":
        """A copy with some fields changed."""
        return replace(self, **changes)


def truncate(poly, order: int = 2) -> np.ndarray:
    """Drop the terms above ``s**order`` of a polynomial (highest power first)."""
    p = np.atleast_1d(np.asarray(poly, dtype=float))
    return p[-(order + 1):].copy() if p.size > order + 1 else p.copy()


def _tf(num, den) -> signal.TransferFunction:
    """A TransferFunction holding exactly these coefficients (denominator made monic).

    scipy's normalisation drops leading numerator coefficients below 1e-14 in
    absolute value, which would destroy hydraulic polynomials (1e-19 and
    smaller); the coefficients are therefore set after construction.
    """
    num = np.trim_zeros(np.atleast_1d(np.asarray(num, dtype=float)), "f")
    den = np.trim_zeros(np.atleast_1d(np.asarray(den, dtype=float)), "f")
    if num.size == 0:
        num = np.zeros(1)
    num, den = num / den[0], den / den[0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", signal.BadCoefficients)
        tf = signal.TransferFunction(num, den)
    tf.num, tf.den = num, den
    return tf


def flow_gains(lp: LinearParams) -> tuple[float, float]:
    """Valve flow gains K1, K2 (m^2/s per m of spool), eqs. 26-27.

    ``K = K_d sqrt(dp)`` with ``dp = p_s - p`` on the supplying side and
    ``p - p_0`` on the draining side of the (zero-lap) spool.  The pressure-flow
    coefficient is zero at a closed spool, so it does not appear.
    """
    dp1 = (lp.p_s - lp.p1) if lp.valve1_supplying else (lp.p1 - lp.p_0)
    dp2 = (lp.p_s - lp.p2) if lp.valve2_supplying else (lp.p2 - lp.p_0)
    return lp.K_d * math.sqrt(max(dp1, 0.0)), lp.K_d * math.sqrt(max(dp2, 0.0))


# ---------------------------------------------------------------- components
def motor_num_poly(lp: LinearParams) -> np.ndarray:
    """Numerator of w/U (eq. 5 re-derived): ``K_V K_t (K_PI s + K_II)``, or ``K_V K_t K_PI`` if K_II = 0."""
    if lp.K_II == 0.0:
        return np.array([lp.K_V * lp.K_t * lp.K_PI])
    return lp.K_V * lp.K_t * np.array([lp.K_PI, lp.K_II])


def motor_den_poly(lp: LinearParams) -> np.ndarray:
    """Denominator of w/U (eq. 5 re-derived).

    Proportional current loop (K_II = 0): ``(J s + B_m)(L s + R + K_PI K_f) + K_c K_t``.
    PI current loop: ``s (J s + B_m)(L s + R) + (K_PI s + K_II) K_f (J s + B_m) + s K_c K_t``
    (which reduces to ``s`` times the former for K_II = 0; the common ``s`` is cancelled).
    """
    jb = np.array([lp.J, lp.B_m])
    if lp.K_II == 0.0:
        return np.polyadd(np.polymul(jb, [lp.L, lp.R + lp.K_PI * lp.K_f]), [lp.K_c * lp.K_t])
    d = np.polymul(np.polymul([1.0, 0.0], jb), [lp.L, lp.R])
    d = np.polyadd(d, lp.K_f * np.polymul([lp.K_PI, lp.K_II], jb))
    return np.polyadd(d, [lp.K_c * lp.K_t, 0.0])


def motor_speed_tf(lp: LinearParams) -> signal.TransferFunction:
    """Motor speed per drive command voltage, w/U (rad/s per V), eq. 5 re-derived.

    From eqs. 1-4 with the current loop of Fig. 3: the drive turns the command
    into a current reference ``K_V U``; the current controller applies the
    armature voltage ``(K_PI + K_II/s)(K_V U - K_f i)``;
    ``L di/dt + R i = U_a - K_c w`` (1-2); ``J dw/dt + B_m w = K_t i`` (3-4, load
    torque neglected as in the paper).  With ``K_II = 0``:
    ``w/U = K_V K_PI K_t / ((J s + B_m)(L s + R + K_PI K_f) + K_c K_t)``.
    The printed eq. 5 (``L J^2 s^3 + R J^2 s^2 + J (K_c K_t + K_PI K_f) s``) is
    not dimensionally consistent (K_PI K_f is a resistance and adds to R).
    """
    return _tf(motor_num_poly(lp), motor_den_poly(lp))


def inv_motor_series(lp: LinearParams, order: int = 2) -> np.ndarray:
    """``U/w = 1/(w/U)`` as a power series in s up to ``s**order`` (highest power first).

    For the proportional loop this is the (truncated) polynomial
    ``motor_den / (K_V K_PI K_t)``; for a PI loop it is the Taylor expansion
    about s = 0, which is the same "drop the terms above s^2" rule.
    """
    return series_div(motor_den_poly(lp), motor_num_poly(lp), order)


def series_div(num, den, order: int) -> np.ndarray:
    """Power series of ``num(s)/den(s)`` about s = 0 up to ``s**order`` (highest first); den(0) != 0."""
    n = np.asarray(num, float)[::-1]
    d = np.asarray(den, float)[::-1]
    if d[0] == 0.0:
        raise ValueError("series_div: den(0) must be non-zero")
    c = np.zeros(order + 1)
    for k in range(order + 1):
        acc = n[k] if k < n.size else 0.0
        for j in range(1, min(k, d.size - 1) + 1):
            acc -= d[j] * c[k - j]
        c[k] = acc / d[0]
    return c[::-1]


def valve_poly(lp: LinearParams) -> np.ndarray:
    """``s^2/w^2 + 2 zeta s / w + 1`` of eq. 17."""
    w = lp.omega_v
    return np.array([1.0 / w**2, 2.0 * lp.zeta_v / w, 1.0])


def valve_spool_tf(lp: LinearParams) -> signal.TransferFunction:
    """Spool position per valve command voltage, X_v/U_g (m/V), eq. 17."""
    return _tf([lp.K_axv], valve_poly(lp))


def Z_poly(lp: LinearParams) -> np.ndarray:
    """Load impedance ``m_t s^2 + B_p s + K`` of eq. 24 (N/m)."""
    return np.array([lp.m_t, lp.B_p, lp.K])


# ------------------------------------------------------- valve loop, chamber 1
def D1_poly(lp: LinearParams) -> np.ndarray:
    """``(V1 s / beta_e + C_ce) Z(s) + A1^2 s``: 1/G1f, eqs. 29-31 and 35."""
    return np.polyadd(np.polymul([lp.V1 / lp.beta_e, lp.C_ce], Z_poly(lp)), [lp.A1**2, 0.0])


def G1f(lp: LinearParams) -> signal.TransferFunction:
    """Chamber-1 pressure per net flow-equivalent input, eq. 35 (units Pa per N/s)."""
    return _tf([1.0], D1_poly(lp))


def G1v(lp: LinearParams) -> signal.TransferFunction:
    """Valve-1 voltage path, eq. 33: ``K_axv K1 Z(s) / valve(s)``."""
    K1, _ = flow_gains(lp)
    return _tf(lp.K_axv * K1 * Z_poly(lp), valve_poly(lp))


def G1x(lp: LinearParams) -> signal.TransferFunction:
    """Disturbance-position path, eq. 32: ``A1 s Z(s)`` (improper, use only in products)."""
    return _tf(np.polymul([lp.A1, 0.0], Z_poly(lp)), [1.0])


def G1p_poly(lp: LinearParams) -> np.ndarray:
    """``C_ce Z(s) + A1 A2 s`` (eq. 34)."""
    return np.polyadd(lp.C_ce * Z_poly(lp), [lp.A1 * lp.A2, 0.0])


def G1p(lp: LinearParams) -> signal.TransferFunction:
    """Other-chamber-pressure path, eq. 34: ``C_ce Z(s) + A1 A2 s`` (enters with a + sign)."""
    return _tf(G1p_poly(lp), [1.0])


def P1_over_Ug(lp: LinearParams) -> signal.TransferFunction:
    """P1/U1 = G1v G1f, eq. 31 (Pa/V)."""
    K1, _ = flow_gains(lp)
    return _tf(lp.K_axv * K1 * Z_poly(lp), np.polymul(valve_poly(lp), D1_poly(lp)))


def P1_over_P2(lp: LinearParams) -> signal.TransferFunction:
    """P1/P2 = +G1p G1f, eq. 30 (sign re-derived)."""
    return _tf(G1p_poly(lp), D1_poly(lp))


def P1_over_XL(lp: LinearParams) -> signal.TransferFunction:
    """P1/X_L = -G1x G1f = -A1 s Z / D1, eq. 29 (Pa/m)."""
    return _tf(-np.polymul([lp.A1, 0.0], Z_poly(lp)), D1_poly(lp))


# ------------------------------------------------------- valve loop, chamber 2
def D2_poly(lp: LinearParams) -> np.ndarray:
    """``(V2 s / beta_e + C_ce) Z(s) + A2^2 s``: 1/G2f, eq. 48."""
    return np.polyadd(np.polymul([lp.V2 / lp.beta_e, lp.C_ce], Z_poly(lp)), [lp.A2**2, 0.0])


def G2f(lp: LinearParams) -> signal.TransferFunction:
    """Chamber-2 pressure path, eq. 48."""
    return _tf([1.0], D2_poly(lp))


def G2v(lp: LinearParams) -> signal.TransferFunction:
    """Valve-2 voltage path, eq. 46: ``K_axv K2 Z(s) / valve(s)``."""
    _, K2 = flow_gains(lp)
    return _tf(lp.K_axv * K2 * Z_poly(lp), valve_poly(lp))


def G2x(lp: LinearParams) -> signal.TransferFunction:
    """Disturbance-position path, eq. 45: ``A2 s Z(s)`` (enters with a + sign)."""
    return _tf(np.polymul([lp.A2, 0.0], Z_poly(lp)), [1.0])


def G2p(lp: LinearParams) -> signal.TransferFunction:
    """Other-chamber-pressure path, eq. 47: ``C_ce Z(s) + A1 A2 s``."""
    return _tf(G1p_poly(lp), [1.0])


def P2_over_Ug(lp: LinearParams) -> signal.TransferFunction:
    """P2/U2 = G2v G2f, eq. 44 (printed as G1v G1f)."""
    _, K2 = flow_gains(lp)
    return _tf(lp.K_axv * K2 * Z_poly(lp), np.polymul(valve_poly(lp), D2_poly(lp)))


def P2_over_P1(lp: LinearParams) -> signal.TransferFunction:
    """P2/P1 = +G2p G2f, eq. 43."""
    return _tf(G1p_poly(lp), D2_poly(lp))


def P2_over_XL(lp: LinearParams) -> signal.TransferFunction:
    """P2/X_L = +G2x G2f = A2 s Z / D2, eq. 42 (extending compresses chamber 2)."""
    return _tf(np.polymul([lp.A2, 0.0], Z_poly(lp)), D2_poly(lp))


# --------------------------------------------------------------- pump loop
def _hyd_area_volume(lp: LinearParams) -> tuple[float, float, float]:
    """(A1 V2 + A2 V1)/beta_e, (A1^2 V2 + A2^2 V1)/beta_e, C_ip (A1 - A2)^2."""
    b = lp.beta_e
    return (
        (lp.A1 * lp.V2 + lp.A2 * lp.V1) / b,
        (lp.A1**2 * lp.V2 + lp.A2**2 * lp.V1) / b,
        lp.C_ip * (lp.A1 - lp.A2) ** 2,
    )


def D3_poly(lp: LinearParams) -> np.ndarray:
    """Denominator of eqs. 57-58 and 61 with its common factor ``s`` removed.

    ``[V1 V2 s^2/beta^2 + C_ip (V1+V2) s/beta] Z(s) + s [(A1^2 V2 + A2^2 V1) s/beta + C_ip (A1-A2)^2]``
    divided by ``s``: a cubic.  (The printed last coefficient carries a stray
    ``C_ip`` factor.)
    """
    b = lp.beta_e
    _, a1, a0 = _hyd_area_volume(lp)
    det = np.array([lp.V1 * lp.V2 / b**2, lp.C_ip * (lp.V1 + lp.V2) / b])  # (ab - C^2)/s
    return np.polyadd(np.polymul(det, Z_poly(lp)), [a1, a0])


def G3f(lp: LinearParams) -> signal.TransferFunction:
    """Pump-loop force path 1/D3 (eq. 61, common factor s removed)."""
    return _tf([1.0], D3_poly(lp))


def G3v(lp: LinearParams) -> signal.TransferFunction:
    """Drive-voltage path, eq. 60 re-derived: ``D_p (A1 V2 + A2 V1)/beta_e Z(s) w/U(s)``."""
    k, _, _ = _hyd_area_volume(lp)
    num = np.polymul(lp.D_p * k * motor_num_poly(lp), Z_poly(lp))
    return _tf(num, motor_den_poly(lp))


def G3x_poly(lp: LinearParams) -> np.ndarray:
    """``[(A1^2 V2 + A2^2 V1) s/beta_e + C_ip (A1-A2)^2] Z(s)`` (eq. 59 divided by s)."""
    _, a1, a0 = _hyd_area_volume(lp)
    return np.polymul([a1, a0], Z_poly(lp))


def G3x(lp: LinearParams) -> signal.TransferFunction:
    """Disturbance path, eq. 59 (common factor s removed; improper, use in products)."""
    return _tf(G3x_poly(lp), [1.0])


def F_over_Ug(lp: LinearParams) -> signal.TransferFunction:
    """F/U = G3v G3f, eq. 58 (N/V)."""
    k, _, _ = _hyd_area_volume(lp)
    num = np.polymul(lp.D_p * k * motor_num_poly(lp), Z_poly(lp))
    return _tf(num, np.polymul(motor_den_poly(lp), D3_poly(lp)))


def F_over_XL(lp: LinearParams) -> signal.TransferFunction:
    """F/X_L = -G3x G3f, eq. 57 (N/m; printed as -G1p G2p)."""
    return _tf(-G3x_poly(lp), D3_poly(lp))


# ---------------------------------------------------- state-space reference
def pcds_state_space(lp: LinearParams, *, loop: str = "full", pump_torque: bool = False) -> signal.StateSpace:
    """Linearised component equations as a state-space model (for checking the formulas).

    States ``[i, w, xv1, vv1, xv2, vv2, p1, p2, y, ydot, q]`` with ``y = x_p - x_L``
    and ``q`` the current controller's integral of ``K_V U - K_f i``.
    Inputs ``[U_drive, U1, U2, x_L, xdot_L]`` (``xdot_L`` is an input so that the
    model stays proper; drive it with ``s X_L``).  Outputs ``[p1, p2, F, w]``.

    ``loop`` selects which paths are present, mirroring the paper's separations:
    ``"valve1"``/``"valve2"``: that chamber's valve and cylinder leakage ``C_ce``,
    no pump flow, other pressure free (use it as an input by holding it: the
    other chamber's equation is replaced by ``dp/dt = 0`` and the other pressure
    enters through an added input column); ``"pump"``: pump flow and lumped
    leakage ``C_ip``, no valves; ``"full"``: everything (pump, both valves,
    ``C_ce`` + ``C_ip`` in parallel).  ``pump_torque`` adds ``-D_p (p1 - p2)`` to
    the motor's torque balance (eq. 4's T_L), which the paper neglects.
    """
    K1, K2 = flow_gains(lp)
    b = lp.beta_e
    n = 11
    I, W, XV1, VV1, XV2, VV2, P1, P2, Y, YD, Q = range(n)
    A = np.zeros((n, n))
    B = np.zeros((n, 6))  # 6th column: the other chamber's pressure as input (valve loops)
    Rp = lp.R + lp.K_PI * lp.K_f
    A[I, I] = -Rp / lp.L
    A[I, W] = -lp.K_c / lp.L
    B[I, 0] = lp.K_PI * lp.K_V / lp.L
    A[I, Q] = lp.K_II / lp.L
    A[Q, I] = -lp.K_f
    B[Q, 0] = lp.K_V
    A[W, I] = lp.K_t / lp.J
    A[W, W] = -lp.B_m / lp.J
    if pump_torque:
        A[W, P1] = -lp.D_p / lp.J
        A[W, P2] = lp.D_p / lp.J
    wv = lp.omega_v
    for xv, vv, col in ((XV1, VV1, 1), (XV2, VV2, 2)):
        A[xv, vv] = 1.0
        A[vv, xv] = -(wv**2)
        A[vv, vv] = -2 * lp.zeta_v * wv
        B[vv, col] = lp.K_axv * wv**2
    use_pump = loop in ("pump", "full")
    use_v1 = loop in ("valve1", "full")
    use_v2 = loop in ("valve2", "full")
    if loop == "pump":
        C = lp.C_ip
    elif loop == "full":
        C = lp.C_ip + lp.C_ce
    else:
        C = lp.C_ce
    # chamber 1: V1/b dp1 = Dp w + K1 xv1 - A1 xdot_p - C (p1 - p2),  xdot_p = ydot + xdot_L
    if loop != "valve2":
        g = b / lp.V1
        A[P1, W] = g * lp.D_p if use_pump else 0.0
        A[P1, XV1] = g * K1 if use_v1 else 0.0
        A[P1, YD] = -g * lp.A1
        B[P1, 4] = -g * lp.A1
        A[P1, P1] = -g * C
        if loop == "valve1":
            B[P1, 5] = g * C
        else:
            A[P1, P2] = g * C
    # chamber 2: V2/b dp2 = -Dp w + K2 xv2 + A2 xdot_p + C (p1 - p2)
    if loop != "valve1":
        g = b / lp.V2
        A[P2, W] = -g * lp.D_p if use_pump else 0.0
        A[P2, XV2] = g * K2 if use_v2 else 0.0
        A[P2, YD] = g * lp.A2
        B[P2, 4] = g * lp.A2
        A[P2, P2] = -g * C
        if loop == "valve2":
            B[P2, 5] = g * C
        else:
            A[P2, P1] = g * C
    # load: m ydd + B yd + K y = A1 p1 - A2 p2
    A[Y, YD] = 1.0
    A[YD, Y] = -lp.K / lp.m_t
    A[YD, YD] = -lp.B_p / lp.m_t
    if loop == "valve1":
        A[YD, P1] = lp.A1 / lp.m_t
        B[YD, 5] = -lp.A2 / lp.m_t
    elif loop == "valve2":
        A[YD, P2] = -lp.A2 / lp.m_t
        B[YD, 5] = lp.A1 / lp.m_t
    else:
        A[YD, P1] = lp.A1 / lp.m_t
        A[YD, P2] = -lp.A2 / lp.m_t
    Cm = np.zeros((4, n))
    Dm = np.zeros((4, 6))
    Cm[0, P1] = 1.0
    Cm[1, P2] = 1.0
    Cm[2, P1] = lp.A1
    Cm[2, P2] = -lp.A2
    Cm[3, W] = 1.0
    if loop == "valve1":  # p2 is the held input
        Cm[1, P2] = 0.0
        Dm[1, 5] = 1.0
        Cm[2, P2] = 0.0
        Dm[2, 5] = -lp.A2
    elif loop == "valve2":
        Cm[0, P1] = 0.0
        Dm[0, 5] = 1.0
        Cm[2, P1] = 0.0
        Dm[2, 5] = lp.A1
    return signal.StateSpace(A, B, Cm, Dm)
