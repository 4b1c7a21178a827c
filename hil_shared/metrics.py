"""Run metrics as pure functions over numpy arrays.

The emulator computes its summary (``emulator.json``) with these functions
from the per-step arrays it logs during a run; the same functions applied to
the arrays of a recording (:func:`hil_shared.recording.read_recording`) give
the same figures, so a run can be re-analysed later without re-running it.

Conventions: every function takes plain arrays, ignores non-finite samples
where it says so, and returns plain Python floats/ints (JSON-ready) with
``None`` where a figure is undefined (empty window, no samples).

The paper's evaluation indexes (section V) are the maximum and the mean of
``|F_ref - F|`` over the evaluation window; the reduction (elimination) rate
of a controller against PID is ``(E_pid - E_ctrl) / E_pid * 100 %``.
"""

from __future__ import annotations

import math
from typing import Iterable

import numpy as np

__all__ = [
    "force_error_stats",
    "paper_force_N",
    "PAPER_FORCE_FILTER_HZ",
    "percentiles",
    "latency_stats_us",
    "lateness_stats_us",
    "count_overruns",
    "reduction_rate_pct",
    "finite_min_max",
    "low_chamber_pressure_mean",
    "steps_at_limit",
]

#: percentile levels reported for timing figures, and their key names
TIMING_PERCENTILES = ((50.0, "p50"), (99.0, "p99"), (99.9, "p99_9"))


def _f(value) -> float | None:
    """A JSON-ready float (None for NaN/inf)."""
    value = float(value)
    return value if math.isfinite(value) else None


#: the paper's force measurement filters each chamber pressure with a second-order Butterworth low pass
#: (Sec. IV-A: "the second order Butterworth filtering method is used to filter the collected signal");
#: the cutoff is the reference firmware's pressure filter (dut_adapters/reference: 150 Hz at 1 kHz)
PAPER_FORCE_FILTER_HZ = 150.0


def paper_force_N(p1_Pa: np.ndarray, p2_Pa: np.ndarray, A1_m2: float, A2_m2: float, period_s: float,
                  cutoff_Hz: float = PAPER_FORCE_FILTER_HZ) -> np.ndarray:
    """The force as the paper computes it: ``F = A1 p1 - A2 p2`` from the measured chamber pressures (eq. 24).

    Each pressure passes a causal 2nd-order Butterworth low pass at ``cutoff_Hz`` (bilinear,
    prewarped), started at rest on its first sample, as the paper's controller filters its
    sensor signals.  Non-finite samples propagate (a diverged run stays non-finite).
    """
    from scipy import signal

    p1 = np.asarray(p1_Pa, dtype=float)
    p2 = np.asarray(p2_Pa, dtype=float)
    if p1.shape != p2.shape:
        raise ValueError(f"paper_force_N: shapes differ: p1 {p1.shape}, p2 {p2.shape}")
    if p1.size == 0:
        return np.zeros(0)
    nyquist = 0.5 / period_s
    if not 0.0 < cutoff_Hz < nyquist:
        raise ValueError(f"paper_force_N: cutoff {cutoff_Hz} Hz must lie in (0, {nyquist:g}) Hz at period {period_s} s")
    b, a = signal.butter(2, cutoff_Hz / nyquist)
    zi = signal.lfilter_zi(b, a)
    out = []
    for p in (p1, p2):
        first = p[0] if math.isfinite(p[0]) else 0.0
        out.append(signal.lfilter(b, a, p, zi=zi * first)[0])
    return A1_m2 * out[0] - A2_m2 * out[1]


def force_error_stats(
    t_s: np.ndarray,
    force_ref_N: np.ndarray,
    force_N: np.ndarray,
    settle_s: float = 0.0,
) -> dict:
    """Max, mean and RMS of ``|F_ref - F|`` over the window ``t_s >= settle_s``.

    Returns ``{"max_N", "mean_N", "rms_N", "n", "nonfinite"}``; the three
    figures are None when the window holds no finite sample.  A non-finite
    force inside the window (a diverged plant) makes every figure None and
    is counted in ``nonfinite``: a NaN force must never pass as small error.
    """
    t = np.asarray(t_s, dtype=float)
    ref = np.asarray(force_ref_N, dtype=float)
    f = np.asarray(force_N, dtype=float)
    if not (t.shape == ref.shape == f.shape):
        raise ValueError(f"force_error_stats: shapes differ: t_s {t.shape}, force_ref_N {ref.shape}, force_N {f.shape}")
    window = t >= settle_s
    err = np.abs(ref[window] - f[window])
    n = int(err.size)
    nonfinite = int(np.count_nonzero(~np.isfinite(err)))
    if n == 0 or nonfinite:
        return {"max_N": None, "mean_N": None, "rms_N": None, "n": n, "nonfinite": nonfinite}
    return {
        "max_N": _f(err.max()),
        "mean_N": _f(err.mean()),
        "rms_N": _f(np.sqrt(np.mean(err * err))),
        "n": n,
        "nonfinite": 0,
    }


def percentiles(values: np.ndarray, levels: Iterable[tuple[float, str]] = TIMING_PERCENTILES,
                scale: float = 1.0) -> dict:
    """Percentiles (and max, and count) of the finite entries of ``values``, times ``scale``.

    ``levels`` are ``(percent, key)`` pairs.  Uses numpy's default (linear)
    interpolation, so ``p50 <= p99 <= p99_9 <= max`` always holds.  Every
    figure is None when there is no finite entry.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    out: dict = {}
    if v.size == 0:
        for _, key in levels:
            out[key] = None
        out["max"] = None
        out["n"] = 0
        return out
    qs = [q for q, _ in levels]
    pv = np.percentile(v, qs)
    for (_, key), x in zip(levels, pv):
        out[key] = _f(x * scale)
    out["max"] = _f(v.max() * scale)
    out["n"] = int(v.size)
    return out


def lateness_stats_us(lateness_ns: np.ndarray) -> dict:
    """Tick lateness percentiles in microseconds (p50, p99, p99_9, max, n)."""
    return percentiles(lateness_ns, scale=1e-3)


def latency_stats_us(latency_ns: np.ndarray) -> dict:
    """Command latency percentiles in microseconds; NaN entries (no command) are skipped."""
    return percentiles(latency_ns, scale=1e-3)


def count_overruns(lateness_ns: np.ndarray, period_ns: int) -> int:
    """Ticks that started more than one period after their planned time."""
    v = np.asarray(lateness_ns, dtype=float)
    return int(np.count_nonzero(v > period_ns))


def reduction_rate_pct(error_baseline: float, error_controller: float) -> float | None:
    """The paper's elimination rate ``(E_pid - E_ctrl) / E_pid * 100`` in percent."""
    if error_baseline is None or error_controller is None or not error_baseline:
        return None
    return _f((error_baseline - error_controller) / error_baseline * 100.0)


def finite_min_max(*arrays: np.ndarray) -> tuple[float | None, float | None]:
    """Smallest and largest finite value over several arrays (None, None if none)."""
    lo, hi = math.inf, -math.inf
    for a in arrays:
        v = np.asarray(a, dtype=float)
        v = v[np.isfinite(v)]
        if v.size:
            lo = min(lo, float(v.min()))
            hi = max(hi, float(v.max()))
    return (_f(lo) if lo != math.inf else None, _f(hi) if hi != -math.inf else None)


def low_chamber_pressure_mean(t_s: np.ndarray, p1_Pa: np.ndarray, p2_Pa: np.ndarray,
                              settle_s: float = 0.0) -> float | None:
    """Mean over ``t_s >= settle_s`` of ``min(p1, p2)``: the pressure of the chamber that is not working.

    A PCDS holds its low chamber at the tank pressure with that chamber's valve
    loop (the paper's rig: 5 bar) while the pump builds the force in the other;
    a valve loop that feeds the low chamber instead raises this figure to a good
    part of the supply.  None when the window holds no finite sample.
    """
    t = np.asarray(t_s, dtype=float)
    low = np.minimum(np.asarray(p1_Pa, dtype=float), np.asarray(p2_Pa, dtype=float))[t >= settle_s]
    low = low[np.isfinite(low)]
    return _f(low.mean()) if low.size else None


def steps_at_limit(u: np.ndarray, limit: float, resolution: float = 0.0) -> int:
    """Steps whose command ``|u|`` sits at ``limit`` (within ``resolution``): an actuator driven to its stop."""
    v = np.asarray(u, dtype=float)
    return int(np.count_nonzero(np.abs(v[np.isfinite(v)]) >= limit - resolution))
