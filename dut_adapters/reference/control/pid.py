"""Discrete PID with derivative on a filtered measurement and back-calculation anti-windup.

Used for the paper's baseline (Fig. 6): one force loop on the pump drive and
two pressure loops on the bypass valves.
"""

from __future__ import annotations

import math

from .base import U_MAX_V, saturate


class PID:
    """``u = kp e + ki int(e) - kd d/dt(y_f)`` with ``y_f`` the measurement low-passed at ``d_filter_hz``.

    * Derivative on the measurement (no kick on reference steps), through a
      first-order low pass discretised exactly (pole ``exp(-w_f dt)``) followed
      by a backward difference: the combination is a filtered differentiator
      ``s / (1 + s / w_f)``.
    * Integrator: forward Euler, with back-calculation anti-windup: the
      integrator is pulled back by ``aw_gain * ki / kp * (u_sat - u)`` (or
      ``aw_gain / dt`` when ``kp`` is zero), so it stops growing while the
      output is saturated and unwinds as soon as the error changes sign.
    * Output: ``u + feedforward``, saturated to ``+-u_max``; the feedforward
      takes part in the saturation (and hence in the anti-windup).
    """

    def __init__(self, kp: float, ki: float, kd: float, dt: float, *, d_filter_hz: float = 50.0,
                 u_max: float = U_MAX_V, aw_gain: float = 1.0) -> None:
        self.kp, self.ki, self.kd, self.dt = float(kp), float(ki), float(kd), float(dt)
        self.u_max = float(u_max)
        self.aw_gain = float(aw_gain)
        wf = 2.0 * math.pi * d_filter_hz
        self._a = math.exp(-wf * self.dt)
        self.reset()

    def reset(self) -> None:
        self.integral = 0.0
        self._yf: float | None = None
        self._yf_prev: float | None = None
        self.u_unsat = 0.0
        self.u = 0.0

    def update(self, ref: float, meas: float, feedforward: float = 0.0) -> float:
        e = ref - meas
        if self._yf is None:
            self._yf = self._yf_prev = meas
        else:
            self._yf_prev = self._yf
            self._yf = self._a * self._yf + (1.0 - self._a) * meas
        d = (self._yf - self._yf_prev) / self.dt
        u = self.kp * e + self.integral - self.kd * d + feedforward
        u_sat = saturate(u, self.u_max)
        if self.kp > 0.0:
            k_aw = self.aw_gain * self.ki / self.kp
        else:
            k_aw = self.aw_gain / self.dt
        k_aw = min(k_aw, 1.0 / self.dt)  # keep the back-calculation itself stable
        self.integral += self.dt * (self.ki * e + k_aw * (u_sat - u))
        self.u_unsat, self.u = u, u_sat
        return u_sat
