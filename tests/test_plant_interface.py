"""Plant interface: determinism, sensors as ADC voltages, encoder, faults, truth layout."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hil_shared.errors import ConfigError
from plant_emulator.model import equations as m
from plant_emulator.model.params import load_plant_params
from plant_emulator.model.plant import TRUTH_NAMES, Plant
from plant_emulator.model.sensors import SensorReading


@pytest.fixture(scope="module")
def params():
    return load_plant_params()


def _drive(plant, n=400, seed_inputs=3):
    rng = np.random.default_rng(seed_inputs)
    cmds = rng.uniform(-4.0, 4.0, size=(n, 3))
    out = []
    for k in range(n):
        plant.step(cmds[k, 0], cmds[k, 1], cmds[k, 2], 0.008 * math.sin(2 * math.pi * k * 1e-3))
        r = plant.sensor_voltages()
        out.append(np.concatenate((plant.truth_vector(), [r.p1_mV, r.p2_mV, r.ptank_mV, r.xL_mV, r.motor_speed_rpm])))
    return np.array(out)


def test_same_inputs_and_seed_give_identical_runs_bit_for_bit(params):
    a = _drive(Plant(params, seed=7))
    b = _drive(Plant(params, seed=7))
    assert np.array_equal(a, b)
    plant = Plant(params, seed=7)
    _drive(plant, n=50)
    plant.reset()
    assert np.array_equal(_drive(plant), a)  # reset restarts everything, noise included
    c = _drive(Plant(params, seed=8))
    n_true = len(TRUTH_NAMES)
    assert np.array_equal(a[:, :n_true], c[:, :n_true])  # the seed only affects the sensor noise
    assert not np.array_equal(a[:, n_true:], c[:, n_true:])


def test_interface_shape(params):
    plant = Plant(params)
    assert plant.STATE_NAMES == m.STATE_NAMES and len(plant.state) == len(plant.STATE_NAMES)
    assert all("_" in n for n in plant.STATE_NAMES)
    truth = plant.truth()
    assert tuple(truth) == Plant.TRUTH_NAMES
    for key in ("force_N", "p1_Pa", "p2_Pa", "ptank_Pa", "load_position_m", "drive_cmd_V", "q_pump_displacement_m3_s"):
        assert key in truth
    assert plant.force_N == truth["force_N"]
    plant.step(1.0, 0.0, 0.0, 0.0)
    assert plant.t_s == pytest.approx(1e-3)
    s = plant.state
    s[:] = 0.0
    assert plant.state[m.X_N1] != 0.0  # state is a copy
    assert isinstance(plant.sensor_voltages(), SensorReading)


def test_sensor_voltages_follow_gain_offset_and_adc(params):
    quiet = params.replace({"sensors.p_noise": 0.0, "sensors.ptank_noise": 0.0, "sensors.xL_noise": 0.0})
    plant = Plant(quiet)
    plant.reset(x_L0_m=0.01)
    r = plant.sensor_voltages()
    t = plant.truth()
    s = quiet.sensors
    lsb = (s.adc_max - s.adc_min) / 2**s.adc_bits
    assert r.p1_mV == pytest.approx(s.p_gain * t["p1_Pa"] + s.p_offset, abs=lsb / 2 + 1e-9)
    assert r.ptank_mV == pytest.approx(s.ptank_gain * t["ptank_Pa"] + s.ptank_offset, abs=lsb / 2 + 1e-9)
    assert r.xL_mV == pytest.approx(s.xL_gain * 0.01 + s.xL_offset, abs=lsb / 2 + 1e-9)
    assert (r.p1_mV - s.adc_min) / lsb == pytest.approx(round((r.p1_mV - s.adc_min) / lsb), abs=1e-6)  # on the ADC grid
    # range clipping: far outside the range reads the end of the range
    assert plant._sensors.adc(1e9) == pytest.approx(s.adc_max - lsb)
    assert plant._sensors.adc(-1e9) == s.adc_min


def test_sensor_noise_is_seeded_and_has_the_set_sigma(params):
    plant = Plant(params, seed=1)
    vals = []
    for _ in range(2000):
        plant.step(0.0, 0.0, 0.0, 0.0)
        a = plant.sensor_voltages()
        assert plant.sensor_voltages() == a  # same tick, same reading
        vals.append(a.xL_mV)
    sigma = np.std(vals)
    assert 0.6 * params.sensors.xL_noise < sigma < 1.6 * params.sensors.xL_noise + 2.5


def test_noise_drawn_ahead_in_slices_equals_the_noise_drawn_a_block_at_once(params):
    """The emulator draws the next noise block a slice a tick after its frames went out (prefetch_noise):
    the readings are bit for bit those of a plant that draws each block when it first needs it."""
    ahead, at_once = Plant(params, seed=7), Plant(params, seed=7)
    for k in range(2300):  # across two block boundaries (1024 ticks a block)
        for p in (ahead, at_once):
            p.step(0.5, 0.1, -0.1, 0.0)
        ahead.prefetch_noise()
        assert ahead.sensor_voltages() == at_once.sensor_voltages(), k
    # a block that the prefetch has only begun is finished when it is needed
    partial, fresh = Plant(params, seed=9), Plant(params, seed=9)
    for k in range(1024 - 40):
        partial.step(0.0, 0.0, 0.0, 0.0)
        fresh.step(0.0, 0.0, 0.0, 0.0)
    for _ in range(3):
        partial.prefetch_noise()  # the Generator and two slices of the 16 the next block takes
    for k in range(100):
        partial.step(0.0, 0.0, 0.0, 0.0)
        fresh.step(0.0, 0.0, 0.0, 0.0)
        assert partial.sensor_voltages() == fresh.sensor_voltages(), k


def test_encoder_speed_is_quantised_and_tracks_true_speed(params):
    plant = Plant(params)
    for _ in range(300):
        # valve 1 drains the rodless side the pump delivers into, the check valve refills the rod
        # side from the tank: the pump circulates tank -> return and turns against its Coulomb torque
        plant.step(1.0, -10.0, 0.0, 0.0)
    r = plant.sensor_voltages()
    true_rpm = plant.truth()["motor_speed_rpm"]
    quantum = 60.0 / (params.encoder.counts_per_rev * 1e-3)
    assert abs(true_rpm) > 50.0
    assert r.motor_speed_rpm / quantum == pytest.approx(round(r.motor_speed_rpm / quantum), abs=1e-6)
    assert r.motor_speed_rpm == pytest.approx(true_rpm, abs=0.02 * abs(true_rpm) + quantum)


def test_valve_stuck_fault_freezes_spool_and_clears(params):
    plant = Plant(params)
    plant.set_actuator_fault(valve1_stuck_at=0.5)
    for _ in range(50):
        plant.step(0.0, -10.0, 0.0, 0.0)
    assert plant.truth()["valve1_spool_m"] == 0.5 * params.valve.x_max
    assert plant.truth()["q_valve1_supply_m3_s"] > 0.0
    plant.set_actuator_fault()
    for _ in range(50):
        plant.step(0.0, -10.0, 0.0, 0.0)
    assert plant.truth()["valve1_spool_m"] == pytest.approx(-params.valve.x_max, rel=1e-3)
    with pytest.raises(ConfigError, match="valve2_stuck_at"):
        plant.set_actuator_fault(valve2_stuck_at=2.0)
    with pytest.raises(ConfigError, match="drive_torque_limit_Nm"):
        plant.set_actuator_fault(drive_torque_limit_Nm=math.nan)


def test_bad_construction_arguments(params):
    with pytest.raises(ConfigError, match="control_period_s"):
        Plant(params, control_period_s=0.0)
    with pytest.raises(ConfigError, match="substeps"):
        Plant(params, substeps=0)
    with pytest.raises(ConfigError, match="x_L0_m"):
        Plant(params).reset(x_L0_m=1.0)


def _python_stages(params, commands, seed=5):
    """The plant's control period done in Python stage by stage (actuators, model, encoder, sensors),
    as Plant.step did before it became one compiled call: the reference the compiled period must equal."""
    from plant_emulator.model.actuators import Actuators
    from plant_emulator.model.sensors import Sensors

    ref = Plant(params, seed=seed)  # for its initial state only
    x, u, p, aux = ref._x.copy(), ref._u.copy(), ref._p.copy(), ref._aux.copy()
    work = np.zeros((5, m.NX))
    act, sen = Actuators(params), Sensors(params, ref.control_period_s, seed)
    count_prev = count_now = sen.encoder_count(0.0)
    rows = []
    for tick, (d, v1, v2, xl) in enumerate(commands, start=1):
        i_ref, x1, x2 = act.convert(d, v1, v2)
        x_prev = u[m.U_XLREF]
        x_ref = act.load_reference(xl, x_prev)
        u[m.U_IREF], u[m.U_XV1], u[m.U_XV2], u[m.U_XLREF] = i_ref, x1, x2, x_ref
        u[m.U_VLREF] = (x_ref - x_prev) / ref.control_period_s if tick > 1 else 0.0
        assert m.advance(x, u, p, ref.dt_s, ref.substeps, work, aux)
        count_prev, count_now = count_now, sen.encoder_count(float(x[m.X_TH]))
        p1, p2, pt = aux[m.A_P1:m.A_PT + 1].tolist()
        r = sen.read(tick, p1, p2, pt, float(x[m.X_XL]), count_now - count_prev)
        rows.append(np.concatenate((x, aux, act.applied_V, [r.p1_mV, r.p2_mV, r.ptank_mV, r.xL_mV,
                                                            r.motor_speed_rpm])))
    return np.array(rows), act.counters


def test_the_compiled_control_period_equals_the_python_stages_bit_for_bit(params):
    """Actuator sanitising (NaN, saturation), model, encoder and sensors (noise blocks crossed) in one call."""
    rng = np.random.default_rng(11)
    n = 1100  # past the first 1024-tick noise block
    commands = np.column_stack((rng.uniform(-12.0, 12.0, (n, 3)), 0.01 * np.sin(np.arange(n) * 0.01)))
    commands[100, 0] = math.nan
    commands[200, 1] = math.inf
    commands[300, 3] = math.nan
    expected, counters = _python_stages(params, commands)
    plant = Plant(params, seed=5)
    got = []
    for d, v1, v2, xl in commands:
        plant.step(d, v1, v2, xl)
        r = plant.sensor_voltages()
        assert type(r.p1_mV) is float
        got.append(np.concatenate((plant._x, plant._aux, plant._applied, [r.p1_mV, r.p2_mV, r.ptank_mV, r.xL_mV,
                                                                         r.motor_speed_rpm])))
    np.testing.assert_array_equal(np.array(got), expected)
    assert plant.actuator_counters == counters
    assert counters["drive_nonfinite"] == 1 and counters["xL_ref_nonfinite"] == 1 and counters["drive_saturated"] > 50


def _assembled_truth(plant: Plant) -> np.ndarray:
    """The truth vector as :meth:`Plant.truth_vector` assembles it in Python (the compiled copy set aside)."""
    valid, plant._truth_valid = plant._truth_valid, False
    try:
        return plant.truth_vector()
    finally:
        plant._truth_valid = valid


def test_the_truth_vector_the_compiled_period_fills_equals_the_assembled_one_bit_for_bit(params):
    """Every tick (commands saturated and NaN, a stuck valve set and cleared mid-run, a reset) the truth
    vector :func:`~plant_emulator.model.period.step_period` copies out is the Python concatenation's, and a
    fault that moves the state between steps is seen at once."""
    plant = Plant(params, 1e-3, seed=4)
    rng = np.random.default_rng(5)
    checked = 0
    for k in range(600):
        if k == 200:
            plant.set_actuator_fault(valve1_stuck_at=0.5)
            assert plant.truth_vector()[1 + m.X_XV1] == 0.5 * plant.param_vector[m.P_XMAXV]
        if k == 350:
            plant.set_actuator_fault()
        if k == 450:
            plant.reset(0.01)
            assert np.array_equal(plant.truth_vector(), _assembled_truth(plant))
        drive = math.nan if k % 97 == 0 else rng.uniform(-12.0, 12.0)
        plant.step(drive, rng.uniform(-4.0, 4.0), rng.uniform(-4.0, 4.0), 0.004 * math.sin(k * 1e-2))
        got = plant.truth_vector()
        assert got.tobytes() == _assembled_truth(plant).tobytes()
        got[0] = -1.0  # a copy: the caller may keep or change it
        assert plant.truth_vector()[0] == plant.t_s
        checked += 1
    assert checked == 600
