"""The firmware does not know the plant exactly: the DUT's nominal file against the plant's file.

Every nominal key is classified here: either it estimates a physically uncertain
plant parameter (then it must not be a copy of the plant's value, and the plant
must carry an uncertainty band for it), or it is something the team knows as
exactly as the plant defines it (a drawing dimension, a set point, the drive's
configuration, a calibrated sensor gain), with the reason.  A new nominal key
fails the classification test until it is put in one of the two lists.
"""

from __future__ import annotations

import math

import pytest

from dut_adapters.reference.nominal import KEYS, load_nominal_params
from plant_emulator.model.params import load_plant_params


def _kd(p):
    return p["valve.Cd"] * p["valve.W"] * math.sqrt(2.0 / p["fluid.rho"])


#: nominal key -> (the plant's value of the same quantity, the plant keys it comes from)
UNCERTAIN = {
    "cylinder.C_ce": (lambda p: p["cylinder.C_im"], ("cylinder.C_im",)),
    "fluid.beta_e": (lambda p: p["fluid.beta_e"], ("fluid.beta_e",)),
    "load.m_t": (lambda p: p["mass.m_t"], ("mass.m_t",)),
    "load.B_p": (lambda p: p["mass.B_p"], ("mass.B_p",)),
    "load.K": (lambda p: p["mass.K"], ("mass.K",)),
    "pump.D_p": (lambda p: p["pump.D_p"], ("pump.D_p",)),
    "pump.C_ip": (lambda p: p["pump.K_ip"], ("pump.K_ip",)),
    "valve.omega_v": (lambda p: p["valve.omega"], ("valve.omega",)),
    "valve.zeta_v": (lambda p: p["valve.zeta"], ("valve.zeta",)),
    "valve.K_d": (_kd, ("valve.Cd",)),
    "motor.L": (lambda p: p["motor.L"], ("motor.L",)),
    "motor.R": (lambda p: p["motor.R"], ("motor.R",)),
    "motor.J": (lambda p: p["motor.J"], ("motor.J",)),
    "motor.B_m": (lambda p: p["motor.B"], ("motor.B",)),
    "motor.T_c": (lambda p: p["motor.T_c"], ("motor.T_c",)),
    "motor.K_c": (lambda p: p["motor.Ke"], ("motor.Ke",)),
    "motor.K_t": (lambda p: p["motor.Kt"], ("motor.Kt",)),
    "sensors.pressure_offset_mV": (lambda p: p["sensors.p_offset"], ("sensors.p_offset",)),
    "sensors.position_offset_mV": (lambda p: p["sensors.xL_offset"], ("sensors.xL_offset",)),
}

#: nominal keys the team knows as exactly as the plant defines them, and why
KNOWN = {
    "cylinder.A1": "drawing dimension (geometry is not calibrated)",
    "cylinder.A2": "drawing dimension",
    "cylinder.V1": "estimated from drawings and hose lengths; geometry, no band",
    "cylinder.V2": "estimated from drawings and hose lengths; geometry, no band",
    "valve.K_axv": "rated spool stroke per volt of the valve's datasheet (its flow uncertainty is in K_d)",
    "supply.p_s": "set point of the supply relief valve",
    "supply.p_0": "return to the atmospheric tank",
    "tank.p_tank": "set point of the tank's pressure regulation",
    "motor.K_PI": "drive configuration, set at commissioning",
    "motor.K_II": "drive configuration, set at commissioning",
    "motor.K_f": "unity current feedback of the drive",
    "motor.K_V": "drive configuration of the analog torque input",
    "sensors.pressure_gain_mV_per_Pa": "sensor gain, calibrated against a dead-weight tester",
    "sensors.ptank_gain_mV_per_Pa": "sensor gain, calibrated",
    "sensors.ptank_offset_mV": "tank sensor zero, calibrated at 0 bar",
    "sensors.position_gain_mV_per_m": "sensor gain, calibrated",
}

#: relative difference (of the value, or of its plant band's width if smaller) below which a
#: nominal value counts as a copy of the plant's
COPY_REL = 5e-3


def _controller_keys():
    return {k.name for k in KEYS if k.name.startswith(("control.", "op."))}


def test_every_nominal_key_is_classified():
    physical = {k.name for k in KEYS} - _controller_keys()
    assert set(UNCERTAIN) | set(KNOWN) == physical
    assert not set(UNCERTAIN) & set(KNOWN)


@pytest.mark.parametrize("key", sorted(UNCERTAIN))
def test_no_uncertain_nominal_value_is_a_copy_of_the_plant(key):
    nominal = load_nominal_params()
    plant = load_plant_params()
    truth = UNCERTAIN[key][0](plant)
    ours = nominal[key]
    scale = max(abs(truth), abs(ours))
    # an offset (a sensor zero of 5000 mV) is judged against how far the plant's value may lie
    # from it (its band's width), not against its size: 5000 vs 5003 mV is a datasheet value, not a copy
    bands = [plant.bands[k] for k in UNCERTAIN[key][1] if k in plant.bands]
    if len(bands) == 1:
        scale = min(scale, bands[0].hi - bands[0].lo)
    if scale == 0.0:
        pytest.fail(f"{key}: nominal and plant are both exactly 0")
    assert abs(ours - truth) > COPY_REL * scale, (
        f"nominal {key} = {ours!r} copies the plant's {truth!r}: a firmware team cannot know it that well")


@pytest.mark.parametrize("key", sorted(UNCERTAIN))
def test_every_uncertain_plant_parameter_has_a_band(key):
    plant = load_plant_params()
    for plant_key in UNCERTAIN[key][1]:
        assert plant_key in plant.bands, f"plant parameter {plant_key} (nominal {key}) has no uncertainty band"
        assert plant.bands[plant_key].contains(plant[plant_key])


def test_the_copy_test_catches_a_copy():
    """A nominal set equal to the plant's would fail the copy test (the check is not vacuous)."""
    plant = load_plant_params()
    copied = load_nominal_params(overrides={"motor.J": plant["motor.J"], "load.K": plant["mass.K"]})
    for key in ("motor.J", "load.K"):
        truth = UNCERTAIN[key][0](plant)
        assert abs(copied[key] - truth) <= COPY_REL * abs(truth)


def test_nominal_sources_never_point_at_the_plant_file():
    from hil_shared.config import read_toml_flat

    from dut_adapters.reference.nominal import DEFAULT_PATH

    for key, entry in read_toml_flat(DEFAULT_PATH).items():
        source = entry.get("source", "") if isinstance(entry, dict) else ""
        assert "matches plant" not in source and "default_params" not in source, key
