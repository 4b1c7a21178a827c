"""Unit tests of the emulator's pure parts: metrics, clocks, real-time measures, option parsing."""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np
import pytest

from hil_shared import metrics
from plant_emulator.clock import LockstepClock, PeriodicScheduler, apply_realtime
from hil_shared.errors import ConfigError
from hil_shared.conditions import get_condition
from hil_shared.documents import EmulatorSpec, EmulatorSummary
from hil_shared.faults import parse_faults
from hil_shared.settings import parse_assignment
from plant_emulator.session import main, parse, prepare


# ---------------------------------------------------------------- metrics

def test_force_error_stats_uses_only_the_window_after_settle():
    t = np.arange(10) * 0.1
    ref = np.full(10, 100.0)
    force = np.array([0.0] * 5 + [90.0, 110.0, 100.0, 96.0, 104.0])
    fe = metrics.force_error_stats(t, ref, force, settle_s=0.5)
    assert fe["n"] == 5 and fe["nonfinite"] == 0
    assert fe["max_N"] == pytest.approx(10.0)
    assert fe["mean_N"] == pytest.approx((10 + 10 + 0 + 4 + 4) / 5)
    assert fe["rms_N"] == pytest.approx(math.sqrt((100 + 100 + 0 + 16 + 16) / 5))


def test_force_error_stats_empty_window_and_nan_force_give_none():
    t = np.arange(5) * 0.1
    assert metrics.force_error_stats(t, t, t, settle_s=1.0)["max_N"] is None
    f = np.array([0.0, 0.0, np.nan, 0.0, 0.0])
    fe = metrics.force_error_stats(t, np.zeros(5), f)
    assert fe["max_N"] is None and fe["mean_N"] is None and fe["nonfinite"] == 1


def test_force_error_stats_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="shapes differ"):
        metrics.force_error_stats(np.zeros(3), np.zeros(3), np.zeros(4))


def test_percentiles_are_ordered_and_skip_nan():
    v = np.concatenate([np.arange(1000.0), [np.nan, np.nan]])
    p = metrics.percentiles(v)
    assert p["n"] == 1000
    assert p["p50"] == pytest.approx(499.5)
    assert p["p50"] <= p["p99"] <= p["p99_9"] <= p["max"] == 999.0
    assert metrics.latency_stats_us(np.array([1000.0, 3000.0]))["max"] == pytest.approx(3.0)
    empty = metrics.percentiles(np.array([np.nan]))
    assert empty == {"p50": None, "p99": None, "p99_9": None, "max": None, "n": 0}


def test_overruns_count_ticks_later_than_one_period():
    assert metrics.count_overruns(np.array([0, 999_999, 1_000_000, 1_000_001, 5e6, np.nan]), 1_000_000) == 2


def test_reduction_rate_matches_the_papers_definition():
    assert metrics.reduction_rate_pct(412.28, 170.19) == pytest.approx(58.72, abs=0.01)  # Table 1, PT vs PID
    assert metrics.reduction_rate_pct(0.0, 1.0) is None


def test_finite_min_max_over_arrays():
    assert metrics.finite_min_max(np.array([3.0, np.nan]), np.array([-1.0, 7.0])) == (-1.0, 7.0)
    assert metrics.finite_min_max(np.array([np.nan])) == (None, None)


# ---------------------------------------------------------------- clocks

def test_periodic_scheduler_keeps_a_fixed_grid_and_never_returns_early():
    period = 2_000_000
    sched = PeriodicScheduler(period, spin_ns=200_000)
    t0 = sched.start()
    planned = []
    for k in range(20):
        p, a = sched.wait()
        planned.append(p)
        assert a >= p  # never early
        if k == 5:
            time.sleep(0.006)  # a late tick: later deadlines stay on the grid
    assert planned == [t0 + k * period for k in range(20)]


def test_periodic_scheduler_drains_when_the_socket_is_readable():
    calls = {"wait": 0, "drain": 0}

    def wait(timeout_s):
        calls["wait"] += 1
        assert 0 <= timeout_s <= 0.01
        time.sleep(timeout_s / 2)
        return True

    def drain():
        calls["drain"] += 1
    sched = PeriodicScheduler(10_000_000, wait_readable=wait, drain=drain)
    sched.start()
    sched.wait()
    sched.wait()
    assert calls["drain"] == calls["wait"] >= 1


def test_lockstep_clock_is_simulated_time():
    c = LockstepClock(1_000_000)
    c.start(0)
    assert [c.wait()[0] for _ in range(3)] == [0, 1_000_000, 2_000_000]


def test_apply_realtime_reports_every_measure_and_restores():
    before_aff = os.sched_getaffinity(0)
    before_policy = os.sched_getscheduler(0)
    m = apply_realtime(fifo_priority=10, cpu="auto", lock_memory=False, freeze_gc=True)
    try:
        names = set(m.applied) | set(m.skipped)
        assert names == {"gc", "switch_interval_s", "cpu_affinity", "mlockall", "sched_fifo"}
        assert m.skipped["mlockall"] == "not requested"
        for reason in m.skipped.values():
            assert isinstance(reason, str) and reason
        json.dumps(m.as_dict())
    finally:
        m.restore()
        m.restore()  # twice is fine
    assert os.sched_getaffinity(0) == before_aff
    assert os.sched_getscheduler(0) == before_policy
    import gc
    assert gc.isenabled()


# ---------------------------------------------------------------- options

def test_assignments_are_numbers_never_evaluated():
    assert parse_assignment("pump.D_p=3.2e-7", "--plant-set") == ("pump.D_p", 3.2e-7)
    assert parse_assignment("encoder.counts_per_rev=4096", "--plant-set") == ("encoder.counts_per_rev", 4096)
    with pytest.raises(ConfigError, match="not a number"):
        parse_assignment("pump.D_p=1+1", "--plant-set")
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_assignment("pump.D_p", "--plant-set")
    with pytest.raises(ConfigError, match="finite"):
        parse_assignment("pump.D_p=nan", "--plant-set")


def _spec_file(tmp_path, **settings_values):
    from hil_shared.conditions import get_condition

    spec = EmulatorSpec(run_dir=str(tmp_path / "run"), settings=settings_values,
                        condition=get_condition(settings_values.get("condition", "table2-1")).as_dict())
    return spec.write(tmp_path / "spec.json")


def test_command_line_overrides_the_spec_file(tmp_path):
    path = _spec_file(tmp_path, condition="table2-1", mode="realtime", plant_set={"mass.m_t": 21.0},
                      bus={"interface": "socketcan", "channel": "vcan0"})
    spec, s, run_dir = parse(["--spec", str(path), "--mode", "lockstep", "--plant-set", "mass.B_p=100"])
    assert s.condition == "table2-1" and s.mode == "lockstep" and run_dir == str(tmp_path / "run")
    assert s.plant_set == {"mass.B_p": 100}  # a repeated option on the command line replaces the file's
    assert s.bus.interface == "socketcan" and s.bus.channel == "vcan0"
    assert spec.condition["id"] == "table2-1"


def test_an_unknown_spec_key_is_refused_by_name(tmp_path):
    path = _spec_file(tmp_path, condition="table2-1", controller="pid")
    with pytest.raises(ConfigError, match="unknown setting 'controller'"):
        parse(["--spec", str(path)])


def test_a_spec_of_another_format_is_refused(tmp_path):
    (tmp_path / "spec.json").write_text(json.dumps({"format": "hil.spec/1", "condition": "table1-1"}))
    with pytest.raises(ConfigError, match="format 'hil.spec/1' is not understood"):
        parse(["--spec", str(tmp_path / "spec.json")])


def test_the_bus_falls_back_to_the_environment(monkeypatch):
    monkeypatch.setenv("HIL_CAN_INTERFACE", "udp_multicast")
    monkeypatch.setenv("HIL_CAN_CHANNEL", "ff11::7")
    monkeypatch.setenv("HIL_CAN_PORT", "50001")
    _, s, _ = parse(["--condition", "table1-1"])
    assert (s.bus.interface, s.bus.channel, s.bus.port) == ("udp_multicast", "ff11::7", 50001)


@pytest.mark.parametrize("args, needle", [
    (["--condition", "table1-1", "--mode", "fast"], "mode"),
    (["--condition", "table1-1", "--actuation-delay-steps", "-1"], "actuation_delay_steps"),
    (["--condition", "table1-1", "--command-timeout-periods", "0"], "command_timeout_periods"),
    (["--condition", "table1-1", "--heartbeat-timeout-s", "inf"], "heartbeat_timeout_s"),
    (["--condition", "table1-1", "--seed", "x"], "seed"),
    (["--condition", "table1-1", "--period-s", "0"], "period_s"),
    (["--condition", "table1-1", "--plant-set", "pump.no_such_key=1"], "no_such_key"),
])
def test_option_errors_name_the_setting(args, needle):
    with pytest.raises(ConfigError, match=needle):
        spec, s, _ = parse(args)
        prepare(spec, s)


def test_a_fault_value_the_plant_rejects_is_a_configuration_error_before_the_bus_opens(tmp_path):
    run_dir = tmp_path / "run"
    path = EmulatorSpec(run_dir=str(run_dir), settings={"condition": "table1-1", "duration_s": 0.2},
                        condition={**get_condition("table1-1").as_dict(), "duration_s": 0.2},
                        faults=[{"at_s": 0.1, "valve1_stuck_at": 5.0}]).write(tmp_path / "spec.json")
    assert main(["--spec", str(path)]) == 2
    s = EmulatorSummary.load(run_dir / "emulator.json")
    assert s.error["code"] == "config_error" and "valve1_stuck_at" in s.error["text"] and "[-1, 1]" in s.error["text"]
    assert not (run_dir / "recording.mcap").exists()


def test_fault_schedule_converts_times_to_steps_and_checks_keys():
    sched = parse_faults([{"at_s": 0.5, "valve1_stuck_at": 0.0}, {"at_s": 1.0}], 1e-3, "test").actuator_pairs()
    assert sched == [(500, {"valve1_stuck_at": 0.0}), (1000, {})]
    with pytest.raises(ConfigError, match="unknown key"):
        parse_faults([{"at_s": 0.1, "valve3_stuck_at": 0.0}], 1e-3, "test")
    with pytest.raises(ConfigError, match="at_s"):
        parse_faults([{"valve1_stuck_at": 0.0}], 1e-3, "test")
