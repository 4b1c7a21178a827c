"""Reference PCDS force controllers (pure, process-free): the PID baseline and the paper's compensators.

``make_controller(name, nominal, period_s)`` with ``name`` in :data:`CONTROLLERS`
returns a :class:`Controller`; the DUT process shell calls ``update`` once per
control period with calibrated, filtered :class:`Measurements`.  The names are those
registered in :mod:`.registry` (one module per family of laws in :mod:`.laws`).

A deliberate error for campaigns that must show their thresholds can fail:
``make_controller("pl", nominal, dt, sign_error="G_xc3")`` flips that
compensator's sign; ``comp_gain={"G_xc3": 0.5}`` scales one.
"""

from __future__ import annotations

from typing import Iterable, Mapping

from .base import Commands, Controller, Measurements, saturate
from .controllers import PcdsController
from .registry import ControlLaw, control_laws, controller_names, get_law, register

#: the paper's forms, then ours (the paper's compensators plus our additions, docs/controllers.md)
PAPER_CONTROLLERS = controller_names(paper_form=True)
OUR_CONTROLLERS = controller_names(paper_form=False)
CONTROLLERS = PAPER_CONTROLLERS + OUR_CONTROLLERS
#: controller -> the paper's compensators it uses
FEATURES: dict[str, tuple[str, ...]] = {law.name: law.features for law in control_laws()}

__all__ = ["CONTROLLERS", "FEATURES", "OUR_CONTROLLERS", "PAPER_CONTROLLERS", "Commands", "ControlLaw", "Controller",
           "Measurements", "control_laws", "controller_names", "get_law", "make_controller", "register", "saturate"]


def make_controller(name: str, nominal: "NominalParams", period_s: float, *,  # noqa: F821
                    sign_error: str | Iterable[str] | None = None,
                    comp_gain: Mapping[str, float] | None = None) -> Controller:
    """Build the named reference controller from the DUT's nominal parameters.

    Raises :class:`~hil_shared.errors.ConfigError` for an unknown name, a
    non-positive period, or a ``sign_error``/``comp_gain`` entry naming a
    compensator the controller does not have.
    """
    law = get_law(name)
    if law.factory is not None:
        return law.factory(nominal, period_s, law, sign_error=sign_error, comp_gain=comp_gain)
    return PcdsController(nominal, period_s, law.features, sign_error=sign_error,
                          comp_gain=comp_gain, name=name, additions=law.additions)
