"""The reference firmware's options, declared once (:mod:`hil_shared.settings`).

``hil run --controller pid --nominal FILE --nominal-set KEY=VALUE`` takes the same
declarations (the harness adds these flags from this class).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

from hil_shared import settings
from hil_shared.settings import setting

from .control import CONTROLLERS

D = ("dut",)


@dataclass(frozen=True)
class ReferenceOptions:
    """Which reference control law runs, with which nominal parameters, and deliberate errors."""

    controller: str = setting("pid", "reference control law (the paper's, and our own additions)", type=str,
                              choices=CONTROLLERS, scopes=D, metavar="NAME")
    nominal: str | None = setting(None, "nominal parameter TOML (default: the bundled one)", kind="path", scopes=D)
    nominal_set: Mapping[str, Any] = setting({}, "override one nominal parameter (repeatable)", kind="assign",
                                             scopes=D)
    filter_cutoff_hz: float = setting(150.0, "pressure low-pass (2nd-order Butterworth) cutoff", unit="Hz",
                                      min=1.0, max=1e5, scopes=D)
    sign_error: tuple = setting((), "flip the sign of this compensator (a deliberate error, repeatable)",
                                kind="list", metavar="COMPENSATOR", scopes=D)
    comp_gain: Mapping[str, Any] = setting({}, "scale this compensator by GAIN (a deliberate error, repeatable)",
                                           kind="assign", metavar="COMPENSATOR=GAIN", scopes=D)

    def __post_init__(self) -> None:
        settings.check(self, "reference DUT options")
