"""A minimal plant side of the run protocol, for testing DUT processes without the emulator.

Test code only: it sends PlantStatus/PlantAnalog/PlantMotion/ForceSetpoint
exactly as docs/dut.md describes and collects the DUT's answers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from hil_shared.bus import BusConfig, BusEndpoint
from hil_shared.protocol.codec import default_protocol


@dataclass
class PlantDouble:
    bus: BusConfig
    ep: BusEndpoint = field(init=False)
    heartbeats: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    sent: dict = field(default_factory=lambda: {"PlantAnalog": 0, "PlantMotion": 0, "ForceSetpoint": 0, "PlantStatus": 0})

    def __post_init__(self) -> None:
        self.ep = BusEndpoint(self.bus, "plant-double")
        self.proto = default_protocol()
        self._status_counter = 0

    def close(self) -> None:
        self.ep.close()

    def send(self, name: str, signals: dict, counter: int) -> None:
        self.ep.send(self.proto.can_message(name, signals, counter))
        self.sent[name] += 1

    def status(self, state: int, step: int = 0, reason: int = 0) -> None:
        self.send("PlantStatus", {"State": state, "Reason": reason, "Step": step}, self._status_counter)
        self._status_counter += 1

    def drain(self) -> None:
        for msg in self.ep.poll():
            d = self.proto.decode(msg)
            if d.name == "DutHeartbeat" and d.status == "ok":
                self.heartbeats.append(d.signals)
            elif d.name == "DutCommand" and d.status == "ok":
                self.commands.append(d.signals)

    def wait_ready(self, timeout_s: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.status(0)
            end = time.monotonic() + 0.02
            while time.monotonic() < end:
                self.ep.wait_readable(0.005)
                self.drain()
                if any(hb["State"] in (1, 2) for hb in self.heartbeats):
                    return True
        return False

    def step(self, n: int, p1_mV: float = 1000.0, p2_mV: float = 700.0, tank_mV: float = 625.0,
             xl_mV: float = 5000.0, speed_rpm: float = 0.0, force_ref_N: float = 0.0,
             timeout_s: float = 2.0, send_analog: bool = True, send_motion: bool = True) -> dict | None:
        """Send step n's frames; return the DUT command answering it (None on timeout)."""
        c = n % 16
        if send_analog:
            self.send("PlantAnalog", {"P1Voltage": p1_mV, "P2Voltage": p2_mV, "TankVoltage": tank_mV}, c)
        if send_motion:
            self.send("PlantMotion", {"LoadPosVoltage": xl_mV, "MotorSpeed": speed_rpm, "Step": n % 65536}, c)
        self.send("ForceSetpoint", {"ForceRef": force_ref_N, "Step": n % 65536}, c)
        return self.await_command(n, timeout_s)

    def await_command(self, n: int, timeout_s: float = 2.0) -> dict | None:
        """The DUT command answering step n (None if none arrives within ``timeout_s``)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.ep.wait_readable(0.01)
            self.drain()
            for cmd in self.commands:
                if cmd["StepEcho"] == n % 1024:
                    self.commands.remove(cmd)
                    return cmd
        return None
