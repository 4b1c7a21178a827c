"""The emulator's side of the bus: step frames out, commands and heartbeats in.

:class:`PlantLink` sends the plant's frames (``PlantAnalog``, ``PlantMotion``,
``ForceSetpoint`` of each step, ``PlantStatus``) and reads the DUT's
(``DutCommand``, ``DutHeartbeat``).  It counts every frame per message in
:class:`~hil_shared.protocol.e2e.FrameStats` (sent, received, lost and
repeated by rolling counter, stale, corrupt, malformed kinds), keeps the
newest command that answers the step the plant is waiting on, and tracks the
DUT's heartbeat state.  It knows nothing about the model or the clock mode.

Which step a command answers: ``StepEcho`` is the step modulo its width in the
DBC (10 bits: 1024), so a command answers the newest step ``s <= expected`` with
``s mod 1024 == StepEcho``.  A command answering ``expected`` is taken (the newest
of several wins); one answering an older step is counted ``stale`` and ignored.

The loop talks to it through methods only: :meth:`PlantLink.send_step`,
:meth:`~PlantLink.send_status`, :meth:`~PlantLink.drain`, :meth:`~PlantLink.recv_one`,
:meth:`~PlantLink.use_bus_faults`, and reads the answer and heartbeat fields.
"""

from __future__ import annotations

import time
from typing import Callable

import can

from hil_shared.bus import BusEndpoint
from hil_shared.errors import ProtocolError
from hil_shared.protocol.codec import Protocol
from hil_shared.protocol.e2e import BusMembers, CounterMonitor, FrameStats
from hil_shared.protocol.kernel import FrameBatch

__all__ = ["PlantLink", "TX_MESSAGES", "RX_MESSAGES"]

TX_MESSAGES = ("PlantAnalog", "PlantMotion", "ForceSetpoint", "PlantStatus")
RX_MESSAGES = ("DutCommand", "DutHeartbeat")
#: the frames of one step, in sending order (ForceSetpoint last: it marks the step complete) ...
STEP_MESSAGES = ("PlantAnalog", "PlantMotion", "ForceSetpoint")
#: ... and the values :meth:`PlantLink.send_step` puts in them, in the order it passes them
STEP_SIGNALS = (("PlantAnalog", "P1Voltage"), ("PlantAnalog", "P2Voltage"), ("PlantAnalog", "TankVoltage"),
                ("PlantMotion", "LoadPosVoltage"), ("PlantMotion", "MotorSpeed"), ("PlantMotion", "Step"),
                ("ForceSetpoint", "ForceRef"), ("ForceSetpoint", "Step"))


class PlantLink:
    """Frames of one emulator run over one :class:`BusEndpoint`.

    ``clock`` gives the nanosecond timestamps used for latency and for the
    recording (``time.perf_counter_ns``).  ``recorder`` (optional) gets every
    frame sent and received.  ``on_event(kind, detail)`` is called on DUT
    heartbeat state changes.
    """

    def __init__(
        self,
        endpoint: BusEndpoint,
        protocol: Protocol,
        *,
        clock: Callable[[], int] = time.perf_counter_ns,
        recorder=None,
        on_event: Callable[[str, dict], None] | None = None,
        t0_ns: int = 0,
    ) -> None:
        #: DBC value tables (name -> value) of the states and reasons the link sends and reads
        self.PLANT_STATE = protocol.value_table("PlantStatus", "State")
        self.STOP_REASON = protocol.value_table("PlantStatus", "Reason")
        self.DUT_STATE = protocol.value_table("DutHeartbeat", "State")
        self._dut_state_names = {v: k for k, v in self.DUT_STATE.items()}
        self._echo_modulo = protocol.modulo("DutCommand", "StepEcho")
        self._step_modulo = protocol.modulo("PlantMotion", "Step")
        self._status_step_modulo = protocol.modulo("PlantStatus", "Step")
        self._counter_modulo = protocol.modulo("PlantAnalog", "Counter")
        self.ep = endpoint
        self.proto = protocol
        self.clock = clock
        self.t0_ns = t0_ns
        self.recorder = recorder
        self.on_event = on_event
        self.tx = {name: FrameStats() for name in TX_MESSAGES}
        self.rx = {name: FrameStats() for name in RX_MESSAGES}
        self.rx_other = FrameStats()  # anything that is not a DUT message (unknown ids, malformed, foreign)
        #: this run's DUT is the one sender of DUT frames; anything else is counted foreign and ignored
        self.members = BusMembers(TX_MESSAGES, RX_MESSAGES)
        #: when the first foreign frame arrived (``clock`` ns; None: none yet); the loop ends the run after it
        self.foreign_first_ns: int | None = None
        self.foreign_frames = 0
        self._cmd_counter = CounterMonitor()
        self._hb_counter = CounterMonitor()
        self._status_counter = 0
        self.tx_errors = 0
        self.sensor_clipped = 0
        #: plant_emulator.injector.BusFaults filter on outgoing frames (None: no bus fault scheduled)
        self.bus_faults = None
        #: the last step whose ForceSetpoint a bus fault kept from the DUT (dropped, held back, corrupted)
        self.suppressed_step = -1
        #: datagrams the kernel dropped on the bus socket (receive buffer full, e.g. under a flood); None: unknown
        self.kernel_rx_drops: int | None = None

        # ids and codec pieces looked up once
        self._id_cmd = protocol.frame_id("DutCommand")
        self._id_hb = protocol.frame_id("DutHeartbeat")
        self._ids = {name: protocol.frame_id(name) for name in TX_MESSAGES}
        self._msgs = {name: can.Message(arbitration_id=self._ids[name], data=bytes(protocol.message(name).length),
                                        is_extended_id=False, is_fd=False) for name in TX_MESSAGES}
        #: the step's three frames, encoded by one compiled call (None: this DBC's layout needs the codec)
        try:
            self._step_batch = FrameBatch(protocol, STEP_MESSAGES, STEP_SIGNALS, saturate=True)
        except ProtocolError:
            self._step_batch = None
        self._step_frames = tuple((name, self._msgs[name]) for name in STEP_MESSAGES)
        self._lim = {}
        for name, sig in (("PlantAnalog", "P1Voltage"), ("PlantMotion", "LoadPosVoltage"),
                          ("PlantMotion", "MotorSpeed"), ("ForceSetpoint", "ForceRef")):
            s = protocol.message(name).get_signal_by_name(sig)
            self._lim[sig] = (float(s.minimum), float(s.maximum))

        # step bookkeeping
        self.expected_step = -1  # the step whose answer the plant takes now
        # the newest answer to expected_step
        self.answer_step = -1
        self.answer_cmd = (0.0, 0.0, 0.0)
        self.answer_ns = 0
        self.answers_replaced = 0  # more than one command answered the same step
        self.handled = 0  # frames handled, every kind (the starvation watch tells a flood from a slow host)

        # DUT heartbeat
        self.hb_state: int | None = None
        self.hb_fault_code = 0
        self.hb_last_ns: int | None = None
        self.hb_uptime_ms = 0

    # ------------------------------------------------------------------ send
    def _send(self, name: str, signals: dict, counter: int) -> None:
        # one reused python-can Message per frame kind: only its payload changes (saves an allocation)
        msg = self._msgs[name]
        payload = self.proto.encode(name, signals, counter)
        bf = self.bus_faults
        if bf is not None and bf.affects(name):
            self._send_faulty(name, signals, counter, payload)
            return
        self._transmit(name, msg, payload, signals, "ok")

    def _transmit(self, name: str, msg: can.Message, data: bytes, signals: dict | None, status: str) -> None:
        """Put ``data`` on the bus in ``msg``, count it, and record it with ``status`` (``send_error`` if refused)."""
        msg.data = bytearray(data)
        ok = self.ep.send(msg)
        if ok:
            self.tx[name].sent += 1
        else:
            self.tx_errors += 1
        rec = self.recorder
        if rec is not None:
            rec.frame(self.clock() - self.t0_ns, "tx", msg.arbitration_id, False, msg.dlc, msg.data, name,
                      signals, status if ok else "send_error")

    def _send_faulty(self, name: str, signals: dict, counter: int, payload: bytes) -> None:
        """Send what the bus-fault filter makes of one frame (none, a late one, two, a corrupted one)."""
        msg = self._msgs[name]
        frames = self.bus_faults.outgoing(name, payload, counter,
                                          lambda c: self.proto.encode(name, signals, c))
        for data, status in frames:
            self._transmit(name, msg, data, signals, status)
        if name == "ForceSetpoint" and not any(s in ("ok", "fault_frozen_counter") for _, s in frames):
            self.suppressed_step = self.expected_step

    def _clip(self, sig: str, value: float) -> float:
        lo, hi = self._lim[sig]
        if value < lo:
            self.sensor_clipped += 1
            return lo
        if value > hi:
            self.sensor_clipped += 1
            return hi
        if value != value:  # NaN sensor value: send the low rail, count it
            self.sensor_clipped += 1
            return lo
        return value

    def send_step(self, step: int, p1_mV: float, p2_mV: float, ptank_mV: float, xL_mV: float,
                  motor_speed_rpm: float, force_ref_N: float) -> int:
        """Send the three frames of ``step`` (ForceSetpoint last); returns its send time (ns).

        Without a bus fault scheduled the three are encoded by one compiled call
        (:class:`~hil_shared.protocol.kernel.FrameBatch`, values clipped to their signals' ranges
        as :meth:`_clip` does); a bus-fault filter gets them one by one (:meth:`_send`).
        """
        if self.bus_faults is None and self._step_batch is not None:
            return self._send_step_batch(step, p1_mV, p2_mV, ptank_mV, xL_mV, motor_speed_rpm, force_ref_N)
        c = step % self._counter_modulo
        s16 = step % self._step_modulo
        clip = self._clip
        self._send("PlantAnalog", {"P1Voltage": clip("P1Voltage", p1_mV), "P2Voltage": clip("P1Voltage", p2_mV),
                                   "TankVoltage": clip("P1Voltage", ptank_mV)}, c)
        self._send("PlantMotion", {"LoadPosVoltage": clip("LoadPosVoltage", xL_mV),
                                   "MotorSpeed": clip("MotorSpeed", motor_speed_rpm), "Step": s16}, c)
        self.expected_step = step
        self._send("ForceSetpoint", {"ForceRef": clip("ForceRef", force_ref_N), "Step": s16}, c)
        return self.clock()

    def _send_step_batch(self, step: int, *sensors_and_ref: float) -> int:
        s16 = step % self._step_modulo
        values = (*sensors_and_ref[:5], s16, sensors_and_ref[5], s16)  # STEP_SIGNALS order
        batch = self._step_batch
        payloads = batch.encode(values, step)
        self.sensor_clipped += batch.clipped
        batch.clipped = 0
        self.expected_step = step
        rec = self.recorder
        signals = batch.signals(values) if rec is not None and getattr(rec, "records_signals", True) else None
        for i, (name, msg) in enumerate(self._step_frames):
            self._transmit(name, msg, payloads[i], signals[i] if signals is not None else None, "ok")
        return self.clock()

    def send_status(self, state: str, step: int, reason: str = "none") -> None:
        """Send one PlantStatus frame (its own rolling counter)."""
        self._send("PlantStatus", {"State": self.PLANT_STATE[state], "Reason": self.STOP_REASON[reason],
                                   "Step": step % self._status_step_modulo}, self._status_counter)
        self._status_counter = (self._status_counter + 1) % self._counter_modulo

    def use_bus_faults(self, bus_faults) -> None:
        """Pass outgoing frames through this :class:`~plant_emulator.injector.BusFaults` filter (None: none)."""
        self.bus_faults = bus_faults

    # --------------------------------------------------------------- receive
    def drain(self) -> int:
        """Handle every frame waiting now (non-blocking); returns how many."""
        n = 0
        recv = self.ep.recv
        while True:
            msg = recv(0.0)
            if msg is None:
                return n
            self.handle(msg)
            n += 1

    def recv_one(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for one frame and handle it; False when none came."""
        msg = self.ep.recv(timeout_s)
        if msg is None:
            return False
        self.handle(msg)
        return True

    def handle(self, msg) -> None:
        """Decode, count and act on one received frame."""
        self.handled += 1
        now = self.clock()
        d = self.proto.decode(msg)
        aid = msg.arbitration_id
        name = d.name
        status = d.status
        if name in self.rx:
            stats = self.rx[name]
        else:
            stats = self.rx_other
        stats.count(status)
        if status == "ok" and self.members.foreign(name, msg.channel):
            stats.foreign += 1
            status = "foreign"
            self._on_foreign(name, msg.channel, now)
        if status == "ok":
            sig = d.signals
            if aid == self._id_cmd:
                stats.count_sequence(self._cmd_counter.check(d.counter))
                self._on_command(sig, now, stats)
            elif aid == self._id_hb:
                stats.count_sequence(self._hb_counter.check(d.counter))
                self._on_heartbeat(sig, now)
        rec = self.recorder
        if rec is not None:
            rec.frame(now - self.t0_ns, "rx", aid, msg.is_extended_id, msg.dlc, msg.data, name, d.signals, status)

    def _on_foreign(self, name: str | None, sender: object, now: int) -> None:
        self.foreign_frames += 1
        if self.foreign_first_ns is None:
            self.foreign_first_ns = now
            if self.on_event is not None:
                self.on_event("foreign_frame", {"message": name, "sender": str(sender), "peer": str(self.members.peer)})

    def _on_command(self, sig: dict, now: int, stats: FrameStats) -> None:
        expected = self.expected_step
        if expected < 0:
            stats.stale += 1  # a command before any step was sent
            return
        answered = expected - ((expected - int(sig["StepEcho"])) % self._echo_modulo)
        if answered != expected:
            stats.stale += 1
            return
        if self.answer_step == expected:
            self.answers_replaced += 1
        self.answer_step = expected
        self.answer_cmd = (sig["DriveCmd"] * 1e-3, sig["Valve1Cmd"] * 1e-3, sig["Valve2Cmd"] * 1e-3)
        self.answer_ns = now

    def _on_heartbeat(self, sig: dict, now: int) -> None:
        state = int(sig["State"])
        fault = int(sig["FaultCode"])
        self.hb_last_ns = now
        self.hb_uptime_ms = int(sig["Uptime"])
        if state != self.hb_state or fault != self.hb_fault_code:
            old = self.hb_state
            self.hb_state = state
            self.hb_fault_code = fault
            if self.on_event is not None:
                names = self._dut_state_names
                self.on_event("dut_state", {"from": names.get(old, old), "to": names.get(state, state),
                                            "fault_code": fault, "uptime_ms": self.hb_uptime_ms})

    # ----------------------------------------------------------------- stats
    def capture_kernel_drops(self) -> None:
        """Read how many datagrams the kernel dropped on the bus socket (call before the bus closes)."""
        self.kernel_rx_drops = self.ep.kernel_rx_drops()

    def heard_summary(self) -> str:
        """What the plant heard from the DUT side so far, for a start-up timeout's reason."""
        rx = {name: st.ok for name, st in self.rx.items()}
        bad = sum(st.received - st.ok for st in self.rx.values()) + self.rx_other.received
        if self.hb_state is not None:
            state = self._dut_state_names.get(self.hb_state, self.hb_state)
            return (f"the DUT's heartbeat says {state}, never ready ({rx['DutHeartbeat']} heartbeats, "
                    f"{rx['DutCommand']} commands heard)")
        if not any(rx.values()) and not bad:
            return ("nothing at all was heard on the bus from a DUT (is it on this bus? udp_multicast: "
                    f"{self.ep.config.describe()}; see docs/dut.md)")
        kinds = ", ".join(f"{k} {v}" for k, v in self.rx_other.as_dict().items()
                          if v and k not in ("sent", "ok", "lost", "repeated", "stale"))
        return (f"no valid DutHeartbeat: heard {rx['DutHeartbeat']} heartbeats, {rx['DutCommand']} commands, "
                f"{bad} unusable frames ({kinds or 'none by kind'}; own echoes {self.ep.own_echo}, "
                f"undecodable {self.ep.undecodable})")

    def frame_stats(self) -> dict:
        """``{sent, received, ... totals, "by_message": {name: FrameStats dict}}``."""
        parts = list(self.tx.values()) + list(self.rx.values()) + [self.rx_other]
        total = FrameStats.total(parts)
        total.undecodable += self.ep.undecodable
        total.own_echo += self.ep.own_echo
        out = total.as_dict()
        out["send_errors"] = self.ep.send_errors
        out["sensor_values_clipped"] = self.sensor_clipped
        out["commands_replaced"] = self.answers_replaced
        out["kernel_rx_drops"] = self.kernel_rx_drops
        out["by_message"] = {name: st.as_dict() for name, st in list(self.tx.items()) + list(self.rx.items())}
        out["other"] = self.rx_other.as_dict()
        return out

