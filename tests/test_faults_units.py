"""plant_emulator.injector without processes: schedule parsing, sensor faults on a reading, the bus-fault filter."""

from __future__ import annotations

import pytest

from hil_shared.errors import ConfigError
from hil_shared.protocol.codec import default_protocol
from hil_shared.faults import parse_faults
from plant_emulator.injector import BusFaults, FaultInjector
from plant_emulator.model.sensors import SensorReading

PROTO = default_protocol()
READING = SensorReading(p1_mV=800.0, p2_mV=400.0, ptank_mV=5000.0, xL_mV=5000.0, motor_speed_rpm=100.0)


class _Plant:
    """Records set_actuator_fault calls (the real Plant is exercised by the campaign)."""

    def __init__(self):
        self.calls = []

    def set_actuator_fault(self, **kw):
        self.calls.append(kw)


def _injector(*tables, seed=0):
    events = []
    inj = FaultInjector(parse_faults(tables, 1e-3, "test"), _Plant(), lambda k, d: events.append((k, d)), seed)
    return inj, events


def test_schedule_turns_times_into_steps_and_keeps_the_tables():
    s = parse_faults([{"kind": "sensor", "channel": "p1", "mode": "open", "at_s": 0.25, "until_s": 0.5},
                      {"kind": "bus", "message": "PlantAnalog", "mode": "delay", "steps": 2, "at_s": 0.1},
                      {"at_s": 0.3, "valve1_stuck_at": 0.2}], 1e-3, "test")
    assert (s.sensor[0].start, s.sensor[0].end) == (250, 500)
    assert s.bus[0].steps == 2 and s.bus[0].end is None
    assert s.actuator_pairs() == [(300, {"valve1_stuck_at": 0.2})]
    assert [t["kind"] for t in s.tables] == ["sensor", "bus", "actuator"]
    assert not parse_faults([], 1e-3, "test")


@pytest.mark.parametrize("table, needle", [
    ({"kind": "sensor", "channel": "p1", "mode": "offset", "at_s": 0.1}, "needs key(s) offset_mV"),
    ({"kind": "sensor", "channel": "p1", "mode": "open", "at_s": 0.1, "value_mV": 3}, "unknown key(s) value_mV"),
    ({"kind": "sensor", "channel": "p1", "mode": "noise", "at_s": 0.1, "sigma_mV": 0}, "sigma_mV = 0"),
    ({"kind": "bus", "message": "DutCommand", "mode": "drop", "at_s": 0.1}, "message = 'DutCommand'"),
    ({"kind": "bus", "message": "PlantAnalog", "mode": "delay", "steps": 0, "at_s": 0.1}, "steps = 0"),
    ({"kind": "actuator", "at_s": 0.1, "until_s": 0.2}, "until_s"),
    ({"kind": "sensor", "channel": "p1", "mode": "open", "at_s": -1}, "at_s = -1"),
    ("open p1", "expected a table"),
])
def test_bad_tables_name_index_key_and_what_is_allowed(table, needle):
    with pytest.raises(ConfigError, match=r"cond x: faults\[0\]") as ei:
        parse_faults([table], 1e-3, "cond x")
    assert needle in str(ei.value)


@pytest.mark.parametrize("mode, extra, expect", [
    ("open", {}, 0.0), ("short", {}, 10000.0), ("short", {"supply_mV": 5000.0}, 5000.0),
    ("offset", {"offset_mV": -100.0}, 700.0), ("gain", {"gain": 1.5}, 1200.0), ("stuck_at", {"value_mV": 3.0}, 3.0),
])
def test_sensor_fault_modes_change_only_their_channel(mode, extra, expect):
    inj, events = _injector({"kind": "sensor", "channel": "p1", "mode": mode, "at_s": 0.002, **extra})
    inj.on_step(1)
    assert inj.apply_sensors(READING) is READING  # not active yet: the same object, no cost
    inj.on_step(2)
    out = inj.apply_sensors(READING)
    assert out.p1_mV == expect and out.p2_mV == READING.p2_mV and out.xL_mV == READING.xL_mV
    assert events[0][0] == "fault" and events[0][1]["step"] == 2 and events[0][1]["mode"] == mode


def test_stuck_at_holds_the_value_it_had_and_until_s_ends_the_fault():
    inj, events = _injector({"kind": "sensor", "channel": "xL", "mode": "stuck_at", "at_s": 0.0, "until_s": 0.002})
    inj.on_step(0)
    assert inj.apply_sensors(READING).xL_mV == 5000.0
    moved = SensorReading(800.0, 400.0, 5000.0, 6000.0, 100.0)
    inj.on_step(1)
    assert inj.apply_sensors(moved).xL_mV == 5000.0
    inj.on_step(2)
    assert inj.apply_sensors(moved).xL_mV == 6000.0
    assert [(k, d["step"]) for k, d in events] == [("fault", 0), ("fault_end", 2)]


def test_noise_is_seeded():
    a, _ = _injector({"kind": "sensor", "channel": "p1", "mode": "noise", "sigma_mV": 50.0, "at_s": 0.0}, seed=3)
    b, _ = _injector({"kind": "sensor", "channel": "p1", "mode": "noise", "sigma_mV": 50.0, "at_s": 0.0}, seed=3)
    a.on_step(0)
    b.on_step(0)
    xs = [a.apply_sensors(READING).p1_mV for _ in range(5)]
    assert xs == [b.apply_sensors(READING).p1_mV for _ in range(5)] and len(set(xs)) == 5


def _bus(table):
    inj, _ = _injector(table)
    return inj


def _out(inj, step, name="PlantAnalog"):
    inj.on_step(step)
    sig = {"P1Voltage": 800, "P2Voltage": 400, "TankVoltage": 5000}
    payload = PROTO.encode(name, sig, step & 15)
    return inj.bus.outgoing(name, payload, step & 15, lambda c: PROTO.encode(name, sig, c))


def test_bus_drop_delay_duplicate_corrupt_freeze():
    drop = _bus({"kind": "bus", "message": "PlantAnalog", "mode": "drop", "at_s": 0.0})
    assert _out(drop, 0) == [] and drop.bus.counts["PlantAnalog"]["dropped"] == 1
    dup = _bus({"kind": "bus", "message": "PlantAnalog", "mode": "duplicate", "at_s": 0.0})
    assert len(_out(dup, 0)) == 2
    bad = _bus({"kind": "bus", "message": "PlantAnalog", "mode": "corrupt_crc", "at_s": 0.0})
    [(data, status)] = _out(bad, 0)
    assert status == "fault_corrupt_crc" and PROTO.decode_raw(0x110, data).status == "bad_crc"
    frz = _bus({"kind": "bus", "message": "PlantAnalog", "mode": "freeze_counter", "at_s": 0.0})
    counters = [PROTO.decode_raw(0x110, _out(frz, n)[0][0]).counter for n in range(4)]
    assert counters == [0, 0, 0, 0]
    dly = _bus({"kind": "bus", "message": "PlantAnalog", "mode": "delay", "steps": 2, "at_s": 0.0, "until_s": 0.003})
    got = [[PROTO.decode_raw(0x110, d).counter for d, _ in _out(dly, n)] for n in range(6)]
    assert got == [[], [], [0], [1, 3], [2, 4], [5]]  # held 2 steps; after until_s the held ones still come late
    other = _bus({"kind": "bus", "message": "PlantMotion", "mode": "drop", "at_s": 0.0})
    other.on_step(0)
    assert not other.bus.affects("PlantAnalog")


def test_drop_fraction_is_seeded_and_close_to_the_fraction():
    inj = _bus({"kind": "bus", "message": "PlantAnalog", "mode": "drop", "fraction": 0.25, "at_s": 0.0})
    dropped = sum(1 for n in range(2000) if not _out(inj, n))
    assert 400 < dropped < 600
    assert isinstance(BusFaults(1).counts, dict)
