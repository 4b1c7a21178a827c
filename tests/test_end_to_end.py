"""``hil run`` end to end: emulator process + DUT process on a real bus, result.json checked."""

import json
import os
import sys
from pathlib import Path

import pytest

from hil_shared.bus import afcan_available
from hil.cli import main

HERE = Path(__file__).parent
CYCLIC = ("PlantAnalog", "PlantMotion", "ForceSetpoint")


#: liveness bounds a loaded CI machine cannot trip (the defaults, 0.5 s / 1 s, declared a starved reference DUT
#: hung at load 12); these tests are about the run, not about detecting a hung DUT (test_faults_dut_lifecycle.py)
PATIENT = ("--heartbeat-timeout-s", "30", "--lockstep-timeout-s", "30")


def _hil_run(tmp_path, *args):
    out = tmp_path / "runs"
    code = main(["run", "--condition", "table1-1", "--duration", "2", "--out", str(out), "-q", *PATIENT, *args])
    (run_dir,) = out.iterdir()
    return code, json.loads((run_dir / "result.json").read_text()), run_dir


def _assert_frames_agree(result):
    plant = result["frames"]["plant_per_message"]
    dut = result["frames"]["dut_per_message"]
    for name in CYCLIC:
        assert plant[name]["sent"] == dut[name]["received"] == result["steps"]["done"], name
    assert dut["DutCommand"]["sent"] == plant["DutCommand"]["received"]
    assert result["frames"]["plant"]["lost"] == 0 and result["frames"]["dut"]["lost"] == 0
    assert result["frames"]["plant"]["corrupt"] == 0 and result["frames"]["dut"]["corrupt"] == 0


def _assert_dut_was_another_process(result):
    pid = result["dut"]["pid"]
    assert isinstance(pid, int) and pid != os.getpid()
    emu = json.loads((Path(result["run_dir"]) / "emulator.json").read_text())
    assert pid != emu["pid"] and emu["pid"] != os.getpid()


def test_lockstep_pid_run_answers_every_step_and_tracks_the_force(tmp_path):
    code, r, run_dir = _hil_run(tmp_path, "--controller", "pid")
    assert code == 0, r["reason"]
    assert r["outcome"] == "pass" and r["reason"] is None and r["exit_code"] == 0
    assert r["condition"] == "table1-1" and r["dut"]["controller"] == "pid" and r["mode"] == "lockstep"
    assert r["duration_s"] == pytest.approx(2.0)
    assert r["steps"]["planned"] == r["steps"]["done"] == r["steps"]["answered"] == 2000
    assert r["dut"]["report"]["steps"]["answered"] == 2000
    _assert_dut_was_another_process(r)
    _assert_frames_agree(r)
    assert r["timing"]["missed_commands"] == 0
    # the reference is a 1000 N sine: the force follows it
    v = {m["name"]: m["value"] for m in r["measurements"]}
    assert 0.0 <= v["mean_force_error_N"] <= v["max_force_error_N"] < 500.0
    assert r["dut"]["exit_code"] == 0 and r["dut"]["report"]["exit_reason"] == "plant_finished"
    judged = {m["name"]: m for m in r["measurements"] if m["limit"] is not None}
    assert judged["safe_stop"]["value"] == 0 and all(m["outcome"] == "pass" for m in judged.values())
    for name in ("recording.mcap", "emulator.json", "dut/dut.stdout", "dut/dut.stderr", "spec.json",
                 "dut/dut_report.json"):
        assert r["files"][name] == name and (run_dir / name).exists(), name
    assert r["versions"]["numpy"] and r["versions"]["python"]


@pytest.mark.hil_realtime
def test_realtime_run_reports_sane_timing(tmp_path):
    # generous DUT-silence limits: this checks the timing figures, not this (shared, noisy) machine's
    # ability to meet a 5-period deadline; missed commands are counted, not fatal
    code, r, _ = _hil_run(tmp_path, "--controller", "pid", "--mode", "realtime",
                          "--command-timeout-periods", "2000", "--heartbeat-timeout-s", "5",
                          "--limit", "answered_fraction off")
    assert r["outcome"] in ("pass", "fail") and r["mode"] == "realtime", r["reason"]
    t = r["timing"]
    lat, cl = t["lateness_us"], t["command_latency_us"]
    for stats in (lat, cl):
        assert 0.0 <= stats["p50"] <= stats["p99"] <= stats["max"]
    assert lat["n"] == r["steps"]["done"] + 1 and cl["n"] == r["steps"]["answered"]
    assert t["missed_commands"] == r["steps"]["done"] - r["steps"]["answered"]
    assert t["period_s"] == pytest.approx(1e-3)
    _assert_dut_was_another_process(r)


def test_dut_cmd_runs_any_executable_the_same_way(tmp_path):
    # dut_minimal is a bare P loop: it runs the protocol right but does not track the force well enough
    # for table1-1's limits, so it may fail them; what matters here is that it ran and was judged
    code, r, _ = _hil_run(tmp_path, "--dut-cmd", sys.executable, str(HERE / "dut_minimal.py"))
    assert r["outcome"] in ("pass", "fail") and code == {"pass": 0, "fail": 1}[r["outcome"]], r["reason"]
    assert r["safe_stop"] is None and all(m["outcome"] != "skip" for m in r["measurements"] if m["limit"])
    assert r["dut"]["controller"] is None and r["dut"]["argv"][-1].endswith("dut_minimal.py")
    assert r["steps"]["done"] == r["steps"]["answered"] == 2000
    assert r["frames"]["plant_per_message"]["DutCommand"]["received"] == 2000
    for name in CYCLIC:
        assert r["frames"]["dut_per_message"][name]["received"] == r["frames"]["plant_per_message"][name]["sent"]
    _assert_dut_was_another_process(r)


def test_dut_that_exits_at_once_fails_the_run_naming_its_exit_code(tmp_path, capsys):
    code, r, _ = _hil_run(tmp_path, "--dut-cmd", sys.executable, "-c", "import sys; sys.exit(7)")
    assert code == 3
    assert r["outcome"] == "error" and r["reason_code"] == "dut_exited"
    assert "exit code 7" in r["reason"]
    assert r["dut"]["exit_code"] == 7
    assert "exit code 7" in capsys.readouterr().err


@pytest.mark.skipif(not afcan_available(), reason="this kernel has no SocketCAN (AF_CAN): socketcan run skipped")
def test_socketcan_vcan0_run(tmp_path):
    if not Path("/sys/class/net/vcan0").exists():
        pytest.skip("SocketCAN present but no vcan0 interface (ip link add dev vcan0 type vcan && ip link set up vcan0)")
    code, r, _ = _hil_run(tmp_path, "--controller", "pid", "--bus-interface", "socketcan", "--bus-channel", "vcan0")
    assert code == 0, r["reason"]
    assert r["bus"]["interface"] == "socketcan"
    _assert_frames_agree(r)


def test_two_simultaneous_runs_on_one_udp_port_do_not_hear_each_other(tmp_path):
    """Different groups, the same port: each socket gets only its own group's datagrams (IPV6_MULTICAST_ALL = 0)."""
    import threading

    import hil
    from hil_shared.bus import unique_multicast_group, unique_port

    port = unique_port()
    buses = [{"channel": unique_multicast_group(), "port": port} for _ in range(2)]
    results = [None, None]

    def one(i):
        results[i] = hil.run("table2-1", dut="pid", duration_s=1.5, out=str(tmp_path / f"run{i}"), bus=buses[i],
                             dut_poll=False, heartbeat_timeout_s=30.0, lockstep_timeout_s=30.0)  # (a loaded CI)

    threads = [threading.Thread(target=one, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results[0].bus["port"] == results[1].bus["port"] == port
    assert results[0].bus["channel"] != results[1].bus["channel"]
    for r in results:
        r = r.to_json()
        assert r["outcome"] == "pass", r["reason"]
        _assert_frames_agree(r)  # every cyclic frame sent by one side was received by the other, no more
        plant, dut = r["frames"]["plant_per_message"], r["frames"]["dut_per_message"]
        assert plant["DutHeartbeat"]["received"] <= dut["DutHeartbeat"]["sent"]
        assert dut["PlantStatus"]["received"] <= plant["PlantStatus"]["sent"]
        assert plant["DutCommand"]["stale"] == 0 and r["frames"]["plant"]["repeated"] == 0
        assert r["frames"]["dut"]["repeated"] == 0 and r["frames"]["dut"]["unknown_id"] == 0
