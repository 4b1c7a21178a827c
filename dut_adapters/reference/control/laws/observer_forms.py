"""Ours beyond the paper (docs/controllers.md, "Our additions"): a paper form plus a disturbance observer on
the motor + pump shaft (:mod:`..observer`) and, where a valve feedforward exists, the valve flow gain
scheduled with the orifice law at the measured chamber pressure; fl+ also the pump's load torque and the
valve tracking compensators G_ff1, G_ff2.  Tabled beside the paper form they extend, never held to
the paper's numbers."""

from . import paper_forms  # noqa: F401 - the forms these extend register first
from ..registry import ControlLaw, get_law, register


def _extend(base: str, additions: tuple[str, ...], why: str, more: tuple[str, ...] = ()) -> None:
    paper = get_law(base)
    register(ControlLaw(f"{base}+", f"{base} + {why}", paper_form=False, features=more + paper.features,
                        additions=additions, extends=base))


_extend("pl", ("shaft_observer",), "shaft disturbance observer")
_extend("vlpl", ("shaft_observer", "valve_flow_schedule"), "shaft disturbance observer + valve flow scheduling")
# valve_tracking: the valve loops' G_ff1, G_ff2 (eqs. 65-66), which the paper's drain-only rig could not use
_extend("fl", ("shaft_observer", "valve_flow_schedule", "pump_load_torque", "valve_tracking"),
        "shaft disturbance observer + valve flow scheduling + pump load torque + G_ff1, G_ff2", more=("G_ff1", "G_ff2"))
