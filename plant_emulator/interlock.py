"""The rig's safety interlock, emulated: what a test rig's safety PLC trips on, checked every step.

A real PCDS rig cuts the drive and closes the valves when a chamber is over-pressured,
a chamber is drawn below a floor, the piston nears an end stop, or the drive is held at
its limit too long by a loop that has lost control.  The emulator does the same
(``interlock`` setting, on by default): :meth:`Interlock.check_state` after every
sample and :meth:`Interlock.check_drive` for every applied command raise
:class:`~plant_emulator.loop.records.Stop` with code ``rig_trip`` and a text that says
what tripped, the value, the limit and the simulated time; the loop then makes its
safe stop (drive 0 V, valves closed) and the run ends ``fail`` with reason
``rig_trip`` (:mod:`hil.verdict`).

The limits come from the rig's data, the plant file (``[interlock]`` and the cylinder):

* over-pressure: ``p1`` or ``p2`` above ``cylinder.p_relief + interlock.relief_margin_Pa``;
* pressure floor: ``p1`` or ``p2`` below ``interlock.p_floor_abs_Pa`` (absolute);
* end stops: ``|x_p|`` beyond ``cylinder.stroke / 2 - interlock.endstop_margin_m``;
* drive saturation: ``|u_drive| >= 10 V`` for longer than ``interlock.drive_saturation_s``.
"""

from __future__ import annotations

from hil_shared.protocol import command_limit_V
from plant_emulator.loop.records import Stop

#: the drive command's full scale (eq. 5: +-10 V = +-i_max; the DBC's CommandLimit)
DRIVE_LIMIT_V = command_limit_V()
TRIP = "rig_trip"


class Interlock:
    """The trip limits of one plant and the drive-saturation timer."""

    def __init__(self, params, period_s: float) -> None:
        v = params.values
        self.period_s = period_s
        self.p_max_Pa = v["cylinder.p_relief"] + v["interlock.relief_margin_Pa"]  # gauge, as the model's pressures
        self.p_min_Pa = v["interlock.p_floor_abs_Pa"] - v["fluid.p_atm"]
        self.p_floor_abs_Pa = v["interlock.p_floor_abs_Pa"]
        self.p_atm_Pa = v["fluid.p_atm"]
        self.x_max_m = v["cylinder.stroke"] / 2.0 - v["interlock.endstop_margin_m"]
        self.saturation_steps = max(1, int(round(v["interlock.drive_saturation_s"] / period_s)))
        self.saturated_since: int | None = None

    def limits(self) -> dict:
        """The trip limits as recorded in the run's events (SI units; pressures gauge unless named abs)."""
        return {"p_max_Pa": self.p_max_Pa, "p_floor_abs_Pa": self.p_floor_abs_Pa, "x_max_m": self.x_max_m,
                "drive_saturation_s": self.saturation_steps * self.period_s}

    def check_state(self, step: int, p1_Pa: float, p2_Pa: float, x_p_m: float) -> None:
        """Pressures and piston position at the start of ``step`` (raise Stop ``rig_trip`` past a limit)."""
        t = step * self.period_s
        for name, p in (("p1", p1_Pa), ("p2", p2_Pa)):
            if p > self.p_max_Pa:
                raise Stop(TRIP, f"over-pressure: {name} = {p / 1e6:.2f} MPa > {self.p_max_Pa / 1e6:.2f} MPa "
                                 f"(relief setting + margin) at t = {t:.3f} s")
            if p < self.p_min_Pa:
                raise Stop(TRIP, f"pressure floor: {name} = {(p + self.p_atm_Pa) / 1e3:.1f} kPa abs < "
                                 f"{self.p_floor_abs_Pa / 1e3:.1f} kPa abs at t = {t:.3f} s")
        if abs(x_p_m) > self.x_max_m:
            raise Stop(TRIP, f"end stop: piston at {x_p_m * 1e3:+.1f} mm, beyond +-{self.x_max_m * 1e3:.1f} mm "
                             f"at t = {t:.3f} s")

    def check_drive(self, step: int, drive_V: float) -> None:
        """The drive command applied over ``step`` (raise Stop ``rig_trip`` when held at its limit too long)."""
        if abs(drive_V) < DRIVE_LIMIT_V:
            self.saturated_since = None
            return
        if self.saturated_since is None:
            self.saturated_since = step
        held = step - self.saturated_since + 1
        if held > self.saturation_steps:
            raise Stop(TRIP, f"drive saturated: {drive_V:+.2f} V at its +-{DRIVE_LIMIT_V:g} V limit for "
                             f"{held * self.period_s:.3f} s > {self.saturation_steps * self.period_s:g} s "
                             f"(since t = {self.saturated_since * self.period_s:.3f} s) at t = "
                             f"{(step + 1) * self.period_s:.3f} s")
