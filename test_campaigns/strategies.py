"""Hypothesis strategies for fuzz campaigns: plant parameters, conditions, seeds, controllers.

Plant draws are *overrides* of ``plant_emulator/model/default_params.toml`` keys,
while the DUT keeps its nominal parameters (``nominal_params.toml``, which are the
team's datasheet, estimated and identified values, not the plant's): every draw
is a plant the firmware's model does not match.  The bands come from the plant
file itself: every physically uncertain parameter carries ``band = [lo, hi]``
there (uniform, or log-uniform with ``band_log = true``), so the fuzz campaign, the
robustness variants (:mod:`plant_emulator.model.uncertainty`) and the docs use the
same numbers.  They include the shaft friction (``motor.T_c``, ``motor.T_s``,
``motor.w_s``, ``motor.sigma0``), ``motor.J``, ``pump.D_p``, the leakages,
``fluid.beta_e``, the valve bandwidth and damping, the seal friction and the link.
Each key is optional in a draw (``fixed_dictionaries(optional=...)``), so shrinking
removes keys and lands on the smallest set of mismatches that still fails; draws
are made consistent as the robustness variants are (a breakaway friction drawn
below its sliding friction is raised to it, ``motor.Ke`` follows ``motor.Kt``).

Conditions stay inside the paper's envelope: force sine 0 - 2000 N at 0.2 - 2 Hz,
disturbance sine 0 - 12 mm at 0.5 - 2 Hz, both optional.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping

from hypothesis import strategies as st

from dut_adapters.reference.control import control_laws, controller_names
from hil_shared.conditions import Condition, Profile
from plant_emulator.model.params import load_plant_params
from plant_emulator.model.uncertainty import consistent

_PLANT = load_plant_params()

#: key -> (low, high, log-uniform?, unit, why): read from the plant file's bands
PLANT_BANDS: dict[str, tuple[float, float, bool, str, str]] = {
    k: (b.lo, b.hi, b.log, "", _PLANT.sources.get(k, "")) for k, b in _PLANT.bands.items()
}
#: the paper's envelope of conditions
FORCE_AMPLITUDE_N = (0.0, 2000.0)
FORCE_FREQUENCY_HZ = (0.2, 2.0)
DISTURBANCE_AMPLITUDE_M = (0.0, 0.012)
DISTURBANCE_FREQUENCY_HZ = (0.5, 2.0)

#: every registered controller (dut_adapters.reference.control.registry): the paper's forms, then ours
ALL_CONTROLLERS = controller_names()
#: those that add anything to the PID baseline (the paper's compensators or our additions)
COMPENSATED = tuple(law.name for law in control_laws() if law.features or law.additions or law.factory)


def _band(lo: float, hi: float, log: bool) -> st.SearchStrategy[float]:
    if log:
        return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: float(f"{10.0 ** e:.4g}"))
    # 4 significant digits: readable overrides on a re-run command line, still exact round trips
    return st.floats(lo, hi).map(lambda v: min(hi, max(lo, float(f"{v:.4g}"))))


def plant_overrides() -> st.SearchStrategy[dict[str, float]]:
    """A dict of plant parameter overrides, any subset of :data:`PLANT_BANDS`, each inside its band."""
    return st.fixed_dictionaries(
        {}, optional={k: _band(lo, hi, log) for k, (lo, hi, log, _, _) in PLANT_BANDS.items()}).map(lambda d: consistent(d, _PLANT))


def _rounded(lo: float, hi: float, digits: int) -> st.SearchStrategy[float]:
    return st.floats(lo, hi).map(lambda v: min(hi, max(lo, round(v, digits))))


@st.composite
def conditions(draw, duration_s: float = 2.5, settle_s: float = 1.0, ramp_s: float = 0.5,
               cid: str = "fuzz") -> Condition:
    """A :class:`Condition` inside the paper's envelope (force and/or disturbance sine)."""
    force = Profile()
    dist = Profile()
    if draw(st.booleans()):
        force = Profile("sine", {"amplitude": draw(_rounded(*FORCE_AMPLITUDE_N, 1)),
                                 "frequency_Hz": draw(_rounded(*FORCE_FREQUENCY_HZ, 3))})
    if draw(st.booleans()):
        dist = Profile("sine", {"amplitude": draw(_rounded(*DISTURBANCE_AMPLITUDE_M, 5)),
                                "frequency_Hz": draw(_rounded(*DISTURBANCE_FREQUENCY_HZ, 3))})
    return Condition(id=cid, force=force, disturbance=dist, duration_s=duration_s, settle_s=settle_s,
                     ramp_s=ramp_s, description="hypothesis draw inside the paper's envelope")


def seeds() -> st.SearchStrategy[int]:
    """Run seeds (sensor noise); shrink toward 0."""
    return st.integers(0, 2**16 - 1)


def compensated_controllers() -> st.SearchStrategy[str]:
    return st.sampled_from(COMPENSATED)


def any_controller() -> st.SearchStrategy[str]:
    return st.sampled_from(ALL_CONTROLLERS)


@dataclass(frozen=True)
class Draw:
    """One fuzz example: what to re-run it with."""

    plant: Mapping[str, float]
    condition: Condition
    seed: int

    def rerun_command(self, controller: str, conditions_file: str, mode: str = "lockstep") -> str:
        """The ``hil run`` command line that repeats this example's run of ``controller``."""
        parts = ["hil", "run", "--condition", self.condition.id, "--conditions-file", _q(conditions_file),
                 "--controller", controller, "--mode", mode, "--seed", str(self.seed)]
        for k, v in sorted(self.plant.items()):
            parts += ["--plant-set", f"{k}={v!r}"]
        return " ".join(parts)


def _q(text: str) -> str:
    import shlex

    return shlex.quote(text)


def describe(plant: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v:g}" for k, v in sorted(plant.items())) or "default plant"
