"""Continuous compensators of the paper (eqs. 36-40, 49-52, 62-63, 64-67), re-derived.

Each function returns ``(num, den)`` (highest power of ``s`` first) computed
from :mod:`hil.kernel.linear_models` with the DUT's nominal parameters.  The
paper's recipe is followed throughout: the ideal compensator is a ratio of the
linear transfer functions, and the numerator terms above ``s^2`` are dropped
(they would need third and higher derivatives of a noisy signal).  Where the
printed formula differs, the docstring says so; ``docs/controllers.md`` has the
full list.

Signs (see the module docstring of ``linear_models``):

    U1 += +G_xc1 X_L - G_pc1 P2 + G_ff1 P1_ref
    U2 += -G_xc2 X_L - G_pc2 P1 + G_ff2 P2_ref
    U  += +G_xc3 X_L + G_ff3 F_ref
"""

from __future__ import annotations

import numpy as np

from hil.kernel import linear_models as lm
from hil.kernel.linear_models import LinearParams, truncate

COMPENSATORS = ("G_xc1", "G_pc1", "G_xc2", "G_pc2", "G_xc3", "G_ff1", "G_ff2", "G_ff3")


def G_xc1(lp: LinearParams):
    """Valve-1 position load compensation, eqs. 37 and 40: ``trunc2(A1 s valve(s)) / (K_axv K1)``.

    G1x/G1v = A1 s Z(s) valve(s) / (K_axv K1 Z(s)); Z cancels exactly.
    Result: ``(2 zeta A1/w s^2 + A1 s) / (K_axv K1)`` (as printed, A_p1 = A1).
    """
    K1, _ = lm.flow_gains(lp)
    return truncate(np.polymul([lp.A1, 0.0], lm.valve_poly(lp))) / (lp.K_axv * K1), np.array([1.0])


def G_pc1(lp: LinearParams):
    """Valve-1 pressure load compensation, eqs. 36, 38-39: ``trunc2(G1p valve) / (K_axv K1 Z)``.

    The printed eq. 39 has a garbled s^1 coefficient and ``m_t s + B_p + K``
    in its denominator; re-derived numerator (s^2, s, 1):
    ``C m + (C B + A1 A2) 2 zeta/w + C K/w^2``, ``C B + A1 A2 + 2 zeta C K/w``, ``C K``.
    """
    K1, _ = lm.flow_gains(lp)
    return truncate(np.polymul(lm.G1p_poly(lp), lm.valve_poly(lp))), lp.K_axv * K1 * lm.Z_poly(lp)


def G_xc2(lp: LinearParams):
    """Valve-2 position load compensation, eqs. 50 and 52 (printed with G1v and K1; uses G2v and K2)."""
    _, K2 = lm.flow_gains(lp)
    return truncate(np.polymul([lp.A2, 0.0], lm.valve_poly(lp))) / (lp.K_axv * K2), np.array([1.0])


def G_pc2(lp: LinearParams):
    """Valve-2 pressure load compensation, eqs. 49 and 51 (printed as G1p/G1v; uses G2p/G2v with K2)."""
    _, K2 = lm.flow_gains(lp)
    return truncate(np.polymul(lm.G1p_poly(lp), lm.valve_poly(lp))), lp.K_axv * K2 * lm.Z_poly(lp)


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

    ``trunc2(D3(s) (U/w)(s)) / (D_p (A1 V2 + A2 V1)/beta Z(s))``.
    """
    return truncate(np.polymul(lm.D3_poly(lp), lm.inv_motor_series(lp))), _pump_gain(lp) * lm.Z_poly(lp)


def compensator_tf(name: str, lp: LinearParams):
    """``(num, den)`` of a compensator by name (one of :data:`COMPENSATORS`)."""
    return globals()[name](lp)
