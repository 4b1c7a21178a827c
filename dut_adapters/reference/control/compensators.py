"""Continuous compensators of the paper (eqs. 36-40, 49-52, 62-63, 64-67), re-derived.

Each function returns ``(num, den)`` (highest power of ``s`` first) computed
from :mod:`dut_adapters.reference.control.linear_models` with the DUT's nominal parameters.  The
paper's recipe is followed throughout: the ideal compensator is a ratio of the
linear transfer functions, and the numerator terms above ``s^2`` are dropped
(they would need third and higher derivatives of a noisy signal).  Where the
printed formula differs, the docstring says so; ``docs/controllers.md`` has the
full list.

Signs (see the module docstring of ``linear_models``):

    U1 += +G_xc1 X_L - G_pc1 P2 + G_ff1 P1_ref
    U2 += -G_xc2 X_L - G_pc2 P1 + G_ff2 P2_ref
    U  += +G_xc3 X_L + G_ff3 F_ref (+ G_ff3_torque (P1_ref - P2_ref), fl+ only)

The functions named like the paper's compensators are the printed forms (the paper's
controllers pt, vl, pl, vlpl, fl use them).  Our re-derivations for the compound drive
are separate functions used only by our controllers (vlpl+, fl+; docs/controllers.md):
``G_pc1_leakage``/``G_pc2_leakage`` keep only the leakage path, ``G_xc1``/``G_xc2`` with
``pump_area`` leave the pump's share of the volume change, ``G_ff3_torque`` adds the
pump's load torque.
"""

from __future__ import annotations

import numpy as np

from dut_adapters.reference.control import linear_models as lm
from dut_adapters.reference.control.linear_models import LinearParams, truncate

COMPENSATORS = ("G_xc1", "G_pc1", "G_xc2", "G_pc2", "G_xc3", "G_ff1", "G_ff2", "G_ff3")
#: our compound-drive cut of the pressure compensators (vlpl+, fl+): name -> the function used instead
LEAKAGE_FORMS = {"G_pc1": "G_pc1_leakage", "G_pc2": "G_pc2_leakage"}


def pump_share_area(lp: LinearParams) -> float:
    """``A_eff = (A1^2 V2 + A2^2 V1)/(A1 V2 + A2 V1)``: flow per piston speed the pump moves under G_xc3.

    G_xc3 makes the pump deliver ``A_eff dx_L/dt`` from chamber 2 to chamber 1 (the
    flow that keeps ``F`` unchanged with both chambers closed, eqs. 53-63).
    """
    return (lp.A1**2 * lp.V2 + lp.A2**2 * lp.V1) / (lp.A1 * lp.V2 + lp.A2 * lp.V1)


def G_xc1(lp: LinearParams, pump_area: float = 0.0):
    """Valve-1 position load compensation, eqs. 37 and 40: ``trunc2((A1 - A_p) s valve(s)) / (K_axv K1)``.

    G1x/G1v = A1 s Z(s) valve(s) / (K_axv K1 Z(s)); Z cancels exactly.
    Result: ``(2 zeta A1/w s^2 + A1 s) / (K_axv K1)``, eq. 40 as printed (A_p1 = A1), with
    ``pump_area = 0`` (every paper form).  Our vlpl+ / fl+ pass ``pump_area``: with the pump
    loop's G_xc3 in the same controller the pump already moves ``A_p dx/dt`` into chamber 1
    (``A_p`` = :func:`pump_share_area`), so the valve supplies only the rest,
    ``(A1 - A_p) dx/dt``: the paper's loops, each derived with the other actuator
    absent, would otherwise feed the same volume change twice.
    """
    K1, _ = lm.flow_gains(lp)
    return truncate(np.polymul([lp.A1 - pump_area, 0.0], lm.valve_poly(lp))) / (lp.K_axv * K1), np.array([1.0])


def G_pc1(lp: LinearParams):
    """Valve-1 pressure load compensation as printed, eqs. 36 and 38: ``trunc2(G1p valve(s)) / (K_axv K1 Z(s))``.

    ``G1p = C_ce Z + A1 A2 s`` (eq. 34, with its ``A1 A2 s`` term); eq. 39 writes the truncated
    numerator with a garbled s^1 coefficient and ``m_t s + B_p + K`` as denominator: the truncation
    of eq. 38 is used instead (docs/controllers.md, departures table).
    """
    K1, _ = lm.flow_gains(lp)
    return truncate(np.polymul(lm.G1p_poly(lp), lm.valve_poly(lp))), lp.K_axv * K1 * lm.Z_poly(lp)


def G_pc1_leakage(lp: LinearParams):
    """Our compound-drive cut of G_pc1 (vlpl+, fl+): only the leakage path, ``C_ce valve(s) / (K_axv K1)``.

    The printed ratio is derived with the valve loop alone: the other chamber's pressure moves
    the piston and nothing else acts on it.  In the PCDS the pump loop holds the force, and so
    the piston, against exactly that motion; the ``A1 A2 s`` term fed with the measured
    ``dp2/dt`` then counts the same motion a second time.  What is left is the leakage path
    ``C_ce (p2 - p1)`` the valve must make up.
    """
    K1, _ = lm.flow_gains(lp)
    return truncate(lp.C_ce * lm.valve_poly(lp)) / (lp.K_axv * K1), np.array([1.0])


def G_xc2(lp: LinearParams, pump_area: float = 0.0):
    """Valve-2 position load compensation, eqs. 50 and 52 (printed with G1v and K1; uses G2v and K2).

    ``trunc2((A2 - A_p) s valve(s)) / (K_axv K2)``, printed ``A_p2 = A2`` with ``pump_area = 0``
    (the paper's forms); ``pump_area`` as in :func:`G_xc1` (ours)
    (the pump draws ``A_p dx/dt`` out of chamber 2; the valve drains only the rest,
    and supplies when ``A_p > A2``).
    """
    _, K2 = lm.flow_gains(lp)
    return truncate(np.polymul([lp.A2 - pump_area, 0.0], lm.valve_poly(lp))) / (lp.K_axv * K2), np.array([1.0])


def G_pc2(lp: LinearParams):
    """Valve-2 pressure load compensation, eqs. 49 and 51: ``trunc2(G2p valve(s)) / (K_axv K2 Z(s))``.

    Eq. 51 is printed as ``G1p/G1v``; eq. 49 defines it as ``G2p/G2v``: ``G2p = G1p`` (eq. 47) and
    G2v carries K2 (eq. 46), so only the flow gain differs from G_pc1.
    """
    _, K2 = lm.flow_gains(lp)
    return truncate(np.polymul(lm.G1p_poly(lp), lm.valve_poly(lp))), lp.K_axv * K2 * lm.Z_poly(lp)


def G_pc2_leakage(lp: LinearParams):
    """Our compound-drive cut of G_pc2 (vlpl+, fl+), as :func:`G_pc1_leakage`: ``C_ce valve(s)/(K_axv K2)``."""
    _, K2 = lm.flow_gains(lp)
    return truncate(lp.C_ce * lm.valve_poly(lp)) / (lp.K_axv * K2), np.array([1.0])


def _pump_gain(lp: LinearParams) -> float:
    """``D_p (A1 V2 + A2 V1)/beta_e``: the hydraulic constant of G3v (eq. 60) without Z and the motor."""
    return lp.D_p * (lp.A1 * lp.V2 + lp.A2 * lp.V1) / lp.beta_e


def G_xc3(lp: LinearParams):
    """Pump-loop position load compensation, eqs. 62-63: ``trunc2(G3x/G3v)``.

    G3x/G3v = [(A1^2 V2 + A2^2 V1)/beta s + C_ip (A1-A2)^2] * (U/w)(s) / (D_p (A1 V2 + A2 V1)/beta),
    Z cancels; U/w is the inverse of the re-derived eq. 5, expanded to s^2.  Dropping s^3 leaves
    the s^2, s and constant terms (the printed eq. 63 lost the s^1 term and
    carries eq. 5's J^2).
    """
    _, a1, a0 = lm._hyd_area_volume(lp)
    return truncate(np.polymul([a1, a0], lm.inv_motor_series(lp))) / _pump_gain(lp), np.array([1.0])


def G_ff1(lp: LinearParams):
    """Valve-1 tracking compensation, eqs. 64-65: ``trunc2(D1 valve) / (K_axv K1 Z)`` = trunc2 of 1/(G1v G1f)."""
    K1, _ = lm.flow_gains(lp)
    return truncate(np.polymul(lm.D1_poly(lp), lm.valve_poly(lp))), lp.K_axv * K1 * lm.Z_poly(lp)


def G_ff2(lp: LinearParams):
    """Valve-2 tracking compensation, eq. 66 (printed with G1v, G1f and a stray X_v): 1/(G2v G2f) truncated."""
    _, K2 = lm.flow_gains(lp)
    return truncate(np.polymul(lm.D2_poly(lp), lm.valve_poly(lp))), lp.K_axv * K2 * lm.Z_poly(lp)


def G_ff3(lp: LinearParams):
    """Pump-loop tracking compensation, eq. 67 (printed as 1/(G1p G1p)): 1/(G3v G3f) truncated.

    ``trunc2(D3(s) (U/w)(s)) / (D_p (A1 V2 + A2 V1)/beta Z(s))``: the drive voltage that
    makes the pump deliver the flow the force trajectory needs, with the motor
    unloaded: the paper neglects the pump's load torque, and so does this form (pt, fl).
    Our fl+ adds :func:`G_ff3_torque` on the pressure-difference reference.
    """
    return truncate(np.polymul(lm.D3_poly(lp), lm.inv_motor_series(lp))), _pump_gain(lp) * lm.Z_poly(lp)


def G_ff3_torque(lp: LinearParams):
    """Our addition to G_ff3 (fl+ only, not in eq. 67): ``D_p / (K_V K_t)`` volts per pascal of ``p1_ref - p2_ref``.

    Eq. 4 with the pump's load torque ``T_L = D_p (p1 - p2)`` (neglected in eqs. 5, 58-60):
    in torque mode a static force needs the current ``D_p (p1 - p2) / K_t``, i.e. the
    drive voltage ``D_p dp / (K_V K_t)``.  Without it the force loop's integrator has
    to build that torque, which is the tracking lag the PID baseline shows.
    """
    return np.array([lp.D_p / (lp.K_V * lp.K_t)]), np.array([1.0])


def compensator_tf(name: str, lp: LinearParams, **kwargs):
    """``(num, den)`` of a compensator by name (one of :data:`COMPENSATORS`)."""
    return globals()[name](lp, **kwargs)
