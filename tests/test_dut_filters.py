"""The reference DUT's pressure filter and calibration."""

import math
import random

import numpy as np
import pytest
from scipy.signal import butter, lfilter

from dut_adapters.reference.calibration import RPM_TO_RAD_S, Calibration, LinearSensor
from dut_adapters.reference.biquad import Biquad, butter2_lowpass
from dut_adapters.reference.nominal import load_nominal_params
from hil_shared.errors import ConfigError

FS = 1000.0


@pytest.mark.parametrize("cutoff", [50.0, 150.0, 200.0])
def test_butterworth_dc_gain_is_one(cutoff):
    f = Biquad.butter_lowpass(cutoff, FS)
    assert f.dc_gain == pytest.approx(1.0, abs=1e-12)
    f.reset()
    f.z1 = f.z2 = 0.0
    f.primed = True  # start at rest, not primed, to see the step settle to the input
    y = [f(3.5e6) for _ in range(2000)]
    assert y[-1] == pytest.approx(3.5e6, rel=1e-9)


@pytest.mark.parametrize("cutoff", [50.0, 150.0, 200.0])
def test_butterworth_is_3dB_down_at_cutoff(cutoff):
    f = Biquad.butter_lowpass(cutoff, FS)
    assert 20 * math.log10(f.gain_at(cutoff, FS)) == pytest.approx(-3.0103, abs=0.01)
    assert f.gain_at(cutoff / 10, FS) == pytest.approx(1.0, abs=0.01)
    assert f.gain_at(0.45 * FS, FS) < 0.1


def test_butterworth_sine_at_cutoff_is_attenuated_by_sqrt2():
    cutoff = 150.0
    f = Biquad.butter_lowpass(cutoff, FS)
    f.primed = True  # at rest
    n = 4000
    y = np.array([f(math.sin(2 * math.pi * cutoff * k / FS)) for k in range(n)])
    amplitude = np.max(np.abs(y[n // 2:]))
    assert amplitude == pytest.approx(1 / math.sqrt(2), rel=0.02)


@pytest.mark.parametrize("sample_rate", [500.0, 1000.0, 2000.0])
def test_butterworth_coefficients_equal_scipy_butter_bit_for_bit(sample_rate):
    """The DUT computes them without scipy (start-up time); they must be scipy's exactly."""
    for cutoff in list(np.linspace(0.5, 0.499 * sample_rate, 200)) + [30.0, 50.0, 100.0, 150.0, 200.0]:
        b, a = butter2_lowpass(float(cutoff), sample_rate)
        b_ref, a_ref = butter(2, cutoff / (0.5 * sample_rate), btype="low")
        assert b == tuple(float(x) for x in b_ref), cutoff
        assert a == tuple(float(x) for x in a_ref), cutoff


def test_biquad_matches_scipy_lfilter():
    b, a = butter(2, 150.0 / (FS / 2))
    rng = random.Random(1)
    x = [rng.gauss(0.0, 1.0) for _ in range(500)]
    f = Biquad(tuple(b), tuple(a))
    f.primed = True  # scipy starts at rest
    ours = [f(v) for v in x]
    np.testing.assert_allclose(ours, lfilter(b, a, x), rtol=1e-10, atol=1e-12)
    assert butter2_lowpass(150.0, FS)[0] == pytest.approx(tuple(b))


def test_primed_filter_passes_a_constant_without_transient():
    f = Biquad.butter_lowpass(150.0, FS)
    assert [f(2.0e6) for _ in range(5)] == pytest.approx([2.0e6] * 5, rel=1e-12)


@pytest.mark.parametrize("cutoff", [0.0, -1.0, 500.0, 800.0, float("nan")])
def test_butterworth_rejects_cutoff_outside_nyquist(cutoff):
    with pytest.raises(ConfigError, match="cutoff"):
        butter2_lowpass(cutoff, FS)


def test_calibration_round_trip_uses_nominal_values():
    nominal = load_nominal_params()
    cal = Calibration.from_nominal(nominal)
    assert cal.pressure.gain_mV_per_unit == nominal["sensors.pressure_gain_mV_per_Pa"]
    assert cal.position.offset_mV == nominal["sensors.position_offset_mV"]
    for p in (0.0, 5e5, 2e6, 1.2e7):
        assert cal.pressure.to_si(cal.pressure.to_mV(p)) == pytest.approx(p, rel=1e-12, abs=1e-6)
        assert cal.pressure.to_si(cal.pressure.to_mV(p)) == pytest.approx(nominal.pressure_Pa(cal.pressure.to_mV(p)))
    for x in (-0.02, 0.0, 0.012):
        assert cal.position.to_si(cal.position.to_mV(x)) == pytest.approx(x, abs=1e-12)
        assert cal.position.to_si(cal.position.to_mV(x)) == pytest.approx(nominal.position_m(cal.position.to_mV(x)))


def test_tank_sensor_has_its_own_calibration():
    nominal = load_nominal_params()
    cal = Calibration.from_nominal(nominal)
    assert cal.tank.gain_mV_per_unit == nominal["sensors.ptank_gain_mV_per_Pa"]
    assert cal.tank.to_si(cal.tank.to_mV(5e5)) == pytest.approx(5e5)


def test_calibration_follows_nominal_overrides():
    nominal = load_nominal_params(overrides={"sensors.pressure_offset_mV": 400.0})
    assert Calibration.from_nominal(nominal).pressure.to_si(400.0) == 0.0


def test_sensor_with_zero_gain_is_a_config_error():
    with pytest.raises(ConfigError, match="gain"):
        LinearSensor("p1", 0.0, 500.0)


def test_rpm_to_rad_s():
    assert 60.0 * RPM_TO_RAD_S == pytest.approx(2 * math.pi)
