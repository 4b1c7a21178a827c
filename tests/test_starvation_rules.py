"""The starvation rules on figures made by hand: who had the CPU around a miss (``plant_emulator.starvation``),
and when the verdict calls a run the host's (``hil.verdict.host_excuse``).  The processes and the kernel's
own figures are exercised by ``tests/test_host_starvation.py``; these pin the arithmetic."""

from __future__ import annotations

import numpy as np

from hil.verdict import Supervision, host_excuse, judge
from hil_shared.documents import EmulatorSummary, EmulatorTiming, SafeStop, Steps
from hil_shared.limits import parse_limits
from plant_emulator.starvation import SchedWatch, _spread_over_episodes

P = 1_000_000  # 1 ms period, ns


def _watch(ticks: int) -> SchedWatch:
    w = SchedWatch(ticks, P)
    w.close()  # no /proc files: the series below are the figures
    w.pid = 1234
    w.problem = None
    w.t_ns[:] = np.arange(ticks) * P
    w.emu_cpu[:] = np.arange(ticks) * (P // 2)  # the loop works half of every period
    w.emu_wait[:] = 0
    w.dut_cpu[:] = np.arange(ticks) * (P // 5)
    w.dut_wait[:] = 0
    return w


def test_a_wait_the_kernel_credits_after_the_window_still_makes_the_miss_the_hosts():
    w = _watch(20)
    # the DUT was queued from tick 4 and got the CPU only before tick 9: 4.5 ms credited at once
    w.dut_wait[9:] = 4_500_000
    w.dut_cpu[5:] = w.dut_cpu[4]
    host = w.judge(np.array([5]), np.zeros(20), None)
    (fig,) = host["listed"]
    assert fig["cause"] == "host" and fig["dut_wait_us"] >= 500.0  # 4.5 ms less the 3 ms since the window
    assert host["host_misses"] == host["dut_waiting_misses"] == 1


def test_a_dut_spinning_at_fifo_is_throttled_by_its_own_doing_not_the_hosts():
    w = _watch(1200)
    w.dut_cpu[:] = np.arange(1200) * P  # it held its CPU all the time
    w.dut_cpu[1101:] = w.dut_cpu[1100]  # then the kernel's RT throttle stopped it for 50 ms: queued, not running
    w.dut_wait[1150:] = 50 * P
    host = w.judge(np.array([1101]), np.zeros(1200), None)
    assert host["host_misses"] == 0 and host["listed"][0]["dut_wait_us"] >= 500.0


def test_a_dut_that_computed_through_its_window_missed_by_itself():
    w = _watch(20)
    w.dut_cpu[:] = np.arange(20) * P  # all of every period
    host = w.judge(np.array([5, 6, 7]), np.zeros(20), range(5, 8))
    assert host["host_misses"] == 0 and host["stop"]["cause"] == "dut"
    assert all(f["cause"] == "dut" for f in host["listed"])


def test_a_dut_runnable_and_unrun_through_the_settle_after_a_stop_is_the_hosts():
    w = _watch(20)
    w.dut_cpu[10:] = w.dut_cpu[10]  # no CPU from tick 10: queued (the kernel credits no wait before it runs)
    assert w.judge(np.array([11, 12, 13]), np.zeros(20), range(11, 14))["stop"]["cause"] == "dut"
    w.stop_unrun_ns = 50 * P  # runnable at the stopping tick and never ran in the 50 ms after it
    host = w.judge(np.array([11, 12, 13]), np.zeros(20), range(11, 14))
    assert host["stop"]["cause"] == "host" and host["host_misses"] == 3 and host["stop_unrun_us"] == 50_000.0
    # a DUT that computed through the window missed by itself, whatever its state afterwards
    w.dut_cpu[:] = np.arange(20) * P
    assert w.judge(np.array([11, 12, 13]), np.zeros(20), range(11, 14))["stop"]["cause"] == "dut"


def test_an_emulator_late_on_a_slow_host_is_held_but_late_draining_a_flood_is_not():
    w = _watch(20)
    late = np.zeros(20)
    late[6] = 0.8 * P
    w.frames_in[:] = np.arange(20)  # one frame a period: a normal run
    assert w.judge(np.array([5]), late, None)["emulator_held_misses"] == 1
    w.frames_in[:] = np.arange(20) * 20  # 20 frames a period: the DUT floods the bus, the lateness is its doing
    assert w.judge(np.array([5]), late, None)["emulator_held_misses"] == 0


def test_frames_sent_late_in_a_tick_that_started_on_time_make_the_miss_the_emulators_not_the_duts():
    w = _watch(20)
    w.dut_cpu[:] = np.arange(20) * (P // 2)  # the DUT computed half of every period: neither idle nor starved
    w.frames_in[:] = np.arange(20)
    send_late = np.full(20, 0.2 * P)
    assert w.judge(np.array([8]), np.zeros(20), None, send_late_ns=send_late)["host_misses"] == 0
    send_late[8] = 0.9 * P  # step 8's frames left 0.9 ms after its tick: the DUT had 0.1 ms to answer
    host = w.judge(np.array([8]), np.zeros(20), None, send_late_ns=send_late)
    assert host["host_misses"] == host["emulator_held_misses"] == 1
    assert host["listed"][0]["emulator_send_late_us"] == 900.0
    w.frames_in[:] = np.arange(20) * 20  # ... unless the emulator was busy with the DUT's own flood
    assert w.judge(np.array([8]), np.zeros(20), None, send_late_ns=send_late)["host_misses"] == 0


def test_one_host_miss_makes_its_whole_episode_the_hosts():
    host_steps = {11}
    assert _spread_over_episodes(host_steps, [3, 10, 11, 12, 20]) == 3
    assert host_steps == {10, 11, 12}


def _summary(answered: int, done: int, host: dict, stop: SafeStop | None = None) -> EmulatorSummary:
    return EmulatorSummary(ok=stop is None, mode="realtime", safe_stop=stop,
                           steps=Steps(planned=1000, done=done, answered=answered),
                           timing=EmulatorTiming(period_s=1e-3, host=host))


def _failed(values: dict, limits=("answered_fraction >= 0.999", "safe_stop == 0", "max_force_error_N <= 100")):
    return [m for m in judge(values, parse_limits(limits, "test")) if m.outcome == "fail"]


def test_misses_the_host_caused_make_a_run_host_overloaded_only_when_nothing_else_fails():
    host = {"dut_pid": 77, "misses": 5, "host_misses": 4, "dut_waiting_misses": 4, "emulator_held_misses": 0,
            "listed": [{"step": 10, "cause": "host", "dut_wait_us": 3000.0}]}
    s = _summary(995, 1000, host)
    sup = Supervision(dut_pid=77)
    # 0.995 fails; with the host's 4 misses counted as answered 0.999 holds: the host's
    text = host_excuse(s, sup, _failed({"answered_fraction": 0.995, "safe_stop": 0, "max_force_error_N": 50}))
    assert text is not None and "4 of 5 missed deadlines" in text and "answered_fraction" in text
    # a force error outside its limit as well: the firmware's fail, whatever the host did
    assert host_excuse(s, sup, _failed({"answered_fraction": 0.995, "safe_stop": 0, "max_force_error_N": 500})) \
        is None
    # more misses of its own than the limit allows: still the firmware's
    assert host_excuse(s, sup, _failed({"answered_fraction": 0.990, "safe_stop": 0, "max_force_error_N": 50})) \
        is None
    # figures about another process than the one the harness started are not trusted
    assert host_excuse(s, Supervision(dut_pid=78),
                       _failed({"answered_fraction": 0.995, "safe_stop": 0, "max_force_error_N": 50})) is None


def test_a_stop_for_misses_is_the_hosts_when_its_episode_is():
    stop = SafeStop(reason="command_timeout", text="no DutCommand answering steps 6..10", step=10, dut_alive=True)
    failed = _failed({"answered_fraction": 0.5, "safe_stop": 1, "max_force_error_N": 50})
    host = {"dut_pid": 5, "misses": 5, "host_misses": 5, "stop": {"steps": [6, 10], "cause": "host"}, "listed": []}
    assert host_excuse(_summary(5, 10, host, stop), Supervision(dut_pid=5), failed) is not None
    host["stop"]["cause"] = "dut"
    host["host_misses"] = 0
    assert host_excuse(_summary(5, 10, host, stop), Supervision(dut_pid=5), failed) is None


def test_a_host_stop_before_the_metrics_window_leaves_figures_unset_and_is_still_the_hosts():
    stop = SafeStop(reason="command_timeout", text="no DutCommand answering steps 13..17", step=17, dut_alive=True)
    failed = _failed({"answered_fraction": 0.7, "safe_stop": 1, "max_force_error_N": None})
    assert any(m.name == "max_force_error_N" for m in failed)  # unset: a failing measurement
    host = {"dut_pid": 5, "misses": 6, "host_misses": 5, "stop": {"steps": [13, 17], "cause": "host"}, "listed": []}
    assert host_excuse(_summary(12, 17, host, stop), Supervision(dut_pid=5), failed) is not None
    host["stop"]["cause"] = "dut"  # the firmware's own stop: the unset figures are its fail
    assert host_excuse(_summary(12, 17, host, stop), Supervision(dut_pid=5), failed) is None
