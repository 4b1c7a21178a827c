"""One time base for every message of a recording: which ``log_time`` a step, a frame or an event gets.

Two time bases, chosen per recording:

* ``"simulated"`` (lockstep): step ``n`` is at ``n T`` (the tick's ``planned_ns``,
  which the lockstep emulator sets to the simulated time).  A frame seen on the
  wall clock goes to the step during which it was seen (the last tick whose wall
  time ``actual_ns`` is not after it) at a fixed offset of its message in that
  step (:class:`FrameSlots`: the plant's messages first, then the DUT's, as the
  DBC lists them), 1 us later for each earlier frame of the same message in the
  same step.  No wall time enters a frame's log time, so two identical lockstep
  runs place their frames identically.  Before the first tick (the start-up
  handshake) the step is -1 and the time is the offset alone.  An event gets its
  step's time plus the wall time elapsed since the tick, capped at ``T - 1 ns``.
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

from collections.abc import Sequence

import numpy as np

TIME_BASES = ("simulated", "run_clock")
_WINDOW = 8192  # ticks kept for mapping (a block holds at most a few thousand)


_SLOT_KEYS = 1 << 16  # (step, slot) -> one integer key
REPEAT_NS = 1000  # a repeated message in the same step: 1 us after the one before


class FrameSlots:
    """Where in its step each message's frames sit in simulated time: slot ``k`` of ``m`` at ``k T / (m + 1)``.

    ``order`` is the message names in the order they occur in a step (the plant's
    frames, then the DUT's answer); a frame of any other name (or none) takes the
    last slot.  ``slot_ns`` is rounded down to whole microseconds, so that a CAN
    log with microsecond timestamps shows each offset exactly.
    """

    def __init__(self, order: Sequence[str], period_ns: int) -> None:
        self.order = tuple(order)
        self.index = {name: k for k, name in enumerate(self.order)}
        self.slot_ns = max(REPEAT_NS, int(period_ns) // (len(self.order) + 1) // REPEAT_NS * REPEAT_NS)

    def slot(self, names: Sequence[str | None]) -> np.ndarray:
        """Slot number of each frame by its message name."""
        other = len(self.order)
        return np.fromiter((self.index.get(n, other) for n in names), dtype=np.int64, count=len(names))

    def offset_ns(self, name: str | None) -> int:
        """Offset of a message's first frame in its step."""
        return self.index.get(name, len(self.order)) * self.slot_ns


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
        # frames already placed per (step, slot) key, for the newest step seen (a step's frames may span blocks)
        self._carry: dict[int, int] = {}
        self._carry_step = -2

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

    def frame_log_ns(self, wall_ns: np.ndarray, slot: np.ndarray, slot_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """``(log_ns, step)`` of frames seen at run-clock times ``wall_ns``, with their message slots.

        Simulated time base: the step's time plus the slot's offset plus 1 us per earlier
        frame of the same slot in the same step (counted across blocks, frames in the
        order recorded), capped inside the slot; no wall time enters.  Run clock: the
        frames' own times.
        """
        w = np.asarray(wall_ns, dtype=np.int64)
        if not self.simulated or not len(w):
            return self.wall_log_ns(w)
        s = np.asarray(slot, dtype=np.int64)
        if len(self._actual):
            i = np.searchsorted(self._actual, w, side="right") - 1
            j = np.maximum(i, 0)
            step = np.where(i < 0, -1, self._step[j])
            base = np.where(i < 0, 0, self._planned[j])
        else:
            step = np.full(len(w), -1, np.int64)
            base = np.zeros(len(w), np.int64)
        key = (step + 1) * _SLOT_KEYS + s  # one key per (step, slot)
        # rank of each frame among the earlier ones of its key: in this block, plus those of earlier blocks
        order = np.argsort(key, kind="stable")
        ks = key[order]
        first = np.r_[True, ks[1:] != ks[:-1]]
        start = np.maximum.accumulate(np.where(first, np.arange(len(ks)), 0))
        rank = np.empty(len(ks), dtype=np.int64)
        rank[order] = np.arange(len(ks)) - start
        carry = self._carry
        if carry:
            rank += np.fromiter((carry.get(k, 0) for k in key.tolist()), dtype=np.int64, count=len(key))
        newest = int(step.max())
        keys, counts = np.unique(key[step == newest], return_counts=True)
        self._carry = {k: c + (carry.get(k, 0) if newest == self._carry_step else 0)
                       for k, c in zip(keys.tolist(), counts.tolist())}
        if newest == self._carry_step:
            self._carry = {**carry, **self._carry}
        self._carry_step = newest
        offset = s * slot_ns + np.minimum(rank * REPEAT_NS, slot_ns - 1)
        return base + offset, step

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
