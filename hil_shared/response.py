"""The figures control engineers read off a run: step response, closed-loop frequency response, disturbance rejection.

Computed by the emulator at the end of a run from its per-step log (the plant's
true force ``F``, the reference ``F_ref`` it sent, the loading rig's position) and
kept in ``emulator.json`` (``response``); :mod:`hil.verdict` turns them into
measurements with units and limits (``docs/results.md``).

* **Step response** (a condition whose force is ``kind = "step"``): rise time
  (10 % to 90 % of the step), overshoot (peak beyond the final value, % of the
  step), settling time (last entry into a +-2 % band of the step around the
  final value, after the step), steady-state error (reference minus the mean force
  over the last 10 % of the run).
* **Closed-loop frequency response** (force ``kind = "chirp"``): T(f) = F(f) / F_ref(f),
  the ratio of the transforms of force and reference from the sweep's start to the
  end of the run, averaged onto log-spaced frequencies within the swept band; the
  -3 dB bandwidth is the lowest frequency where |T| falls below 1/sqrt(2) of its
  low-frequency gain (log-interpolated).  For a unity-feedback loop the open loop
  is L = T / (1 - T); the phase margin is 180 deg + arg L where |L| crosses 1
  (reported only where the crossing lies inside the swept band).
* **Disturbance rejection** (disturbance ``kind = "chirp"``): |E(f) / V(f)|, the
  force error per unit disturbance velocity (N per m/s), and its largest value.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: settling band, % of the step height
SETTLING_BAND_PCT = 2.0
#: frequency points reported per decade (log-spaced, from the spectral estimate)
POINTS_PER_DECADE = 20


def _f(v: Any) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def step_response(t_s: np.ndarray, y: np.ndarray, at_s: float, step: float, initial: float = 0.0) -> dict[str, Any]:
    """Rise time, overshoot, settling time and steady-state error of ``y`` answering a step of ``step`` at ``at_s``."""
    t = np.asarray(t_s, float)
    y = np.asarray(y, float)
    after = t >= at_s
    out: dict[str, Any] = {"rise_time_s": None, "overshoot_pct": None, "settling_time_s": None,
                           "steady_state_error_N": None, "step_N": float(step), "at_s": float(at_s)}
    if step == 0 or np.count_nonzero(after) < 10 or not np.all(np.isfinite(y[after])):
        return out
    ta, ya = t[after], (y[after] - initial) / step  # normalised: 0 before, 1 at the reference
    tail = ya[-max(1, len(ya) // 10):]
    final = float(np.mean(tail))
    out["steady_state_error_N"] = _f((1.0 - final) * step)
    i10 = np.flatnonzero(ya >= 0.1)
    i90 = np.flatnonzero(ya >= 0.9)
    if len(i10) and len(i90):
        out["rise_time_s"] = _f(ta[i90[0]] - ta[i10[0]])
    # overshoot: the peak beyond the final value, in % of the final value (None when it never got going)
    out["overshoot_pct"] = _f(max(0.0, (float(np.max(ya)) - final) / final * 100.0)) if final > 0.05 else None
    band = SETTLING_BAND_PCT / 100.0
    outside = np.flatnonzero(np.abs(ya - final) > band)
    if len(outside) == 0:
        out["settling_time_s"] = 0.0
    elif outside[-1] < len(ya) - 1:
        out["settling_time_s"] = _f(ta[outside[-1] + 1] - at_s)
    return out


def _spectra(t_s: np.ndarray, u: np.ndarray, y: np.ndarray, f_lo: float, f_hi: float
             ) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies and the transfer estimate Y(f) / U(f) within ``[f_lo, f_hi]`` from the whole record's FFTs.

    A sweep excites each frequency once, from rest, and the record runs on after it ends, so the ratio
    of the unwindowed transforms is the frequency response without the leakage a windowed average
    suffers at the sweep's low end.  Bins where the input has less than 1/1000 of its peak are left out.
    """
    dt = float(np.median(np.diff(t_s)))
    uu = np.fft.rfft(u - u[0])
    yy = np.fft.rfft(y - y[0])
    f = np.fft.rfftfreq(len(u), dt)
    strong = np.abs(uu) >= 1e-3 * float(np.max(np.abs(uu)) or 1.0)
    keep = (f >= f_lo) & (f <= f_hi) & strong
    with np.errstate(divide="ignore", invalid="ignore"):
        h = yy[keep] / uu[keep]
    ok = np.isfinite(h)
    return f[keep][ok], h[ok]


def _log_points(f: np.ndarray, h: np.ndarray, f_lo: float, f_hi: float) -> tuple[np.ndarray, np.ndarray]:
    """The estimate at log-spaced frequencies (the mean of the bins near each)."""
    if len(f) == 0:
        return f, h
    n = max(2, int(round(POINTS_PER_DECADE * math.log10(f_hi / f_lo))) + 1)
    edges = np.geomspace(f_lo, f_hi, n + 1)
    fo, ho = [], []
    for a, b in zip(edges[:-1], edges[1:]):
        sel = (f >= a) & (f < b)
        if np.any(sel):
            fo.append(float(np.exp(np.mean(np.log(f[sel])))))
            ho.append(complex(np.mean(h[sel])))
    return np.asarray(fo), np.asarray(ho)


def bandwidth_Hz(f: np.ndarray, mag: np.ndarray) -> float | None:
    """Lowest frequency where ``mag`` falls below 1/sqrt(2) of its low-frequency value (log-interpolated)."""
    if len(f) < 2:
        return None
    ref = float(mag[0])
    level = ref / math.sqrt(2.0)
    below = np.flatnonzero(mag < level)
    if len(below) == 0 or below[0] == 0:
        return None
    i = below[0]
    lf0, lf1 = math.log(f[i - 1]), math.log(f[i])
    m0, m1 = 20 * math.log10(mag[i - 1]), 20 * math.log10(mag[i])
    target = 20 * math.log10(level)
    x = lf0 + (target - m0) * (lf1 - lf0) / (m1 - m0) if m1 != m0 else lf0
    return float(math.exp(x))


def phase_margin_deg(f: np.ndarray, h: np.ndarray) -> tuple[float | None, float | None]:
    """``(phase margin, crossover frequency)`` of the unity-feedback open loop L = T / (1 - T), or Nones."""
    with np.errstate(divide="ignore", invalid="ignore"):
        loop = h / (1.0 - h)
    mag = np.abs(loop)
    cross = np.flatnonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))
    if len(cross) == 0:
        return None, None
    i = cross[0]
    lf0, lf1 = math.log(f[i]), math.log(f[i + 1])
    a0, a1 = math.log(mag[i]), math.log(mag[i + 1])
    w = (0.0 - a0) / (a1 - a0) if a1 != a0 else 0.0
    fc = math.exp(lf0 + w * (lf1 - lf0))
    ph = np.unwrap(np.angle(loop))
    phase = ph[i] + w * (ph[i + 1] - ph[i])
    pm = 180.0 + math.degrees(phase)
    pm = (pm + 180.0) % 360.0 - 180.0
    return float(pm), float(fc)


def frequency_response(t_s: np.ndarray, u: np.ndarray, y: np.ndarray, f_lo: float, f_hi: float) -> dict[str, Any]:
    """The estimated transfer y/u at log-spaced frequencies in ``[f_lo, f_hi]``: magnitude, phase (deg)."""
    f, h = _spectra(np.asarray(t_s, float), np.asarray(u, float), np.asarray(y, float), f_lo, f_hi)
    fo, ho = _log_points(f, h, f_lo, f_hi)
    phase = np.degrees(np.unwrap(np.angle(ho))) if len(ho) else np.zeros(0)
    return {"frequency_Hz": [float(x) for x in fo], "magnitude": [float(abs(x)) for x in ho],
            "phase_deg": [float(x) for x in phase], "complex": ho}


def closed_loop_response(t_s: np.ndarray, force_ref_N: np.ndarray, force_N: np.ndarray, f0_Hz: float,
                         f1_Hz: float) -> dict[str, Any]:
    """Closed-loop T(f) = F / F_ref over the sweep, its -3 dB bandwidth and the phase-margin estimate."""
    lo, hi = min(f0_Hz, f1_Hz), max(f0_Hz, f1_Hz)
    fr = frequency_response(t_s, force_ref_N, force_N, lo, hi)
    h = fr.pop("complex")
    f = np.asarray(fr["frequency_Hz"])
    mag = np.asarray(fr["magnitude"])
    fr["bandwidth_Hz"] = bandwidth_Hz(f, mag)
    pm, fc = phase_margin_deg(f, h) if len(h) > 1 else (None, None)
    fr["phase_margin_deg"], fr["crossover_Hz"] = pm, fc
    fr["f0_Hz"], fr["f1_Hz"] = lo, hi
    return fr


def disturbance_rejection(t_s: np.ndarray, x_L_m: np.ndarray, error_N: np.ndarray, f0_Hz: float,
                          f1_Hz: float) -> dict[str, Any]:
    """|force error / disturbance velocity| (N per m/s) across the sweep, and its largest value."""
    t = np.asarray(t_s, float)
    v = np.gradient(np.asarray(x_L_m, float), t)
    lo, hi = min(f0_Hz, f1_Hz), max(f0_Hz, f1_Hz)
    fr = frequency_response(t, v, np.asarray(error_N, float), lo, hi)
    fr.pop("complex")
    mags = fr["magnitude"]
    fr["max_N_per_mps"] = max(mags) if mags else None
    fr["f0_Hz"], fr["f1_Hz"] = lo, hi
    return fr


def run_response(condition: Any, t_s: np.ndarray, force_ref_N: np.ndarray, force_N: np.ndarray,
                 x_L_m: np.ndarray) -> dict[str, Any] | None:
    """What a run's condition allows: ``{"step": ..., "frequency": ..., "disturbance": ...}`` (None: nothing)."""
    out: dict[str, Any] = {}
    fp, dp = condition.force, condition.disturbance
    n = len(t_s)
    if n < 16:
        return None
    if fp.kind == "step":
        out["step"] = step_response(t_s, force_N, float(fp.params["at_s"]), float(fp.params["value"]))
    if fp.kind == "chirp":
        sel = _sweep_window(t_s, fp.params)
        if np.count_nonzero(sel) >= 64:
            out["frequency"] = closed_loop_response(t_s[sel], force_ref_N[sel], force_N[sel],
                                                    float(fp.params["f0_Hz"]), float(fp.params["f1_Hz"]))
    if dp.kind == "chirp":
        sel = _sweep_window(t_s, dp.params)
        if np.count_nonzero(sel) >= 64:
            out["disturbance"] = disturbance_rejection(t_s[sel], x_L_m[sel], force_ref_N[sel] - force_N[sel],
                                                       float(dp.params["f0_Hz"]), float(dp.params["f1_Hz"]))
    return out or None


def _sweep_window(t_s: np.ndarray, p: Any) -> np.ndarray:
    """From the sweep's start to the end of the run (the response to its last cycles included)."""
    return t_s >= float(p.get("start_s", 0.0))
