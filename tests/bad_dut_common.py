"""A small, correct DUT loop that the ``tests/bad_dut_*.py`` programs break in one way each.

Written only against docs/dut.md (kernel protocol + bus, no dut_adapters), like
``tests/dut_minimal.py``: heartbeat every 20 ms, answers every ForceSetpoint
with zero commands, exits 0 on PlantStatus finished / safe_stop or SIGTERM.
``run(on_step=...)`` calls ``on_step(dut, step)`` before each answer; the hook
may return ``"skip"`` (send no answer), a ``(drive_V, valve1_V, valve2_V)`` to
send instead (any floats: NaN, out of range), or None (normal answer).
``BAD_AFTER_STEPS`` (env) is the step the misbehaviour starts at (default 300).
"""

from __future__ import annotations

import json
import os
import signal
import time

from hil_shared.bus import BusConfig, BusEndpoint
from hil_shared.protocol.codec import Protocol

BAD_AFTER_STEPS = int(os.environ.get("BAD_AFTER_STEPS", "300"))


class Dut:
    def __init__(self, ready: bool = True) -> None:
        self.proto = Protocol(os.environ.get("HIL_DBC") or None)
        self.ep = BusEndpoint(BusConfig.from_env(), "bad-dut")
        self.stop = False
        self.ready = ready
        self.state = 0
        self.counter = 0
        self.hb = 0
        self.t0 = time.monotonic()
        self.next_hb = 0.0
        self.heartbeat_on = True
        self.exit_reason = None
        self.report_extra: dict = {}
        signal.signal(signal.SIGTERM, self._on_sigterm)

    def _on_sigterm(self, *_):
        self.exit_reason = self.exit_reason or "sigterm"
        self.stop = True

    def heartbeat(self) -> None:
        now = time.monotonic()
        if self.heartbeat_on and now >= self.next_hb:
            self.ep.send(self.proto.can_message("DutHeartbeat", {"State": self.state, "FaultCode": 0,
                                                                 "Uptime": int((now - self.t0) * 1000)}, self.hb))
            self.hb += 1
            self.next_hb = now + 0.02

    def send_command(self, step: int, drive_V: float, valve1_V: float, valve2_V: float) -> None:
        """Encode by hand-free codec when in range; raw 14-bit fields otherwise (NaN -> the wire's extreme)."""
        def raw(v: float) -> float:
            mV = v * 1000.0
            if mV != mV:
                return 16382.0  # what a firmware casting NaN might put on the wire: the extreme
            return float(max(-16384.0, min(16382.0, round(mV / 2.0) * 2)))
        sig = {"StepEcho": step % 1024, "DriveCmd": raw(drive_V), "Valve1Cmd": raw(valve1_V),
               "Valve2Cmd": raw(valve2_V)}
        self.ep.send(self.proto.can_message("DutCommand", sig, self.counter))
        self.counter += 1

    def run(self, on_step=None, on_idle=None) -> int:
        while not self.stop:
            self.heartbeat()
            if on_idle is not None:
                on_idle(self)
            if not self.ep.wait_readable(0.0002):
                continue
            for msg in self.ep.poll():
                d = self.proto.decode(msg)
                if d.status != "ok":
                    continue
                if d.name == "PlantStatus":
                    if self.ready:
                        self.state = max(self.state, 1)
                    if d.signals["State"] in (2, 3):
                        self.exit_reason = self.exit_reason or (
                            "plant_safe_stop" if d.signals["State"] == 2 else "plant_finished")
                        self.stop = True
                elif d.name == "ForceSetpoint":
                    self.state = 2
                    step = int(d.signals["Step"])
                    cmd = on_step(self, step) if on_step is not None else None
                    if cmd == "skip":
                        continue
                    self.send_command(step, *(cmd or (0.0, 0.0, 0.0)))
        self.ep.close()
        path = os.environ.get("HIL_DUT_REPORT")
        if path:
            with open(path, "w") as fh:
                json.dump({"format": "hil.dut_report/1", "name": "bad_dut", "exit_reason": self.exit_reason,
                           "exit_code": 0, **self.report_extra}, fh)
        return 0
