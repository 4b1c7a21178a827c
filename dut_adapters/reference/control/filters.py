"""Discrete realisations of the compensators: filtered, Tustin-discretised LTI blocks.

Every compensator ``G(s) = N(s)/D(s)`` of the paper has a numerator of order
two at most (terms above ``s^2`` are dropped, as the paper does) and needs the
first and second derivatives of its input.  Firmware cannot differentiate a
sampled, noisy signal exactly, so each compensator is realised as

    G(s) * F(s),   F(s) = w_f^2 / (s^2 + 2 zeta_f w_f s + w_f^2)

(a 2nd-order low pass, Butterworth for ``zeta_f = 1/sqrt(2)``): ``N(s) F(s)``
is a state-variable filter that outputs the filtered signal and its filtered
first and second derivatives, weighted by N's coefficients.  The product is
proper and is discretised with the bilinear (Tustin) rule (not prewarped, so
that the low-frequency derivative gains stay exact) into a state-space recursion.  Below ``w_f`` the realisation follows
``G(s)``; ``tests/test_control_compensators.py`` checks the frequency response.
"""

from __future__ import annotations

import math

import numpy as np
from hil_shared.lazy import lazy_module

signal = lazy_module("scipy.signal")  # imported at first use: a PID DUT starts without scipy


def lowpass2_poly(f_hz: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """Numerator and denominator of the 2nd-order low pass ``F(s)``."""
    w = 2.0 * math.pi * f_hz
    return np.array([w * w]), np.array([1.0, 2.0 * zeta * w, w * w])


class FilteredLTI:
    """``y = G(s) F(s) u`` as a discrete state-space recursion at period ``dt``.

    ``num``, ``den``: continuous coefficients of ``G`` (highest power first).
    ``steady_start``: on the first sample after a reset, put the state at the
    steady state of that input (so a constant offset, e.g. the loading
    cylinder resting at x_L != 0, causes no start-up transient).
    """

    def __init__(self, num, den, dt: float, f_hz: float, zeta: float = 1 / math.sqrt(2.0), *,
                 steady_start: bool = True) -> None:
        fn, fd = lowpass2_poly(f_hz, zeta)
        self.num_g = np.atleast_1d(np.asarray(num, float))
        self.den_g = np.atleast_1d(np.asarray(den, float))
        self.num_c = np.polymul(self.num_g, fn)
        self.den_c = np.polymul(self.den_g, fd)
        self.dt = float(dt)
        self.f_hz = float(f_hz)
        self.zeta = float(zeta)
        lead = self.den_c[0]
        A, B, C, D = signal.tf2ss(self.num_c / lead, self.den_c / lead)
        # the companion form of a polynomial whose coefficients span many decades (the observer's drive
        # model: 1e-7 ... 1e9) is numerically near-singular; a diagonal similarity balances it first
        if A.size:
            from scipy.linalg import matrix_balance

            A, (scale, _perm) = matrix_balance(A, permute=False, separate=True)
            B = B / scale[:, None]
            C = C * scale[None, :]
        # plain Tustin (no prewarping: prewarping at w_f would scale every low-frequency
        # derivative by dt/T', about -0.5 % per order of s at 40 Hz / 1 kHz)
        Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, C, D), self.dt, method="bilinear")
        self.Ad, self.Bd = np.asarray(Ad, float), np.asarray(Bd, float).ravel()
        self.Cd, self.Dd = np.asarray(Cd, float).ravel(), float(np.asarray(Dd).ravel()[0])
        self.steady_start = steady_start
        n = self.Ad.shape[0]
        self._x_ss_per_u = np.linalg.solve(np.eye(n) - self.Ad, self.Bd)
        # the per-sample recursion runs on plain floats: for 2-4 states that is several times
        # faster than numpy's small-matrix products (this runs every period for every compensator)
        self._A = [tuple(float(a) for a in row) for row in self.Ad.tolist()]
        self._B = tuple(float(b) for b in self.Bd.tolist())
        self._C = tuple(float(c) for c in self.Cd.tolist())
        self._xss = tuple(float(v) for v in self._x_ss_per_u.tolist())
        self.reset()

    @property
    def x(self) -> np.ndarray:
        """The current state (a copy)."""
        return np.array(self._x, dtype=float)

    def reset(self) -> None:
        self._x = [0.0] * len(self._B)
        self._started = False

    def update(self, u: float) -> float:
        """Feed one sample, return one output sample."""
        if not self._started:
            self._started = True
            if self.steady_start:
                self._x = [v * u for v in self._xss]
        x = self._x
        A, B, C = self._A, self._B, self._C
        n = len(x)
        # unrolled for the sizes the compensators have (2nd-order filter times G's denominator)
        if n == 2:
            x0, x1 = x
            a0, a1 = A
            self._x = [a0[0] * x0 + a0[1] * x1 + B[0] * u, a1[0] * x0 + a1[1] * x1 + B[1] * u]
            return self.Dd * u + C[0] * x0 + C[1] * x1
        if n == 4:
            x0, x1, x2, x3 = x
            self._x = [r[0] * x0 + r[1] * x1 + r[2] * x2 + r[3] * x3 + b * u for r, b in zip(A, B)]
            return self.Dd * u + C[0] * x0 + C[1] * x1 + C[2] * x2 + C[3] * x3
        y = self.Dd * u
        for c, xi in zip(C, x):
            y += c * xi
        self._x = [sum(a * xj for a, xj in zip(row, x)) + b * u for row, b in zip(A, B)]
        return y

    def dfreqresp(self, f_hz) -> np.ndarray:
        """Frequency response of the discrete realisation at ``f_hz`` (complex)."""
        f = np.atleast_1d(np.asarray(f_hz, float))
        n = self.Ad.shape[0]
        out = np.empty(f.size, complex)
        for k, fk in enumerate(f):
            z = np.exp(1j * 2.0 * math.pi * fk * self.dt)
            out[k] = self.Cd @ np.linalg.solve(z * np.eye(n) - self.Ad, self.Bd) + self.Dd
        return out

    def cfreqresp(self, f_hz, with_filter: bool = True) -> np.ndarray:
        """Frequency response of the continuous ``G F`` (``with_filter``) or of ``G`` alone."""
        s = 1j * 2.0 * math.pi * np.atleast_1d(np.asarray(f_hz, float))
        if with_filter:
            return np.polyval(self.num_c, s) / np.polyval(self.den_c, s)
        return np.polyval(self.num_g, s) / np.polyval(self.den_g, s)
