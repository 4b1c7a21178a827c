"""The controller interface the DUT process shell codes against.

A controller is pure: no I/O, no clock, no threads.  The shell calibrates and
filters the sensor values, builds a :class:`Measurements` every control period
and sends the :class:`Commands` it gets back.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

from hil_shared.protocol import command_limit_V

#: the command limit of drive and valves [V] (the DBC's CommandLimit: +-10 V)
U_MAX_V = command_limit_V()


@dataclass(frozen=True)
class Measurements:
    """One period's inputs, already in SI units and filtered by the shell."""

    t_s: float
    force_ref_N: float
    p1_Pa: float
    p2_Pa: float
    ptank_Pa: float
    x_L_m: float
    motor_speed_rad_s: float


@dataclass(frozen=True)
class Commands:
    """One period's outputs; each is saturated to +-10 V.

    ``drive_V``: servo-drive command (positive pumps chamber 2 -> chamber 1).
    ``valve1_V`` / ``valve2_V``: bypass valves of chamber 1 / 2 (positive
    supplies the chamber, negative drains it).
    """

    drive_V: float
    valve1_V: float
    valve2_V: float


def saturate(u: float, limit: float = U_MAX_V) -> float:
    """Clip ``u`` to ``[-limit, limit]`` (NaN becomes 0: a safe command)."""
    if u != u:  # NaN
        return 0.0
    return -limit if u < -limit else (limit if u > limit else u)


class Controller(ABC):
    """A discrete-time controller running at a fixed period."""

    period_s: float

    @abstractmethod
    def reset(self) -> None:
        """Return to the initial state (integrators and filters cleared)."""

    @abstractmethod
    def update(self, m: Measurements) -> Commands:
        """Compute the commands for one period from that period's measurements."""
