"""The DUT's protocol logic without I/O: frames in, frames out (``docs/dut.md`` sections 3-9).

:class:`DutNode` is given every received frame (:meth:`DutNode.on_frame`) and a
``send`` callable for what it answers; :meth:`DutNode.heartbeat` makes the 20 ms
heartbeat.  It follows the plant (state ``init`` until a PlantStatus is heard,
``ready``, ``running`` once steps arrive, ``fault`` once a fault is detected), calls
the firmware on each ForceSetpoint with the newest sensor frames, answers with one
DutCommand whose ``StepEcho`` names the step, and counts every frame.  All state
names, fault codes and signal widths come from the DBC through the codec.
"""

from __future__ import annotations

import os
import time
from typing import Any, Callable

import can

from dut_adapters.runtime.firmware import Firmware, WireInputs
from dut_adapters.runtime.options import RuntimeOptions
from dut_adapters.runtime.watchdog import Watchdog
from hil_shared.protocol.codec import Protocol
from hil_shared.protocol import command_limit_mV
from hil_shared.protocol.e2e import BusMembers, CounterMonitor, FrameStats

RX_MESSAGES = ("PlantAnalog", "PlantMotion", "ForceSetpoint", "PlantStatus")
TX_MESSAGES = ("DutCommand", "DutHeartbeat")
#: DutCommand carries commands within +-10 V at 2 mV resolution (DBC DriveCmd/Valve1Cmd/Valve2Cmd)
U_LIMIT_MV = command_limit_mV()
MAX_TIMING_SAMPLES = 2_000_000


def command_mV(volts: float) -> float:
    """A command in volts as the DutCommand signal value: saturated to +-10 V, NaN -> 0, 2 mV steps."""
    mV = volts * 1000.0
    if mV != mV:
        return 0.0
    if mV > U_LIMIT_MV:
        return U_LIMIT_MV
    if mV < -U_LIMIT_MV:
        return -U_LIMIT_MV
    return float(round(mV / 2.0) * 2)


class DutNode:
    """One DUT's side of one run; ``send(msg) -> bool`` puts a frame on the bus."""

    def __init__(self, firmware: Firmware, options: RuntimeOptions, protocol: Protocol,
                 send: Callable[[can.Message], bool], *, clock: Callable[[], float] = time.monotonic) -> None:
        self.firmware = firmware
        self.o = options
        self.proto = protocol
        self._send_frame = send
        self.clock = clock
        self.STATE = protocol.value_table("DutHeartbeat", "State")
        self.FAULT = protocol.value_table("DutHeartbeat", "FaultCode")
        self._plant_states = {v: k for k, v in protocol.value_table("PlantStatus", "State").items()}
        self._plant_reasons = {v: k for k, v in protocol.value_table("PlantStatus", "Reason").items()}
        self._state_names = {v: k for k, v in self.STATE.items()}
        self._step_modulo = protocol.modulo("ForceSetpoint", "Step")
        self._echo_modulo = protocol.modulo("DutCommand", "StepEcho")
        self.watchdog = Watchdog(options)
        self.stats: dict[str, FrameStats] = {n: FrameStats() for n in RX_MESSAGES + TX_MESSAGES}
        self.other = FrameStats()  # frames without a usable name (unknown id, extended id, error frames)
        #: this run's plant is the one sender of plant frames; anything else is counted foreign and ignored
        self.members = BusMembers(TX_MESSAGES, RX_MESSAGES)
        self._monitors = {n: CounterMonitor() for n in RX_MESSAGES}
        self.state = self.STATE["init"]
        self.fault: dict | None = None
        self.exit_reason: str | None = None
        self.stop_requested = False
        self.plant_state: str | None = None
        self.plant_reason: str | None = None
        self.plant_step: int | None = None
        self._analog: dict | None = None
        self._analog_counter = -1
        self._analog_new = False
        self._motion: dict | None = None
        self._motion_counter = -1
        self._motion_new = False
        self._step: int | None = None  # unwrapped step of the newest ForceSetpoint
        self.first_step: int | None = None
        self.answered = 0
        self.repeated_steps = 0
        self.missing_inputs = 0
        self._cmd_counter = 0
        self._hb_counter = 0
        self._tx_msgs: dict[str, can.Message] = {}
        self.step_cost_ns: list[int] = []
        self.t0 = clock()
        self.last_rx: float | None = None
        self._on_sensors = firmware.on_sensors if type(firmware).on_sensors is not Firmware.on_sensors else None
        firmware.start(options.period_s)

    # -- lifecycle ------------------------------------------------------
    def request_stop(self, reason: str) -> None:
        """End the run (signal-handler safe); the first reason given is kept."""
        if self.exit_reason is None:
            self.exit_reason = reason
        self.stop_requested = True

    def uptime_ms(self) -> int:
        return int((self.clock() - self.t0) * 1000.0) & 0xFFFFFFFF

    def silent_for(self) -> tuple[str, float] | None:
        """``("plant_never_heard" | "plant_silent", seconds)`` once a silence limit is passed, else None."""
        now = self.clock()
        if self.last_rx is None:
            if now - self.t0 > self.o.first_frame_timeout_s:
                return "plant_never_heard", now - self.t0
        elif now - self.last_rx > self.o.plant_silence_timeout_s:
            return "plant_silent", now - self.last_rx
        return None

    # -- receive --------------------------------------------------------
    def on_frame(self, msg: can.Message) -> None:
        """Decode, count and act on one received frame."""
        t_rx = time.perf_counter_ns()
        d = self.proto.decode(msg)
        name = d.name
        stats = self.stats.get(name) if name is not None else None
        if stats is None:
            if name is not None:  # a known message we never expect (another DUT's command, say)
                stats = self.stats.setdefault(name, FrameStats())
            else:
                stats = self.other
        stats.count(d.status)
        if d.status == "ok" and self.members.foreign(name, msg.channel):
            stats.foreign += 1  # another plant or DUT on this bus (a spoofed PlantStatus above all): not obeyed
            return
        if d.status != "ok":
            if d.status == "bad_crc":
                self._maybe_fault(self.watchdog.check_corrupt(name, True, self._step))
            return
        self.watchdog.check_corrupt(name, False, self._step)
        self.last_rx = self.clock()
        mon = self._monitors.get(name)
        if mon is not None:
            stats.count_sequence(mon.check(d.counter))
        sig = d.signals
        if name == "ForceSetpoint":
            self._on_setpoint(sig, d.counter, t_rx)
        elif name == "PlantAnalog":
            self._analog, self._analog_counter, self._analog_new = sig, d.counter, True
            if self._on_sensors is not None:
                self._sensor_hook(name, sig, d.counter)
        elif name == "PlantMotion":
            self._motion, self._motion_counter, self._motion_new = sig, d.counter, True
            if self._on_sensors is not None:
                self._sensor_hook(name, sig, d.counter)
        elif name == "PlantStatus":
            self._on_status(sig)

    def _sensor_hook(self, name: str, sig: dict, counter: int) -> None:
        try:
            self._on_sensors(name, sig, counter)
        except Exception as err:  # noqa: BLE001 - a firmware bug is a DUT fault, not a crash
            self._set_fault("internal", f"firmware on_sensors raised {type(err).__name__}: {err} at step {self._step}")

    def _on_status(self, sig: dict) -> None:
        state = int(sig["State"])
        self.plant_state = self._plant_states.get(state, str(state))
        self.plant_reason = self._plant_reasons.get(int(sig["Reason"]), str(int(sig["Reason"])))
        self.plant_step = int(sig["Step"])
        if self.state == self.STATE["init"]:
            self.state = self.STATE["ready"]
        if self.plant_state == "finished":
            self.request_stop("plant_finished")
        elif self.plant_state == "safe_stop":
            self.request_stop("plant_safe_stop")

    def _on_setpoint(self, sig: dict, counter: int, t_rx_ns: int) -> None:
        step16 = int(sig["Step"])
        last = self._step
        if last is None:
            step = self.first_step = step16
        else:
            delta = (step16 - last) % self._step_modulo
            if delta == 0:
                self.repeated_steps += 1
            step = last + delta
            self._maybe_fault(self.watchdog.check_step_jump(last, step, delta, self._step_modulo))
        self._step = step
        if self.state in (self.STATE["init"], self.STATE["ready"]):
            self.state = self.STATE["running"]
        analog, motion = self._analog, self._motion
        if analog is None or motion is None:  # nothing to compute from yet: safe (zero) commands
            self.missing_inputs += 1
            self._send_command(step, 0.0, 0.0, 0.0)
            return
        wd = self.watchdog
        self._maybe_fault(wd.check_new_inputs(self._analog_new, self._motion_new, step))
        self._analog_new = self._motion_new = False
        fresh = True
        if self._analog_counter != counter:
            self.stats["PlantAnalog"].stale += 1
            fresh = False
        if self._motion_counter != counter:
            self.stats["PlantMotion"].stale += 1
            fresh = False
        self._maybe_fault(wd.check_fresh(fresh))
        if self.state == self.STATE["fault"]:
            self._send_command(step, 0.0, 0.0, 0.0)
            return
        p1, p2, pt, xl = analog["P1Voltage"], analog["P2Voltage"], analog["TankVoltage"], motion["LoadPosVoltage"]
        if self._maybe_fault(wd.check_range((p1, p2, pt, xl), step)):
            self._send_command(step, 0.0, 0.0, 0.0)
            return
        inputs = WireInputs(step, step * self.o.period_s, sig["ForceRef"], p1, p2, pt, xl, motion["MotorSpeed"], fresh)
        try:
            drive, v1, v2 = self.firmware.step(inputs)
        except Exception as err:  # noqa: BLE001 - a firmware bug is a DUT fault, not a crash
            self._set_fault("internal", f"firmware step raised {type(err).__name__}: {err} at step {step}")
            drive = v1 = v2 = 0.0
        self._send_command(step, drive, v1, v2)
        if len(self.step_cost_ns) < MAX_TIMING_SAMPLES:
            self.step_cost_ns.append(time.perf_counter_ns() - t_rx_ns)

    # -- send -----------------------------------------------------------
    def _send(self, name: str, signals: dict, counter: int) -> bool:
        """Send one frame (one reused python-can message per kind: only its payload changes)."""
        msg = self._tx_msgs.get(name)
        if msg is None:
            msg = self._tx_msgs[name] = self.proto.can_message(name, signals, counter)
        else:
            msg.data = bytearray(self.proto.encode(name, signals, counter))
        ok = self._send_frame(msg)
        if ok:
            self.stats[name].sent += 1
        return ok

    def _send_command(self, step: int, drive_V: float, valve1_V: float, valve2_V: float) -> None:
        signals = {"StepEcho": step % self._echo_modulo, "DriveCmd": command_mV(drive_V),
                   "Valve1Cmd": command_mV(valve1_V), "Valve2Cmd": command_mV(valve2_V)}
        if self._send("DutCommand", signals, self._cmd_counter):
            self.answered += 1
        self._cmd_counter += 1

    def heartbeat(self) -> None:
        """Send one DutHeartbeat with the current state and fault code."""
        code = self.fault["code"] if self.fault else 0
        self._send("DutHeartbeat", {"State": self.state, "FaultCode": code, "Uptime": self.uptime_ms()},
                   self._hb_counter)
        self._hb_counter += 1

    def _maybe_fault(self, found: tuple[str, str] | None) -> bool:
        if found is None:
            return False
        self._set_fault(*found)
        return True

    def _set_fault(self, name: str, detail: str) -> None:
        """Enter state fault (the first fault is kept); tell the plant at once, not at the next heartbeat."""
        first = self.state != self.STATE["fault"]
        if self.fault is None:
            self.fault = {"code": self.FAULT[name], "name": name, "detail": detail, "step": self._step,
                          "uptime_ms": self.uptime_ms()}
        self.state = self.STATE["fault"]
        if first:
            self.heartbeat()

    # -- report ---------------------------------------------------------
    def report(self, exit_code: int, extra: dict[str, Any] | None = None) -> dict:
        """The DUT report document's content (``docs/dut.md`` section 9)."""
        from hil_shared.documents import DUT_REPORT_FORMAT
        from hil_shared.metrics import latency_stats_us

        frames = FrameStats.total(list(self.stats.values()) + [self.other]).as_dict()
        frames["by_message"] = {name: st.as_dict() for name, st in self.stats.items()}
        frames["other"] = self.other.as_dict()
        out = {
            "format": DUT_REPORT_FORMAT,
            "name": self.firmware.name,
            "version": getattr(self.firmware, "version", None),
            "pid": os.getpid(),
            "exit_reason": self.exit_reason,
            "exit_code": exit_code,
            "state": self._state_names.get(self.state, str(self.state)),
            "fault": self.fault,
            "plant": {"state": self.plant_state, "reason": self.plant_reason, "step": self.plant_step},
            "steps": {"answered": self.answered, "first": self.first_step, "last": self._step,
                      "repeated": self.repeated_steps, "missing_inputs": self.missing_inputs,
                      "sensor_range_violations": self.watchdog.range_violations},
            "frames": frames,
            "timing": {"step_cost_us": latency_stats_us(self.step_cost_ns)},
            "period_s": self.o.period_s,
            "firmware": self.firmware.describe(),
        }
        out.update(extra or {})
        return out
