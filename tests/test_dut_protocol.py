"""The reference DUT process against a scripted plant side of the run protocol (real process, real bus)."""

import json
import sys
import time
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from dut_plant_double import PlantDouble  # noqa: E402

from dut_adapters.launch.process import ProcessAdapter  # noqa: E402
from dut_adapters.reference import reference_argv  # noqa: E402
from dut_adapters.reference.options import ReferenceOptions  # noqa: E402
from dut_adapters.reference.calibration import Calibration  # noqa: E402
from dut_adapters.reference.nominal import load_nominal_params  # noqa: E402
from hil_shared.bus import BusConfig  # noqa: E402

CAL = Calibration.from_nominal(load_nominal_params())
P1_MV = CAL.pressure.to_mV(2.0e6)
P2_MV = CAL.pressure.to_mV(5.0e5)
PT_MV = CAL.tank.to_mV(5.0e5)
XL_MV = CAL.position.to_mV(0.0)


@pytest.fixture
def rig(tmp_path):
    bus = BusConfig().resolved()
    plant = PlantDouble(bus)
    adapters = []

    def start(*extra):
        a = ProcessAdapter(reference_argv() + list(extra))
        a.start(bus, tmp_path)
        adapters.append(a)
        assert plant.wait_ready(60.0), (tmp_path / "dut.stderr").read_text()
        return a

    yield plant, start, tmp_path
    for a in adapters:
        a.stop(5.0)
    plant.close()


def _report(tmp_path):
    return json.loads((tmp_path / "dut_report.json").read_text())


def _step(plant, n, **kw):
    kw.setdefault("p1_mV", P1_MV)
    kw.setdefault("p2_mV", P2_MV)
    kw.setdefault("tank_mV", PT_MV)
    kw.setdefault("xl_mV", XL_MV)
    return plant.step(n, **kw)


def _finish(plant, a, step, state=3):
    for _ in range(5):
        plant.status(state, step)
        time.sleep(0.02)
    return a.wait(20.0)


def test_dut_answers_every_step_counts_frames_and_exits_0_on_finished(rig):
    plant, start, tmp_path = rig
    a = start()
    states_before = {hb["State"] for hb in plant.heartbeats}
    assert states_before <= {0, 1} and 1 in states_before  # init/ready, not running yet
    n_steps = 300
    answers = [_step(plant, n, force_ref_N=200.0) for n in range(n_steps)]
    assert all(c is not None for c in answers)
    assert [c["StepEcho"] for c in answers] == [n % 1024 for n in range(n_steps)]
    # the DUT's own rolling counter advances by one per command
    assert [c["Counter"] for c in answers[:20]] == [n % 16 for n in range(20)]
    plant.drain()
    assert plant.heartbeats[-1]["State"] == 2  # running
    assert _finish(plant, a, n_steps) == 0
    rep = _report(tmp_path)
    by = rep["frames"]["by_message"]
    for name in ("PlantAnalog", "PlantMotion", "ForceSetpoint"):
        assert by[name]["received"] == plant.sent[name] == n_steps
        assert by[name]["lost"] == 0 and by[name]["stale"] == 0 and by[name]["corrupt"] == 0
    assert by["DutCommand"]["sent"] == n_steps
    assert rep["steps"]["answered"] == n_steps and rep["steps"]["first"] == 0 and rep["steps"]["last"] == n_steps - 1
    assert rep["exit_reason"] == "plant_finished" and rep["exit_code"] == 0 and rep["fault"] is None
    assert rep["timing"]["step_cost_us"]["n"] == n_steps
    assert rep["firmware"]["calibration"] == CAL.as_dict()


def test_dut_counts_lost_and_stale_sensor_frames(rig):
    plant, start, tmp_path = rig
    a = start()
    for n in range(40):
        # PlantAnalog of steps 10..14 never arrives: the DUT uses the newest (stale) one
        assert _step(plant, n, send_analog=not (10 <= n < 15)) is not None
    assert _finish(plant, a, 40) == 0
    by = _report(tmp_path)["frames"]["by_message"]
    assert by["PlantAnalog"]["received"] == 35
    assert by["PlantAnalog"]["lost"] == 5
    assert by["PlantAnalog"]["stale"] == 5
    assert by["PlantMotion"]["stale"] == 0 and by["ForceSetpoint"]["lost"] == 0


def test_dut_counts_corrupt_frames_and_ignores_them(rig):
    plant, start, tmp_path = rig
    a = start()
    assert _step(plant, 0) is not None
    good = plant.proto.encode("PlantAnalog", {"P1Voltage": P1_MV, "P2Voltage": P2_MV, "TankVoltage": PT_MV}, 1)
    import can

    bad = bytes([good[0] ^ 0xFF]) + good[1:]
    plant.ep.send(can.Message(arbitration_id=0x110, data=bad, is_extended_id=False))
    plant.ep.send(can.Message(arbitration_id=0x110, data=good[:5], is_extended_id=False))
    plant.ep.send(can.Message(arbitration_id=0x7FF, data=good, is_extended_id=False))
    assert _step(plant, 1) is not None
    assert _finish(plant, a, 2) == 0
    rep = _report(tmp_path)
    assert rep["frames"]["by_message"]["PlantAnalog"]["corrupt"] == 1
    assert rep["frames"]["by_message"]["PlantAnalog"]["bad_length"] == 1
    assert rep["frames"]["other"]["unknown_id"] == 1
    assert rep["frames"]["by_message"]["PlantAnalog"]["ok"] == 2


def test_sensor_out_of_range_sets_fault_heartbeat_and_zero_commands(rig):
    plant, start, tmp_path = rig
    a = start("--sensor-low-mV", "100", "--sensor-high-mV", "9000", "--sensor-fault-samples", "1")
    assert _step(plant, 0) is not None
    cmd = _step(plant, 1, p1_mV=9500.0)
    assert cmd is not None and (cmd["DriveCmd"], cmd["Valve1Cmd"], cmd["Valve2Cmd"]) == (0, 0, 0)
    time.sleep(0.1)
    plant.drain()
    assert plant.heartbeats[-1]["State"] == 3 and plant.heartbeats[-1]["FaultCode"] == 1
    assert _finish(plant, a, 2, state=2) == 0  # the plant's safe stop ends the DUT with 0
    rep = _report(tmp_path)
    assert rep["state"] == "fault" and rep["fault"]["name"] == "sensor_out_of_range"
    assert "P1Voltage" in rep["fault"]["detail"] and rep["exit_reason"] == "plant_safe_stop"
    assert rep["plant"]["state"] == "safe_stop"


def test_dut_exits_0_with_report_on_sigterm(rig):
    plant, start, tmp_path = rig
    a = start()
    assert _step(plant, 0) is not None
    a._terminate()
    assert a.wait(20.0) == 0
    assert _report(tmp_path)["exit_reason"] == "sigterm"


def test_dut_without_bus_channel_is_a_config_error(tmp_path):
    a = ProcessAdapter(reference_argv())
    # an interface without a channel: BusConfig.to_env would refuse, so give the env by hand
    a.start(BusConfig().resolved(), tmp_path, env={"HIL_CAN_CHANNEL": ""})
    assert a.wait(60.0) == 2
    assert "HIL_CAN_CHANNEL" in (tmp_path / "dut.stderr").read_text()
    assert _report(tmp_path)["exit_reason"] == "config_error"


def test_bad_nominal_override_is_a_config_error_naming_the_key(tmp_path):
    a = ProcessAdapter(reference_argv(ReferenceOptions(nominal_set={"load.nope": 1.0})))
    a.start(BusConfig().resolved(), tmp_path)
    assert a.wait(60.0) == 2
    assert "load.nope" in (tmp_path / "dut.stderr").read_text()
