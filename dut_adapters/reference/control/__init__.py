"""Reference PCDS force controllers (pure, process-free): the PID baseline and the paper's compensators.

``make_controller(name, nominal, period_s)`` with ``name`` in :data:`CONTROLLERS`
returns a :class:`Controller`; the DUT process shell calls ``update`` once per
control period with calibrated, filtered :class:`Measurements`.

A deliberate error for campaigns that must show their thresholds can fail:
``make_controller("pl", nominal, dt, sign_error="G_xc3")`` flips that
compensator's sign; ``comp_gain={"G_xc3": 0.5}`` scales one.
"""

from __future__ import annotations

from typing import Iterable, Mapping

from hil_shared.errors import ConfigError

from .base import Commands, Controller, Measurements, saturate
from .controllers import ADDITIONS, FEATURES, PcdsController

#: the paper's forms, then ours (the paper's compensators plus our additions, docs/controllers.md)
PAPER_CONTROLLERS = ("pid", "pt", "vl", "pl", "vlpl", "fl")
OUR_CONTROLLERS = tuple(ADDITIONS)
CONTROLLERS = PAPER_CONTROLLERS + OUR_CONTROLLERS

__all__ = ["CONTROLLERS", "OUR_CONTROLLERS", "PAPER_CONTROLLERS", "Commands", "Controller", "Measurements",
           "make_controller", "saturate"]


def make_controller(name: str, nominal: "NominalParams", period_s: float, *,  # noqa: F821
                    sign_error: str | Iterable[str] | None = None,
                    comp_gain: Mapping[str, float] | None = None) -> Controller:
    """Build the named reference controller from the DUT's nominal parameters.

    Raises :class:`~hil_shared.errors.ConfigError` for an unknown name, a
    non-positive period, or a ``sign_error``/``comp_gain`` entry naming a
    compensator the controller does not have.
    """
    if name not in CONTROLLERS:
        raise ConfigError(f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}")
    return PcdsController(nominal, period_s, FEATURES[name], sign_error=sign_error,
                          comp_gain=comp_gain, name=name, additions=ADDITIONS.get(name, ()))
