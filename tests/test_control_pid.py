"""PID baseline: step response, anti-windup, saturation, force-sign switching, interface."""

from __future__ import annotations

import math

import pytest

from dut_adapters.reference.control import CONTROLLERS, Commands, Measurements, make_controller, saturate
from dut_adapters.reference.control.controllers import pressure_refs
from dut_adapters.reference.control.pid import PID
from dut_adapters.reference.nominal import load_nominal_params
from hil_shared.errors import ConfigError

DT = 1e-3


def first_order_plant_run(pid: PID, ref, n, gain=2.0, tau=0.05):
    """Discretised y' = (gain u - y)/tau (exact ZOH); returns y and u histories."""
    a = math.exp(-DT / tau)
    y, ys, us = 0.0, [], []
    for k in range(n):
        r = ref(k) if callable(ref) else ref
        u = pid.update(r, y)
        y = a * y + (1 - a) * gain * u
        ys.append(y)
        us.append(u)
    return ys, us


def test_pid_step_response_on_first_order_plant():
    pid = PID(kp=1.0, ki=20.0, kd=0.0, dt=DT, u_max=10.0)
    ys, _ = first_order_plant_run(pid, 1.0, 1000)
    assert ys[-1] == pytest.approx(1.0, abs=1e-3)  # integral action: no steady error
    assert max(ys) < 1.15  # modest overshoot
    t_rise = next(k for k, y in enumerate(ys) if y > 0.9) * DT
    assert 0.005 < t_rise < 0.3


def test_pid_derivative_on_measurement_has_no_reference_kick():
    pid = PID(kp=0.0, ki=0.0, kd=1.0, dt=DT)
    pid.update(0.0, 0.0)
    assert pid.update(100.0, 0.0) == 0.0  # reference step, constant measurement: no D output
    u = pid.update(100.0, 1.0)  # measurement moves: filtered derivative opposes it
    assert u < 0.0


def test_pid_output_saturates():
    pid = PID(kp=1e3, ki=0.0, kd=0.0, dt=DT, u_max=10.0)
    assert pid.update(1.0, 0.0) == 10.0
    assert pid.update(-1.0, 0.0) == -10.0
    assert saturate(float("nan")) == 0.0
    assert saturate(12.0) == 10.0 and saturate(-12.0) == -10.0


def test_anti_windup_limits_integrator_and_speeds_recovery():
    def run(aw):
        pid = PID(kp=1.0, ki=50.0, kd=0.0, dt=DT, u_max=1.0, aw_gain=aw)
        # unreachable reference for 1 s (plant gain 2, u limited to 1 -> y <= 2), then back to 0.5
        ys, us = first_order_plant_run(pid, lambda k: 5.0 if k < 1000 else 0.5, 2000)
        return pid, ys, us

    pid_aw, ys_aw, us_aw = run(1.0)
    pid_no, ys_no, us_no = run(0.0)
    # with back-calculation the integral stays near the saturation level; without it, it winds up
    assert abs(pid_no.integral) > 10 * abs(pid_aw.integral) or max(abs(u) for u in us_no[1000:1100]) >= 1.0
    # recovery: time after the reference drop until the output leaves saturation
    def leave(us):
        return next((k for k in range(1000, 2000) if abs(us[k]) < 0.999), 2000)
    assert leave(us_aw) < leave(us_no)
    assert ys_aw[-1] == pytest.approx(0.5, abs=1e-2)


def test_pressure_refs_follow_the_force_sign_and_reproduce_the_force():
    A1, A2, pl, band = 4.909e-4, 3.369e-4, 5e5, 100.0
    for F in (-2000.0, -500.0, -60.0, -1.0, 0.0, 1.0, 60.0, 500.0, 2000.0):
        p1, p2, w = pressure_refs(F, A1, A2, pl, band)
        assert A1 * p1 - A2 * p2 == pytest.approx(F, abs=1e-9)
        assert 0.0 <= w <= 1.0
    p1, p2, w = pressure_refs(1000.0, A1, A2, pl, band)
    assert w == 1.0 and p2 == pl and p1 == pytest.approx((1000.0 + A2 * pl) / A1)
    p1, p2, w = pressure_refs(-1000.0, A1, A2, pl, band)
    assert w == 0.0 and p1 == pl and p2 == pytest.approx((A1 * pl + 1000.0) / A2)
    # continuous through zero (no jump in either reference)
    prev = pressure_refs(-150.0, A1, A2, pl, band)
    for k in range(1, 301):
        cur = pressure_refs(-150.0 + k, A1, A2, pl, band)
        assert abs(cur[0] - prev[0]) < 2e4 and abs(cur[1] - prev[1]) < 2e4
        prev = cur


def m(F=0.0, p1=5e5, p2=5e5, xL=0.0, t=0.0):
    return Measurements(t_s=t, force_ref_N=F, p1_Pa=p1, p2_Pa=p2, ptank_Pa=5e5, x_L_m=xL, motor_speed_rad_s=0.0)


def test_pid_controller_valve_roles_switch_with_force_sign():
    nominal = load_nominal_params()
    c = make_controller("pid", nominal, DT)
    # F_ref > 0, chambers at tank pressure: chamber 1 must rise -> valve 1 supplies, drive positive;
    # chamber 2 at its set point -> valve 2 ~ 0
    cmd = c.update(m(F=1000.0))
    assert isinstance(cmd, Commands)
    assert cmd.valve1_V > 0 and cmd.drive_V > 0 and abs(cmd.valve2_V) < 1e-9
    c.reset()
    cmd = c.update(m(F=-1000.0))
    assert cmd.valve2_V > 0 and cmd.drive_V < 0 and abs(cmd.valve1_V) < 1e-9
    # a chamber above its reference is drained
    c.reset()
    cmd = c.update(m(F=0.0, p1=3e6, p2=5e5))
    assert cmd.valve1_V < 0 and cmd.drive_V < 0


def test_controller_commands_are_saturated():
    nominal = load_nominal_params()
    for name in CONTROLLERS:
        c = make_controller(name, nominal, DT)
        for k in range(50):
            cmd = c.update(m(F=1e5 * (-1) ** k, p1=0.0, p2=2e7, xL=0.04 * (-1) ** k, t=k * DT))
            for u in (cmd.drive_V, cmd.valve1_V, cmd.valve2_V):
                assert -10.0 <= u <= 10.0


def test_make_controller_rejects_unknown_names_and_bad_args():
    nominal = load_nominal_params()
    with pytest.raises(ConfigError, match="unknown controller 'lqr'"):
        make_controller("lqr", nominal, DT)
    with pytest.raises(ConfigError):
        make_controller("pid", nominal, 0.0)
    with pytest.raises(ConfigError, match="sign_error"):
        make_controller("pid", nominal, DT, sign_error="G_xc3")
    with pytest.raises(ConfigError):
        make_controller("pl", nominal, DT, comp_gain={"G_ff3": 2.0})


def test_reset_restores_initial_behaviour():
    nominal = load_nominal_params()
    c = make_controller("fl", nominal, DT)
    first = [c.update(m(F=100.0 * k, xL=1e-3 * k, t=k * DT)) for k in range(20)]
    c.reset()
    second = [c.update(m(F=100.0 * k, xL=1e-3 * k, t=k * DT)) for k in range(20)]
    assert first == second
