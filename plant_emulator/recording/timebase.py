"""One time base for every message of a recording: which ``log_time`` a step, a frame or an event gets.

Two time bases, chosen per recording:

* ``"simulated"`` (lockstep): step ``n`` is at ``n T`` (the tick's ``planned_ns``,
  which the lockstep emulator sets to the simulated time).  A frame or event seen
  on the wall clock gets the simulated time of the step during which it was seen
  (the last tick whose wall time ``actual_ns`` is not after it) plus the wall time
  elapsed since that tick, capped at ``T - 1 ns``: the frames of step ``n`` sit in
  ``[n T, (n + 1) T)``, in the order they happened.  Before the first tick (the
  start-up handshake) that is 0.
* ``"run_clock"`` (realtime): the emulator's run clock (``perf_counter_ns`` minus
  the moment the bus opened).  Frames and events keep their own times; step ``n``
  is at the planned time of tick ``n``.

Steps without a tick (the short tail the plant integrates after a safe stop) are
placed one period after each other from the last tick.  With no tick at all a
step's time is its simulated time ``t_s``.

Everything here is vectorised over the rows of one shipped block; the map keeps a
window of the most recent ticks, which is all a block ever needs because rows come
in the order they were recorded.
"""

from __future__ import annotations

import numpy as np

TIME_BASES = ("simulated", "run_clock")
_WINDOW = 8192  # ticks kept for mapping (a block holds at most a few thousand)


class TimeBase:
    """Maps steps and wall-clock times to log times (ns), fed with the ticks as they arrive."""

    def __init__(self, time_base: str, period_ns: int) -> None:
        if time_base not in TIME_BASES:
            raise ValueError(f"TimeBase: time_base {time_base!r} must be one of {TIME_BASES}")
        if period_ns <= 0:
            raise ValueError(f"TimeBase: period_ns = {period_ns!r} must be > 0")
        self.simulated = time_base == "simulated"
        self.period_ns = int(period_ns)
        self._step = np.zeros(0, dtype=np.int64)
        self._planned = np.zeros(0, dtype=np.int64)
        self._actual = np.zeros(0, dtype=np.int64)

    def add_ticks(self, step: np.ndarray, planned_ns: np.ndarray, actual_ns: np.ndarray) -> None:
        """Ticks in the order they were recorded."""
        self._step = np.concatenate([self._step, step.astype(np.int64)])[-_WINDOW:]
        self._planned = np.concatenate([self._planned, planned_ns.astype(np.int64)])[-_WINDOW:]
        self._actual = np.concatenate([self._actual, actual_ns.astype(np.int64)])[-_WINDOW:]

    def step_log_ns(self, step: np.ndarray, t_s: np.ndarray) -> np.ndarray:
        """Log time of per-step rows (``step`` numbers, simulated times ``t_s``)."""
        if not len(self._step):
            return np.maximum(np.round(np.asarray(t_s, dtype=np.float64) * 1e9), 0).astype(np.int64)
        s = np.asarray(step, dtype=np.int64)
        order = np.argsort(self._step, kind="stable")
        ks, kp = self._step[order], self._planned[order]
        i = np.searchsorted(ks, s, side="right") - 1
        i = np.clip(i, 0, len(ks) - 1)  # before the first known tick: count back from it
        return np.maximum(kp[i] + (s - ks[i]) * self.period_ns, 0)

    def wall_log_ns(self, wall_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(log_ns, step)`` of frames/events seen at run-clock times ``wall_ns``; step -1 before any tick."""
        w = np.asarray(wall_ns, dtype=np.int64)
        if not len(self._actual):
            return (np.zeros_like(w) if self.simulated else np.maximum(w, 0)), np.full(len(w), -1, np.int64)
        i = np.searchsorted(self._actual, w, side="right") - 1
        before = i < 0
        j = np.maximum(i, 0)
        step = np.where(before, -1, self._step[j])
        if not self.simulated:
            return np.maximum(w, 0), step
        offset = np.clip(w - self._actual[j], 0, self.period_ns - 1)
        log = np.where(before, 0, self._planned[j] + offset)
        return np.maximum(log, 0), step
