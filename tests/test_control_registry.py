"""The controller registry: every law registers itself once, and everything that lists controllers reads it."""

from __future__ import annotations

import pytest

from dut_adapters.reference.control import (CONTROLLERS, FEATURES, OUR_CONTROLLERS, PAPER_CONTROLLERS, Commands,
                                            ControlLaw, Controller, control_laws, get_law, make_controller, register)
from dut_adapters.reference.control import registry
from dut_adapters.reference.nominal import load_nominal_params
from dut_adapters.reference.options import ReferenceOptions
from hil_shared import settings
from hil_shared.errors import ConfigError


def test_the_registry_holds_the_paper_forms_first_then_ours_extending_them():
    assert PAPER_CONTROLLERS == ("pid", "pt", "vl", "pl", "vlpl", "fl")
    assert OUR_CONTROLLERS == ("pl+", "vlpl+", "fl+")
    assert CONTROLLERS == tuple(law.name for law in control_laws())
    for name in OUR_CONTROLLERS:
        law = get_law(name)
        # ours keep every compensator of the paper form they extend; fl+ adds the valve loops' G_ff1, G_ff2
        # (its valve_tracking addition: the paper's rig could not use them)
        extra = ("G_ff1", "G_ff2") if "valve_tracking" in law.additions else ()
        assert law.extends == name[:-1] and law.features == extra + get_law(law.extends).features and law.additions
    assert FEATURES["vlpl"] == ("G_xc1", "G_pc1", "G_xc2", "G_pc2", "G_xc3") and FEATURES["pid"] == ()


def test_the_firmware_option_offers_every_registered_controller():
    key = next(s for s in settings.settings_of(ReferenceOptions) if s.name == "controller")
    assert tuple(key.key.choices) == CONTROLLERS


class _Hold(Controller):
    """A law of its own (not a PcdsController): holds fixed command voltages."""

    def __init__(self, volts: float) -> None:
        self.volts = volts

    def reset(self) -> None:
        pass

    def update(self, m):  # noqa: ARG002
        return Commands(self.volts, -self.volts, 0.0)


def test_a_new_law_registers_itself_and_make_controller_builds_it_through_its_factory():
    law = ControlLaw("hold-test", "holds 1 V (test)", paper_form=False,
                     factory=lambda nominal, period_s, law, **kw: _Hold(1.0))
    register(law)
    try:
        assert "hold-test" in [x.name for x in control_laws()]
        assert control_laws()[-1] is law  # ours come after the paper's forms
        ctl = make_controller("hold-test", load_nominal_params(), 1e-3)
        assert isinstance(ctl, _Hold) and ctl.update(None) == Commands(1.0, -1.0, 0.0)
        register(law)  # the same declaration again is harmless (a module imported twice)
        with pytest.raises(ConfigError, match="registered twice"):
            register(ControlLaw("hold-test", "another", paper_form=False))
    finally:
        registry._LAWS.pop("hold-test", None)


def test_a_law_that_extends_an_unknown_form_and_an_unknown_name_are_refused():
    with pytest.raises(ConfigError, match="extends 'nope'"):
        register(ControlLaw("nope+", "x", paper_form=False, extends="nope"))
    with pytest.raises(ConfigError, match="unknown controller 'lqr'; expected one of pid, pt"):
        get_law("lqr")
