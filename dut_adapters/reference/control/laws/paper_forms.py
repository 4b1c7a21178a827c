"""The paper's controllers as printed: the PID baseline and its compensated forms (paper sec. IV, Figs. 2, 6-15).

Each adds the paper's compensators (:mod:`..compensators`) to the PID loops of
:class:`..controllers.PcdsController`.
"""

from ..registry import ControlLaw, register

_VL = ("G_xc1", "G_pc1", "G_xc2", "G_pc2")

register(ControlLaw("pid", "PID baseline: a pump loop on the force error, valve loops on the chamber pressures",
                    paper_form=True))
register(ControlLaw("pt", "PID + tracking-error compensation G_ff3 (paper sec. IV-B, eq. 67 as printed: no load-torque term)",
                    paper_form=True, features=("G_ff3",)))
register(ControlLaw("vl", "PID + valve-loop load compensation G_xc1, G_pc1, G_xc2, G_pc2 (paper sec. IV-A-1)",
                    paper_form=True, features=_VL))
register(ControlLaw("pl", "PID + pump-loop load compensation G_xc3 (paper sec. IV-A-2)",
                    paper_form=True, features=("G_xc3",)))
register(ControlLaw("vlpl", "PID + valve- and pump-loop load compensation (vl + pl)",
                    paper_form=True, features=_VL + ("G_xc3",)))
register(ControlLaw("fl", "PID + compound compensation: G_ff3 with vl + pl (paper sec. V-B-3; its rig could not use "
                    "G_ff1, G_ff2)", paper_form=True, features=("G_ff3",) + _VL + ("G_xc3",)))
