"""Shipped test doubles: DUTs that speak the run protocol with scripted behaviour (as cantools ships a tester).

For testing a harness set-up, a CI pipeline or the emulator itself without a
controller in the loop:

* :class:`ConstantFirmware` answers every step with fixed command voltages, or
  with a proportional force loop on the drive (``kp``; force from the pressure
  voltages through a plain sensor model);
* :class:`ScriptedNode` is the runtime's node with misbehaviour switches: go
  silent (keep the heartbeat, stop answering) after N steps, stop the heartbeat
  after N steps, never get ready, report a fault from step N;
* :class:`ReplayFirmware` answers each step with the command a recorded DUT sent
  for it (from a run directory, a recording or a CAN log): the plant side of a
  run replayed open loop (``hil replay``).

``python -m dut_adapters.launch.doubles [--drive V] [--kp K] [--silent-after N] ...`` runs
one as a process (the bus from ``HIL_CAN_*``, like any DUT).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass

from dut_adapters.runtime.firmware import Firmware, WireInputs
from dut_adapters.runtime.node import DutNode
from hil_shared import settings
from hil_shared.protocol import command_limit_V
from hil_shared.settings import setting

D = ("dut",)
#: the command limit of drive and valves [V] (the DBC's CommandLimit)
U_MAX_V = command_limit_V()


@dataclass(frozen=True)
class DoubleOptions:
    """What the double does (commands) and how it misbehaves."""

    drive: float = setting(0.0, "constant drive command", unit="V", min=-U_MAX_V, max=U_MAX_V, scopes=D)
    valve1: float = setting(0.0, "constant valve 1 command", unit="V", min=-U_MAX_V, max=U_MAX_V, scopes=D)
    valve2: float = setting(0.0, "constant valve 2 command", unit="V", min=-U_MAX_V, max=U_MAX_V, scopes=D)
    kp: float | None = setting(None, "proportional force loop on the drive instead of a constant drive",
                               unit="V/N", min=0.0, max=1.0, scopes=D)
    sensor_gain_mV_per_Pa: float = setting(4e-4, "the double's chamber pressure sensor gain (for kp)",
                                           unit="mV/Pa", min=1e-9, max=1.0, scopes=D)
    a1_m2: float = setting(4.909e-4, "rodless piston area (for kp)", unit="m^2", min=1e-6, max=1.0, scopes=D)
    a2_m2: float = setting(3.369e-4, "rod-side annulus area (for kp)", unit="m^2", min=1e-6, max=1.0, scopes=D)
    silent_after: int | None = setting(None, "stop answering (keep the heartbeat) after N steps", type=int,
                                       min=0, scopes=D)
    heartbeat_stop_after: int | None = setting(None, "stop the heartbeat (keep answering) after N steps",
                                               type=int, min=0, scopes=D)
    no_ready: bool = setting(False, "never leave state init", type=bool, scopes=D)
    fault_at: int | None = setting(None, "report state fault (code internal) from step N", type=int, min=0,
                                   scopes=D)
    replay: str | None = setting(None, "answer each step with the command recorded for it (a run directory, a "
                                 "recording or a CAN log)", kind="path", scopes=D)

    def __post_init__(self) -> None:
        settings.check(self, "test double options")


class ConstantFirmware(Firmware):
    """Fixed commands, or a P force loop on the drive (``kp``)."""

    def __init__(self, o: DoubleOptions) -> None:
        self.o = o
        self.name = "double:constant" if o.kp is None else "double:p-loop"

    def step(self, w: WireInputs) -> tuple[float, float, float]:
        o = self.o
        drive = o.drive
        if o.kp is not None:
            force = (o.a1_m2 * w.p1_mV - o.a2_m2 * w.p2_mV) / o.sensor_gain_mV_per_Pa
            drive = max(-U_MAX_V, min(U_MAX_V, o.kp * (w.force_ref_N - force)))
        return drive, o.valve1, o.valve2


class ReplayFirmware(Firmware):
    """The recorded DUT's answer to each step, open loop (zeros for a step with no recorded answer)."""

    def __init__(self, source: str) -> None:
        from hil_shared.recording.canlog import replay_commands

        self.source = source
        self.table = replay_commands(source)
        self.name = "double:replay"
        self.missing = 0

    def step(self, w: WireInputs) -> tuple[float, float, float]:
        cmd = self.table.get(w.step)
        if cmd is None:
            self.missing += 1
            return 0.0, 0.0, 0.0
        return cmd

    def describe(self) -> dict:
        return {"name": self.name, "source": str(self.source), "steps_recorded": len(self.table),
                "steps_without_record": self.missing}


class ScriptedNode(DutNode):
    """The runtime's node, misbehaving on purpose as :class:`DoubleOptions` says."""

    def __init__(self, firmware: Firmware, options, protocol, send, script: DoubleOptions, **kw) -> None:
        super().__init__(firmware, options, protocol, send, **kw)
        self.script = script

    def heartbeat(self) -> None:
        s = self.script
        if s.heartbeat_stop_after is not None and self.answered >= s.heartbeat_stop_after:
            return
        if s.no_ready and self.state != self.STATE["fault"]:
            self.state = self.STATE["init"]
        if s.fault_at is not None and self.answered >= s.fault_at and self.fault is None:
            self._set_fault("internal", f"scripted fault at step {self._step}")
            return
        super().heartbeat()

    def _send_command(self, step: int, drive_V: float, valve1_V: float, valve2_V: float) -> None:
        s = self.script
        if s.silent_after is not None and self.answered >= s.silent_after:
            return
        super()._send_command(step, drive_V, valve1_V, valve2_V)


def main(argv: list[str] | None = None) -> int:
    from dut_adapters.runtime import loop

    def add(p):
        settings.add_arguments(p, DoubleOptions, title="test double")

    def make(args, runtime_options):
        o = settings.load(DoubleOptions, args=args, use_env=False)
        return ReplayFirmware(o.replay) if o.replay else ConstantFirmware(o)

    def make_node(args, firmware, runtime_options, protocol, send):
        script = settings.load(DoubleOptions, args=args, use_env=False)
        return ScriptedNode(firmware, runtime_options, protocol, send, script)

    return loop.main("python -m dut_adapters.launch.doubles", __doc__.split("\n\n")[0], add, make, argv,
                     make_node=make_node)


if __name__ == "__main__":
    sys.exit(main())
