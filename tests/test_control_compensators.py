"""Compensators (eqs. 36-40, 49-52, 62-63, 64-67): discrete realisation vs continuous transfer function."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dut_adapters.reference.control import make_controller, Measurements
from dut_adapters.reference.control import compensators as comp
from dut_adapters.reference.control.filters import FilteredLTI
from dut_adapters.reference.nominal import load_nominal_params
from dut_adapters.reference.control import linear_models as lm

DT = 1e-3


@pytest.fixture(scope="module")
def nominal():
    return load_nominal_params()


@pytest.fixture(scope="module")
def blocks(nominal):
    lp = nominal.linear()
    fc = nominal["control.comp_filter_hz"]
    return {n: FilteredLTI(*comp.compensator_tf(n, lp), DT, fc) for n in comp.COMPENSATORS}


@pytest.mark.parametrize("name", comp.COMPENSATORS)
def test_discrete_matches_continuous_below_filter_bandwidth(blocks, nominal, name):
    b = blocks[name]
    fc = nominal["control.comp_filter_hz"]
    f = np.array([0.5, 2.0, 5.0, fc / 4])
    hd = b.dfreqresp(f)
    hc = b.cfreqresp(f, with_filter=True)
    # prewarped Tustin: the realisation equals G F up to frequency warping, small below f_c
    np.testing.assert_allclose(np.abs(hd) / np.abs(hc), 1.0, atol=0.01)
    np.testing.assert_allclose(np.angle(hd / hc, deg=True), 0.0, atol=1.0)
    # and G F follows the compensator G itself well below f_c (filter phase lag ~ 2 zeta f/f_c rad)
    fl = np.array([0.5, 1.0, 2.0])
    g = b.cfreqresp(fl, with_filter=False)
    hdl = b.dfreqresp(fl)
    r = fl / fc
    lag_deg = np.degrees(np.arctan2(2 * nominal["control.comp_filter_zeta"] * r, 1 - r * r))  # the filter's own lag
    np.testing.assert_allclose(np.abs(hdl) / np.abs(g), 1.0, atol=0.01)
    assert np.all(np.abs(np.angle(hdl / g, deg=True)) <= 1.1 * lag_deg + 0.5)


@pytest.mark.parametrize("name", ["G_xc1", "G_xc3", "G_ff3", "G_pc2"])
def test_time_domain_recursion_matches_frequency_response(blocks, name):
    b = blocks[name]
    f = 2.0
    n = int(3.0 / DT)
    t = np.arange(n) * DT
    u = np.sin(2 * math.pi * f * t)
    b.reset()
    b.steady_start = False
    y = np.array([b.update(x) for x in u])
    b.reset()
    b.steady_start = True
    # fit the last two periods
    sl = slice(n - int(2 / f / DT), n)
    M = np.column_stack([np.sin(2 * math.pi * f * t[sl]), np.cos(2 * math.pi * f * t[sl])])
    a, c = np.linalg.lstsq(M, y[sl], rcond=None)[0]
    h = complex(a, c)
    expected = b.dfreqresp([f])[0]
    assert abs(h / expected) == pytest.approx(1.0, abs=2e-3)
    assert abs(np.angle(h / expected, deg=True)) < 0.5


def test_position_compensators_match_the_paper_form(nominal):
    lp = nominal.linear()
    K1, K2 = lm.flow_gains(lp)
    num, den = comp.G_xc1(lp)
    np.testing.assert_allclose(num, [2 * lp.zeta_v * lp.A1 / lp.omega_v / (lp.K_axv * K1), lp.A1 / (lp.K_axv * K1), 0.0])
    num, den = comp.G_xc2(lp)
    np.testing.assert_allclose(num, [2 * lp.zeta_v * lp.A2 / lp.omega_v / (lp.K_axv * K2), lp.A2 / (lp.K_axv * K2), 0.0])
    # G_xc3 is, to s^2, the ratio G3x/G3v: check the full ratio's Taylor coefficients at s = 0
    num, _ = comp.G_xc3(lp)
    s = 1e-3j
    ratio = np.polyval(lm.G3x_poly(lp), s) / (np.polyval(lm.G3v(lp).num, s) / np.polyval(lm.G3v(lp).den, s))
    assert abs(np.polyval(num, s) / ratio - 1) < 1e-4


@pytest.mark.parametrize("name", comp.COMPENSATORS)
def test_ideal_compensators_cancel_their_disturbance_path(nominal, name):
    # before truncation the compensator is the exact ratio; the truncated one must agree at low frequency
    lp = nominal.linear()
    num, den = comp.compensator_tf(name, lp)
    f = np.array([0.05, 0.2])
    s = 2j * math.pi * f
    g = np.polyval(num, s) / np.polyval(den, s)
    H = lambda tf: np.polyval(tf.num, s) / np.polyval(tf.den, s)  # noqa: E731
    exact = {
        "G_xc1": H(lm.G1x(lp)) / H(lm.G1v(lp)),
        # as printed (eqs. 36, 49): the whole G1p / G2p path, with its A1 A2 s term
        "G_pc1": H(lm.G1p(lp)) / H(lm.G1v(lp)),
        "G_xc2": H(lm.G2x(lp)) / H(lm.G2v(lp)),
        "G_pc2": H(lm.G2p(lp)) / H(lm.G2v(lp)),
        "G_xc3": H(lm.G3x(lp)) / H(lm.G3v(lp)),
        "G_ff1": 1 / H(lm.P1_over_Ug(lp)),
        "G_ff2": 1 / H(lm.P2_over_Ug(lp)),
        "G_ff3": 1 / H(lm.F_over_Ug(lp)),
    }[name]
    np.testing.assert_allclose(np.abs(g / exact), 1.0, atol=0.02)


@pytest.mark.parametrize("name, K_index", [("G_pc1_leakage", 0), ("G_pc2_leakage", 1)])
def test_our_leakage_pressure_compensators_keep_only_the_leakage_path(nominal, name, K_index):
    """vlpl+ / fl+ (ours): C_ce Z / G_iv, the printed G_ip without its A1 A2 s term."""
    lp = nominal.linear()
    num, den = getattr(comp, name)(lp)
    s = 2j * math.pi * np.array([0.05, 0.2])
    Gv = (lm.G1v if K_index == 0 else lm.G2v)(lp)
    exact = lp.C_ce * np.polyval(lm.Z_poly(lp), s) / (np.polyval(Gv.num, s) / np.polyval(Gv.den, s))
    np.testing.assert_allclose(np.abs(np.polyval(num, s) / np.polyval(den, s) / exact), 1.0, atol=0.02)


def test_printed_pressure_compensator_eq38_truncated(nominal):
    """G_pc1 = trunc2[(m C_ce s^2 + (B_p C_ce + A1 A2) s + K C_ce) v(s)] / (K_axv K1 Z): eq. 38's numerator, cut at s^2."""
    lp = nominal.linear()
    K1, K2 = lm.flow_gains(lp)
    w, z = lp.omega_v, lp.zeta_v
    m, B, K, C = lp.m_t, lp.B_p, lp.K, lp.C_ce
    a = lp.A1 * lp.A2
    expected = [m * C + (B * C + a) * 2 * z / w + K * C / w**2, B * C + a + 2 * z * K * C / w, K * C]
    num, den = comp.G_pc1(lp)
    np.testing.assert_allclose(num, expected, rtol=1e-12)
    np.testing.assert_allclose(den, lp.K_axv * K1 * np.array([m, B, K]), rtol=1e-12)
    num2, den2 = comp.G_pc2(lp)  # eq. 51 with eq. 49's K2 (printed with K1's G1v)
    np.testing.assert_allclose(num2, expected, rtol=1e-12)
    np.testing.assert_allclose(den2, lp.K_axv * K2 * np.array([m, B, K]), rtol=1e-12)


def test_vl_uses_the_printed_areas_and_combined_forms_leave_the_pump_share(nominal):
    """Eqs. 40 and 52 with A_p1 = A1, A_p2 = A2 and eq. 38's G_pc in vl; with G_xc3 beside them (vlpl, fl, ours) the
    compound-drive cut: the valves supply only what the pump does not move, G_pc keeps the leakage path."""
    lp = nominal.linear()
    a_p = comp.pump_share_area(lp)
    assert lp.A2 < a_p < lp.A1
    K1, K2 = lm.flow_gains(lp)
    vl = make_controller("vl", nominal, DT)
    assert vl.pump_area == 0.0
    np.testing.assert_allclose(vl.comps["G_xc1"].num_g, [2 * lp.zeta_v * lp.A1 / lp.omega_v / (lp.K_axv * K1),
                                                         lp.A1 / (lp.K_axv * K1), 0.0])
    np.testing.assert_allclose(vl.comps["G_xc2"].num_g, [2 * lp.zeta_v * lp.A2 / lp.omega_v / (lp.K_axv * K2),
                                                         lp.A2 / (lp.K_axv * K2), 0.0])
    np.testing.assert_allclose(vl.comps["G_pc1"].num_g, comp.G_pc1(lp)[0])
    for name in ("vlpl", "fl", "vlpl+", "fl+"):
        c = make_controller(name, nominal, DT)
        assert c.pump_area == pytest.approx(a_p), name
        np.testing.assert_allclose(c.comps["G_xc1"].num_g[-2], (lp.A1 - a_p) / (lp.K_axv * K1))
        np.testing.assert_allclose(c.comps["G_xc2"].num_g[-2], (lp.A2 - a_p) / (lp.K_axv * K2))
        np.testing.assert_allclose(c.comps["G_pc1"].num_g, comp.G_pc1_leakage(lp)[0])
        np.testing.assert_allclose(c.comps["G_pc2"].num_g, comp.G_pc2_leakage(lp)[0])


def _settle(c, F=1000.0, n=2000, x_L=0.0):
    mm = Measurements(t_s=0.0, force_ref_N=F, p1_Pa=5e5, p2_Pa=5e5, ptank_Pa=5e5, x_L_m=x_L, motor_speed_rad_s=0.0)
    for _ in range(n):
        c.update(mm)
    return c


def test_pt_is_eq67_alone_without_a_load_torque_term(nominal):
    """pt's drive feedforward is G_ff3 F_ref and nothing else: eq. 67 has no load-torque term."""
    lp = nominal.linear()
    c = _settle(make_controller("pt", nominal, DT))
    num, den = comp.G_ff3(lp)
    assert "G_ff3_torque" not in c.last
    assert c.last["ff_drive_V"] == pytest.approx(num[-1] / den[-1] * 1000.0, rel=1e-9)


def test_fl_plus_adds_the_pump_load_torque_to_eq67(nominal):
    """fl+ (ours): drive feedforward = G_ff3 F_ref + D_p (p1_ref - p2_ref) / (K_V K_t) at steady state."""
    lp = nominal.linear()
    c = _settle(make_controller("fl+", nominal, DT))
    dp = c.last["p1_ref_Pa"] - c.last["p2_ref_Pa"]
    assert c.last["G_ff3_torque"] == pytest.approx(lp.D_p * dp / (lp.K_V * lp.K_t), rel=1e-6)
    num, den = comp.G_ff3(lp)
    assert c.last["G_ff3"] == pytest.approx(c.last["G_ff3_torque"] + num[-1] / den[-1] * 1000.0, rel=1e-6)


def test_fl_is_pt_plus_load_compensation_without_the_valve_tracking_terms():
    """F+L on the paper's rig: G_ff3 + vl + pl; G_ff1 / G_ff2 (which the drain-only rig could not use) only in fl+."""
    from dut_adapters.reference.control import FEATURES

    assert set(FEATURES["fl"]) == {"G_ff3", "G_xc1", "G_pc1", "G_xc2", "G_pc2", "G_xc3"}
    assert set(FEATURES["fl+"]) == set(FEATURES["fl"]) | {"G_ff1", "G_ff2"}


def test_valve_feedforward_gain_switches_with_the_spool_direction(nominal):
    """Eqs. 26-27: a draining feedforward is divided by the drain-side gain K_d sqrt(p - p_0), a supplying one by K_d sqrt(p_s - p)."""
    lp = nominal.linear()
    c = make_controller("vl", nominal, DT)
    K_sup = lm.flow_gains(lp)
    K_dr = lm.flow_gains(lp.with_(valve1_supplying=False, valve2_supplying=False))
    assert K_dr[0] == pytest.approx(lp.K_d * math.sqrt(lp.p1 - lp.p_0))
    assert K_dr[1] == pytest.approx(lp.K_d * math.sqrt(lp.p2 - lp.p_0))
    assert c._direction_scale(+0.3, 0) == 1.0 and c._direction_scale(+0.3, 1) == 1.0
    assert c._direction_scale(-0.3, 0) == pytest.approx(K_sup[0] / K_dr[0])
    assert c._direction_scale(-0.3, 1) == pytest.approx(K_sup[1] / K_dr[1])
    # in a run: valve 1's feedforward while the loading piston moves (one sign of it drains)
    seen = set()
    for k in range(1000):
        x = 0.008 * math.sin(2 * math.pi * k * DT)
        c.update(Measurements(k * DT, 0.0, 5e5, 5e5, 5e5, x, 0.0))
        ff = c.last["G_xc1"] - c.last["G_pc1"]
        if abs(ff) > 1e-6:
            scale = 1.0 if ff > 0 else K_sup[0] / K_dr[0]
            assert c.last["ff_valve1_V"] == pytest.approx(ff * scale, rel=1e-9)
            seen.add(ff > 0)
    assert seen == {True, False}


def test_compensators_are_zero_for_constant_zero_inputs(blocks):
    for b in blocks.values():
        b.reset()
        assert all(b.update(0.0) == 0.0 for _ in range(100))


def test_load_compensation_is_zero_without_disturbance(nominal):
    zero = Measurements(t_s=0.0, force_ref_N=0.0, p1_Pa=0.0, p2_Pa=0.0, ptank_Pa=0.0, x_L_m=0.0, motor_speed_rad_s=0.0)
    for name in ("vl", "pl", "vlpl"):
        c = make_controller(name, nominal, DT)
        for _ in range(50):
            c.update(zero)
        for f in c.features:
            assert c.last[f] == 0.0


def test_sign_error_flips_one_compensator(nominal):
    good = make_controller("pl", nominal, DT)
    bad = make_controller("pl", nominal, DT, sign_error="G_xc3")
    for k in range(30):
        mm = Measurements(t_s=k * DT, force_ref_N=0.0, p1_Pa=5e5, p2_Pa=5e5, ptank_Pa=5e5,
                          x_L_m=0.008 * math.sin(2 * math.pi * k * DT), motor_speed_rad_s=0.0)
        good.update(mm)
        bad.update(mm)
        assert bad.last["G_xc3"] == pytest.approx(-good.last["G_xc3"])
    assert any(good.last["G_xc3"] != 0.0 for _ in [0])


def test_steady_start_removes_offset_transient(nominal):
    # the loading cylinder resting away from zero must not kick the position compensators
    c = make_controller("vlpl", nominal, DT)
    mm = Measurements(t_s=0.0, force_ref_N=0.0, p1_Pa=5e5, p2_Pa=5e5, ptank_Pa=5e5, x_L_m=0.01, motor_speed_rad_s=0.0)
    c.update(mm)
    lp = nominal.linear()
    for name in ("G_xc1", "G_xc2", "G_xc3"):
        num, den = comp.compensator_tf(name, lp)
        assert c.last[name] == pytest.approx(num[-1] / den[-1] * 0.01, abs=1e-9)


def test_paper_forms_hold_only_the_paper_compensators_and_ours_add_the_observer():
    """pl / vlpl / fl are the paper's forms: no observer, no flow scheduling; pl+ / vlpl+ / fl+ add them."""
    from dut_adapters.reference.control import CONTROLLERS, OUR_CONTROLLERS, PAPER_CONTROLLERS, make_controller
    from dut_adapters.reference.nominal import load_nominal_params

    nom = load_nominal_params()
    assert PAPER_CONTROLLERS == ("pid", "pt", "vl", "pl", "vlpl", "fl")
    assert set(OUR_CONTROLLERS) == {"pl+", "vlpl+", "fl+"} and CONTROLLERS == PAPER_CONTROLLERS + OUR_CONTROLLERS
    for name in PAPER_CONTROLLERS:
        ctl = make_controller(name, nom, 1e-3)
        assert ctl.observer is None and not ctl._flow_schedule and ctl.additions == ()
    for name in OUR_CONTROLLERS:
        ctl = make_controller(name, nom, 1e-3)
        base = make_controller(name[:-1], nom, 1e-3)
        # the same compensators as the paper form (fl+ also has the valve loops' G_ff1, G_ff2)
        assert set(ctl.features) == set(base.features) | ({"G_ff1", "G_ff2"} if name == "fl+" else set())
        assert ctl.observer is not None
        assert ctl._flow_schedule == (name != "pl+")


def _shaft_run(ctl, torque_Nm, n=600, dt=1e-3, J=1.6e-4, B=3e-4, dp=0.0, D_p=4.7e-7):
    """A shaft under an unknown constant torque, closed through ``ctl`` (x_L at rest, F_ref = F: only the observer acts)."""
    from dut_adapters.reference.control import Measurements

    w, out = 0.0, []
    lp = ctl.linear_params
    for k in range(n):
        p1, p2 = 5e5 + dp, 5e5
        F = lp.A1 * p1 - lp.A2 * p2
        cmd = ctl.update(Measurements(k * dt, F, p1, p2, 5e5, 0.0, w))
        torque = lp.K_V * lp.K_t * cmd.drive_V - D_p * dp - torque_Nm - B * w
        w += dt * torque / J
        out.append(ctl.last.get("shaft_disturbance_Nm", 0.0))
    return np.array(out), w


def test_shaft_observer_estimates_an_unknown_torque_without_its_value():
    """The observer finds a constant unknown shaft torque (here 0.2 N m, a Coulomb level no one told it) and cancels it."""
    from dut_adapters.reference.control import make_controller
    from dut_adapters.reference.nominal import load_nominal_params

    nom = load_nominal_params(overrides={"control.dob_hz": 20.0})
    ctl = make_controller("pl+", nom, 1e-3)
    lp = ctl.linear_params
    est, w = _shaft_run(ctl, 0.2, J=lp.J + lp.K_c * lp.K_t / lp.K_II, B=lp.B_m, D_p=lp.D_p)
    assert est[-1] == pytest.approx(0.2, rel=0.02)
    assert ctl.last["shaft_observer"] == pytest.approx(est[-1] / (lp.K_V * lp.K_t), rel=1e-9)
    # with the nominal shaft 30 % off (J, B) the estimate still converges: it lumps the error in
    est, w_end = _shaft_run(make_controller("pl+", nom, 1e-3), 0.2, J=1.3 * (lp.J + lp.K_c * lp.K_t / lp.K_II),
                            B=0.7 * lp.B_m, D_p=lp.D_p)
    assert est[-1] == pytest.approx(0.2, rel=0.02)
    # and it is bounded
    lim = make_controller("pl+", nom.with_overrides({"control.dob_limit_Nm": 0.1}), 1e-3)
    est, _ = _shaft_run(lim, 0.5, J=lp.J + lp.K_c * lp.K_t / lp.K_II, B=lp.B_m, D_p=lp.D_p, n=200)
    assert np.max(np.abs(est)) <= 0.1 + 1e-12


def test_valve_flow_schedule_scales_the_feedforward_by_the_orifice_gain():
    """vlpl+ / fl+ (ours): ff * K(op)/K(p), supply side for ff > 0, drain side for ff < 0, dp floored."""
    import math as _m

    from dut_adapters.reference.control import make_controller
    from dut_adapters.reference.nominal import load_nominal_params

    ctl = make_controller("vlpl+", load_nominal_params(overrides={"control.valve_flow_dp_floor_Pa": 1e5}), 1e-3)
    K_op = ctl._K_op[0]
    K_d, p_s = ctl._K_d, ctl._p_s
    assert ctl._flow_scale(+1.0, 2e6, K_op) == pytest.approx(K_op / (K_d * _m.sqrt(p_s - 2e6)))
    assert ctl._flow_scale(-1.0, 2e6, K_op) == pytest.approx(K_op / (K_d * _m.sqrt(2e6)))
    assert ctl._flow_scale(-1.0, 1e3, K_op) == pytest.approx(K_op / (K_d * _m.sqrt(1e5)))
    capped = make_controller("vlpl+", load_nominal_params(), 1e-3)  # default floor 3.3 MPa: scale <= 1.5
    assert capped._flow_scale(-1.0, 5e5, K_op) == pytest.approx(K_op / (K_d * _m.sqrt(3.3e6)))
    assert capped._flow_scale(-1.0, 5e5, K_op) < 1.51


def test_pressure_refs_switch_at_equal_low_keep_both_refs_near_or_above_p_low():
    """With F_switch = (A1 - A2) p_low, F_ref = 0 needs p1 ~ p_low and p2 = A1 p1 / A2; the force is kept exactly."""
    from dut_adapters.reference.control.controllers import pressure_refs

    A1, A2, pl, band = 4.909e-4, 3.369e-4, 5e5, 100.0
    F0 = (A1 - A2) * pl
    for F in (-2000.0, -100.0, 0.0, 40.0, F0, 150.0, 2000.0):
        p1, p2, w = pressure_refs(F, A1, A2, pl, band, F0)
        assert A1 * p1 - A2 * p2 == pytest.approx(F, abs=1e-9)
        assert min(p1, p2) >= pl - 0.08 * band / A2
    p1, p2, _ = pressure_refs(F0, A1, A2, pl, band, F0)
    assert p1 == pytest.approx(pl) and p2 == pytest.approx(pl)


def test_the_compensator_filter_cutoff_is_inside_the_position_sensor_noise_bound(nominal):
    """docs/controllers.md: at control.comp_filter_hz the twice-differentiated position noise (10 um, 1 kHz) stays
    below half the acceleration of the paper's smallest disturbance (8 mm at 1 Hz); noise alone allows about
    20 Hz, and at 40 Hz the noise would exceed that acceleration."""
    sigma = 1.0 / nominal["sensors.position_gain_mV_per_m"]  # the sensor's 1 mV noise, in metres
    accel = 0.008 * (2 * math.pi * 1.0) ** 2
    rng = np.random.default_rng(0)
    noise = rng.normal(0.0, sigma, 60000)

    def ratio(f_c):
        b = FilteredLTI([1.0, 0.0, 0.0], [1.0], DT, f_c)
        y = np.array([b.update(v) for v in noise])[1000:]
        return y.std() / accel

    f_c = nominal["control.comp_filter_hz"]
    assert ratio(f_c) <= 0.5
    assert ratio(20.0) <= 0.5 < 1.0 < ratio(40.0)


def test_the_compensator_filter_cutoff_keeps_pl_off_the_soft_oil_plants_force_path_mode(nominal):
    """docs/controllers.md: with the softest oil of the plant band (0.8 GPa) a feedforward from x_L excites the
    ~25 Hz force-path mode unless the filter attenuates it; at the nominal cutoff pl stays within the fuzz
    allowance of PID on that plant, at twice the cutoff it does not."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import calibrate
    from hil.campaign import load_campaign_data
    from hil_shared.conditions import Condition, Profile

    limits = load_campaign_data().fuzz
    condition = Condition(id="soft-oil", force=Profile("sine", {"amplitude": 343.0, "frequency_Hz": 1.971}),
                          disturbance=Profile("sine", {"amplitude": 0.01175, "frequency_Hz": 1.087}),
                          duration_s=2.5, settle_s=1.0, ramp_s=0.5, description="soft oil", seed=102)
    soft_oil = {"fluid.beta_e": 0.8e9}
    f_c = nominal["control.comp_filter_hz"]
    pid = calibrate.run_cell(condition, "pid", soft_oil)
    at_cutoff = calibrate.run_cell(condition, "pl", soft_oil, {"control.comp_filter_hz": f_c})
    at_twice = calibrate.run_cell(condition, "pl", soft_oil, {"control.comp_filter_hz": 2 * f_c})
    assert at_cutoff["max_N"] <= limits.worst_allowed_N(pid["max_N"])
    assert at_cutoff["mean_N"] <= limits.worst_allowed_N(pid["mean_N"])
    assert at_twice["max_N"] > limits.worst_allowed_N(pid["max_N"])
