"""Fault injection at run time: apply a validated :class:`~hil_shared.faults.FaultSchedule` per step.

The loop calls :meth:`FaultInjector.on_step` once per step (only when anything is
scheduled), :meth:`FaultInjector.apply_sensors` on each reading (only while a
sensor fault is active), and the link passes its outgoing frames through
:class:`BusFaults` (only while a bus fault is active), so a run without faults
pays nothing.  The fault-table format itself is the kernel's (:mod:`hil_shared.faults`).
"""

from __future__ import annotations

import random
from dataclasses import replace
from typing import Callable, Sequence

from hil_shared.faults import (BusFault,
                        FaultSchedule, SensorFault)

__all__ = ["FaultInjector", "BusFaults"]


class BusFaults:
    """Filter on the plant's outgoing frames while bus faults are active.

    :meth:`outgoing` gets the frame the link would send (message name, the
    encoded bytes, the encoder to re-encode with another counter) and returns
    the list of ``(payload, status)`` to put on the bus now: empty when
    dropped or held back, the held-back frames of an earlier step when their
    delay is over, two copies when duplicated, a flipped CRC byte
    (status ``fault_corrupt_crc``) when corrupted.  Counts what it did per
    message and mode in :attr:`counts`.
    """

    def __init__(self, seed: int = 0) -> None:
        self.active: dict[str, list[BusFault]] = {}
        self.step = 0
        self._rng = random.Random(seed)
        self._held: dict[str, list[tuple[int, bytes]]] = {}
        self._frozen: dict[int, int] = {}  # fault index -> frozen counter
        self.counts: dict[str, dict[str, int]] = {}

    def set_active(self, step: int, faults: Sequence[BusFault]) -> None:
        self.step = step
        active: dict[str, list[BusFault]] = {}
        for f in faults:
            active.setdefault(f.message, []).append(f)
        self.active = active
        live = {f.index for f in faults}
        self._frozen = {i: c for i, c in self._frozen.items() if i in live}

    def affects(self, name: str) -> bool:
        return name in self.active or bool(self._held.get(name))

    def _count(self, name: str, what: str, n: int = 1) -> None:
        d = self.counts.setdefault(name, {})
        d[what] = d.get(what, 0) + n

    def outgoing(self, name: str, payload: bytes, counter: int,
                 encode: Callable[[int], bytes]) -> list[tuple[bytes, str]]:
        out: list[tuple[bytes, str]] = []
        held = self._held.get(name)
        if held:
            due = [p for s, p in held if s <= self.step]
            if due:
                self._held[name] = [(s, p) for s, p in held if s > self.step]
                out.extend((p, "fault_delayed") for p in due)
        faults = self.active.get(name, ())
        copies = 1
        status = "ok"
        for f in faults:
            mode = f.mode
            if mode == "freeze_counter":
                c = self._frozen.setdefault(f.index, counter)
                if c != counter:
                    payload = encode(c)
                    status = "fault_frozen_counter"
                    self._count(name, "counter_frozen")
            elif mode == "drop":
                if f.fraction >= 1.0 or self._rng.random() < f.fraction:
                    self._count(name, "dropped")
                    return out
            elif mode == "delay":
                self._held.setdefault(name, []).append((self.step + f.steps, payload))
                self._count(name, "delayed")
                return out
            elif mode == "duplicate":
                if f.fraction >= 1.0 or self._rng.random() < f.fraction:
                    copies = 2
                    self._count(name, "duplicated")
            elif mode == "corrupt_crc":
                if f.fraction >= 1.0 or self._rng.random() < f.fraction:
                    payload = bytes([payload[0] ^ 0xFF]) + bytes(payload[1:])
                    status = "fault_corrupt_crc"
                    self._count(name, "corrupted")
        out.extend([(payload, status)] * copies)
        return out


class FaultInjector:
    """Applies a :class:`FaultSchedule` step by step.

    ``plant`` gets the actuator faults, ``on_event(kind, detail)`` one
    ``fault`` event when each fault starts and one ``fault_end`` when a timed
    one ends.  :attr:`bus` is the :class:`BusFaults` filter for the link
    (None when no bus fault is scheduled).
    """

    def __init__(self, schedule: FaultSchedule, plant, on_event: Callable[[str, dict], None] | None = None,
                 seed: int = 0) -> None:
        self.schedule = schedule
        self.plant = plant
        self.on_event = on_event
        self._actuator = sorted(schedule.actuator, key=lambda f: f.step)
        self._ai = 0
        self._timed: list = sorted(list(schedule.sensor) + list(schedule.bus), key=lambda f: f.start)
        self._live: list = []
        self.sensor_active: list[SensorFault] = []
        self.bus = BusFaults(seed) if schedule.bus else None
        self._stuck: dict[int, float] = {}
        self._noise = random.Random(seed + 1)
        self._last_reading = None
        self.applied: list[dict] = []  # every start/end, for the summary

    def _event(self, kind: str, detail: dict) -> None:
        self.applied.append({"event": kind, **detail})
        if self.on_event is not None:
            self.on_event(kind, detail)

    def on_step(self, step: int) -> None:
        """Start and end the faults due at ``step`` (call once per step, before its frames go out)."""
        acts = self._actuator
        while self._ai < len(acts) and acts[self._ai].step <= step:
            f = acts[self._ai]
            self.plant.set_actuator_fault(**f.settings)
            self._event("fault", {"step": step, "fault": "actuator", "index": f.index, "set": dict(f.settings)})
            self._ai += 1
        changed = False
        while self._timed and self._timed[0].start <= step:
            f = self._timed.pop(0)
            self._live.append(f)
            changed = True
            self._event("fault", {"step": step, "fault": "sensor" if isinstance(f, SensorFault) else "bus",
                                  "index": f.index, **_describe(f)})
        if self._live:
            ended = [f for f in self._live if f.end is not None and f.end <= step]
            for f in ended:
                self._live.remove(f)
                self._stuck.pop(f.index, None)
                changed = True
                self._event("fault_end", {"step": step, "fault": "sensor" if isinstance(f, SensorFault) else "bus",
                                          "index": f.index, **_describe(f)})
        if changed:
            self.sensor_active = [f for f in self._live if isinstance(f, SensorFault)]
            if self.bus is not None:
                self.bus.set_active(step, [f for f in self._live if isinstance(f, BusFault)])
        if self.bus is not None:
            self.bus.step = step

    def apply_sensors(self, reading):
        """The reading as the faulty sensors deliver it (the same object when no sensor fault is active)."""
        if not self.sensor_active:
            return reading
        changes: dict[str, float] = {}
        for f in self.sensor_active:
            name = f.field_name
            v = changes.get(name, getattr(reading, name))
            mode = f.mode
            if mode == "stuck_at":
                v = self._stuck.setdefault(f.index, v if f.value is None else f.value)
            elif mode == "offset":
                v = v + f.value
            elif mode == "gain":
                v = v * f.value
            elif mode == "noise":
                v = v + self._noise.gauss(0.0, f.value)
            else:  # open, short
                v = f.value
            changes[name] = v
        return replace(reading, **changes)

    def summary(self) -> dict:
        """``{scheduled, applied, bus_counts}``: live objects, filled as the run goes."""
        return {"scheduled": list(self.schedule.tables), "applied": self.applied,
                "bus_counts": self.bus.counts if self.bus is not None else {}}


def _describe(f) -> dict:
    if isinstance(f, SensorFault):
        d = {"channel": f.channel, "mode": f.mode}
        if f.value is not None:
            d["value"] = f.value
    else:
        d = {"message": f.message, "mode": f.mode}
        if f.mode in ("drop", "duplicate", "corrupt_crc"):
            d["fraction"] = f.fraction
        if f.mode == "delay":
            d["steps"] = f.steps
    d["until_step"] = f.end
    return d
