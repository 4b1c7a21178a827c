"""The reference PCDS force controllers: the PID baseline, the paper's compensated variants, and ours.

Structure (paper Figs. 2, 6, 8, 10, 12, 13-15):

* force measured as ``F = A1 p1 - A2 p2`` (eq. 24) from the shell's filtered pressures;
* pump loop: PID on ``F_ref - F`` -> drive voltage;
* valve loops: PID on each chamber's pressure error -> valve voltage.  The
  high-pressure chamber tracks the pressure that yields ``F_ref`` with the
  other chamber at the low set point ``p_low`` (the tank pressure, 5 bar):
  ``p1_ref = (F_ref + A2 p_low)/A1`` for ``F_ref >= 0``, ``p2_ref = (A1 p_low - F_ref)/A2``
  for ``F_ref < 0``.  The two roles are blended with a smoothstep weight over
  ``|F_ref| < blend_band_N``; the blend keeps ``A1 p1_ref - A2 p2_ref = F_ref`` exactly.
* compensators (feedforward, added before saturation): each named controller's set is
  registered with it (:mod:`.registry`, the modules of :mod:`.laws`): ``pid`` none,
  ``pt`` G_ff3 (eq. 67), ``vl`` G_xc1, G_pc1, G_xc2, G_pc2 (eqs. 38-40, 51-52), ``pl``
  G_xc3 (eq. 63), ``vlpl`` vl + pl, ``fl`` G_ff3 + vl + pl (the paper's rig could not use
  G_ff1, G_ff2).

  The paper's forms are the printed equations; the valve feedforward's flow gain is
  K1 / K2 of eqs. 26-27 at the operating point, switched with the spool direction the
  feedforward asks for.  Our additions are controllers of their own (``additions`` of
  a law, :data:`ADDITION_NAMES`): ``pl+``, ``vlpl+``, ``fl+`` add a disturbance observer
  on the motor + pump shaft (:mod:`.observer`), and where a valve feedforward exists the
  valve flow gain scheduled at the measured chamber pressure; ``fl+`` also has the valve
  tracking compensators G_ff1 / G_ff2 and the pump's load torque in G_ff3.  Where the
  pump's and the valves' load compensation act together (vlpl, fl and ours) the valve
  terms take the compound-drive cut (docs/controllers.md, departures table).
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping

from hil_shared.errors import ConfigError

from . import compensators as comp
from .base import Commands, Controller, Measurements
from .filters import FilteredLTI
from .observer import ShaftDisturbanceObserver
from .pid import PID

#: our additions beyond the paper that a control law can name (:class:`.registry.ControlLaw` ``additions``;
#: docs/controllers.md, "Our additions")
ADDITION_NAMES = ("shaft_observer", "valve_flow_schedule", "pump_load_torque", "valve_tracking")


def smoothstep(x: float) -> float:
    """0 for x <= 0, 1 for x >= 1, C1-smooth in between."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    return x * x * (3.0 - 2.0 * x)


def pressure_refs(F_ref: float, A1: float, A2: float, p_low: float, band_N: float,
                  F_switch_N: float = 0.0) -> tuple[float, float, float]:
    """``(p1_ref, p2_ref, w)``: chamber pressure references and the chamber-1-high weight ``w``.

    The roles blend over ``|F_ref - F_switch_N| < band_N``.  ``F_switch_N = 0`` is the
    original blend (round 1-2); ``F_switch_N = (A1 - A2) p_low`` is the force at which
    both chambers sit at ``p_low``, so neither reference falls below ``p_low`` by more
    than 0.08 ``band_N / A1`` (round 3, ``control.switch_at_equal_low``).
    """
    w = smoothstep(0.5 + (F_ref - F_switch_N) / (2.0 * band_N))
    p1_hi = (F_ref + A2 * p_low) / A1
    p2_hi = (A1 * p_low - F_ref) / A2
    return w * p1_hi + (1.0 - w) * p_low, (1.0 - w) * p2_hi + w * p_low, w


class PcdsController(Controller):
    """PID baseline plus a chosen set of compensators (see the module docstring)."""

    def __init__(self, nominal, period_s: float, features: Iterable[str] = (), *,
                 sign_error: str | Iterable[str] | None = None,
                 comp_gain: Mapping[str, float] | None = None, name: str = "custom",
                 additions: Iterable[str] = ()) -> None:
        if not (period_s > 0.0):
            raise ConfigError(f"controller period_s must be > 0, got {period_s!r}")
        self.name = name
        self.period_s = float(period_s)
        self.nominal = nominal
        v = nominal.values
        self.A1, self.A2 = v["cylinder.A1"], v["cylinder.A2"]
        # low-chamber set point: the tank pressure plus a margin that keeps the check valves shut (round 3)
        self.p_low = v["tank.p_tank"] + v["control.p_low_margin_Pa"]
        self.band_N = v["control.blend_band_N"]
        self.F_switch = (self.A1 - self.A2) * self.p_low if v["control.switch_at_equal_low"] else 0.0
        self.u_max = v["control.u_max_V"]
        dt = self.period_s
        aw = v["control.aw_gain"]
        self.pid_force = PID(v["control.pump.kp"], v["control.pump.ki"], v["control.pump.kd"], dt,
                             d_filter_hz=v["control.pump.d_filter_hz"], u_max=self.u_max, aw_gain=aw)
        self.pid_p1 = PID(v["control.valve.kp"], v["control.valve.ki"], v["control.valve.kd"], dt,
                          d_filter_hz=v["control.valve.d_filter_hz"], u_max=self.u_max, aw_gain=aw)
        self.pid_p2 = PID(v["control.valve.kp"], v["control.valve.ki"], v["control.valve.kd"], dt,
                          d_filter_hz=v["control.valve.d_filter_hz"], u_max=self.u_max, aw_gain=aw)
        self.features = tuple(features)
        for f in self.features:
            if f not in comp.COMPENSATORS:
                raise ConfigError(f"unknown compensator {f!r}; known: {', '.join(comp.COMPENSATORS)}")
        self.additions = tuple(additions)
        for a in self.additions:
            if a not in ADDITION_NAMES:
                raise ConfigError(f"unknown addition {a!r}; known: {', '.join(ADDITION_NAMES)}")
        if sign_error is None:
            flips: tuple[str, ...] = ()
        elif isinstance(sign_error, str):
            flips = (sign_error,)
        else:
            flips = tuple(sign_error)
        for f in flips:
            if f not in self.features:
                raise ConfigError(f"sign_error {f!r} names no compensator of controller {name!r} "
                                  f"(it has: {', '.join(self.features) or 'none'})")
        gains = dict(comp_gain or {})
        for f in gains:
            if f not in self.features:
                raise ConfigError(f"comp_gain {f!r} names no compensator of controller {name!r}")
        self.scale = {f: float(gains.get(f, 1.0)) * (-1.0 if f in flips else 1.0) for f in self.features}
        lp = nominal.linear()
        self.linear_params = lp
        fc, zc = v["control.comp_filter_hz"], v["control.comp_filter_zeta"]
        self.comps: dict[str, FilteredLTI] = {}
        # the compound-drive cut (docs/controllers.md, departures): with the pump loop's G_xc3 and the valves'
        # load compensation in one controller (vlpl, fl and ours), G_xc1/G_xc2 supply only the rest of the
        # volume change and G_pc1/G_pc2 keep only the leakage path; alone (vl, pl) each loop is as printed
        cut = "G_xc3" in self.features and any(f in self.features for f in ("G_xc1", "G_xc2", "G_pc1", "G_pc2"))
        self.pump_area = comp.pump_share_area(lp) if cut and "G_xc3" in self.features else 0.0
        for f in self.features:
            kw = {"pump_area": self.pump_area} if f in ("G_xc1", "G_xc2") else {}
            num, den = comp.compensator_tf(comp.LEAKAGE_FORMS.get(f, f) if cut else f, lp, **kw)
            self.comps[f] = FilteredLTI(num, den, dt, fc, zc)
        self._ff3_torque = (FilteredLTI(*comp.G_ff3_torque(lp), dt, fc, zc)
                            if "G_ff3" in self.features and "pump_load_torque" in self.additions else None)
        # our additions (docs/controllers.md): the shaft disturbance observer, the valve flow scheduling
        self.observer = None
        if "shaft_observer" in self.additions:
            self.observer = ShaftDisturbanceObserver(
                lp, dt=dt, f_hz=v["control.dob_hz"], limit_Nm=v["control.dob_limit_Nm"],
                align_hz=v["control.dob_align_hz"] or None)
        self._flow_schedule = "valve_flow_schedule" in self.additions
        self._K_op = comp.lm.flow_gains(lp)
        # eqs. 26-27: the drain-side flow gains at the same operating point (the compensators are built on the
        # supply side; a draining feedforward is scaled by K_supply / K_drain)
        self._K_op_drain = comp.lm.flow_gains(lp.with_(valve1_supplying=False, valve2_supplying=False))
        self._K_d, self._p_s, self._p_0 = lp.K_d, lp.p_s, lp.p_0
        self._dp_floor = v["control.valve_flow_dp_floor_Pa"]
        self.last: dict[str, float] = {}
        self.reset()

    def _flow_scale(self, u_ff: float, p: float, K_op: float) -> float:
        """``K_op / K(p)``: the orifice gain the compensator assumed over the one at pressure ``p``.

        ``K(p) = K_d sqrt(p_s - p)`` when the feedforward supplies (``u_ff > 0``), ``K_d sqrt(p - p_0)``
        when it drains; the pressure drop is floored at ``control.valve_flow_dp_floor_Pa``.
        """
        dp = (self._p_s - p) if u_ff > 0.0 else (p - self._p_0)
        return K_op / (self._K_d * math.sqrt(max(dp, self._dp_floor)))

    def _direction_scale(self, u_ff: float, i: int) -> float:
        """Eqs. 26-27: ``K_supply / K_drain`` at the operating point when the feedforward drains (``u_ff < 0``), else 1.

        The compensators divide by the supply-side gain; the printed K1 / K2 switch to the
        drain-side root ``K_d sqrt(p - p_0)`` when the spool moves the other way.  (Eq. 27 prints
        valve 2's cases the other way round; in the sign convention of eq. 19, which both valves
        share here, positive spool supplies, so the drain root belongs to the negative spool.)
        """
        if u_ff >= 0.0:
            return 1.0
        drain = self._K_op_drain[i]
        return self._K_op[i] / drain if drain > 0.0 else 1.0

    def reset(self) -> None:
        for c in (self.pid_force, self.pid_p1, self.pid_p2, *self.comps.values()):
            c.reset()
        if self._ff3_torque is not None:
            self._ff3_torque.reset()
        if self.observer is not None:
            self.observer.reset()
        self._drive_prev = 0.0
        self.last = {}

    def _c(self, name: str, u: float) -> float:
        c = self.comps.get(name)
        if c is None:
            return 0.0
        y = self.scale[name] * c.update(u)
        self.last[name] = y
        return y

    def update(self, m: Measurements) -> Commands:
        F = self.A1 * m.p1_Pa - self.A2 * m.p2_Pa
        p1_ref, p2_ref, w = pressure_refs(m.force_ref_N, self.A1, self.A2, self.p_low, self.band_N, self.F_switch)
        ff_drive = self._c("G_xc3", m.x_L_m) + self._c("G_ff3", m.force_ref_N)
        if self.observer is not None:  # cancel the shaft's unknown torque (friction, parameter error)
            self.observer.update(self._drive_prev, m.p1_Pa - m.p2_Pa, m.motor_speed_rad_s)
            y = self.observer.compensation_V()
            self.last["shaft_observer"] = y
            self.last["shaft_disturbance_Nm"] = self.observer.estimate_Nm
            ff_drive += y
        if self._ff3_torque is not None:  # ours (fl+): the pump's load torque on top of G_ff3, same scale and sign
            y = self.scale["G_ff3"] * self._ff3_torque.update(p1_ref - p2_ref)
            self.last["G_ff3"] += y
            self.last["G_ff3_torque"] = y
            ff_drive += y
        ff_v1 = self._c("G_xc1", m.x_L_m) - self._c("G_pc1", m.p2_Pa) + self._c("G_ff1", p1_ref)
        ff_v2 = -self._c("G_xc2", m.x_L_m) - self._c("G_pc2", m.p1_Pa) + self._c("G_ff2", p2_ref)
        if self._flow_schedule:  # ours: the gain at the measured chamber pressure
            ff_v1 *= self._flow_scale(ff_v1, m.p1_Pa, self._K_op[0])
            ff_v2 *= self._flow_scale(ff_v2, m.p2_Pa, self._K_op[1])
        else:  # the paper's eqs. 26-27: the operating point's gain on the side the spool opens
            ff_v1 *= self._direction_scale(ff_v1, 0)
            ff_v2 *= self._direction_scale(ff_v2, 1)
        drive = self.pid_force.update(m.force_ref_N, F, ff_drive)
        self._drive_prev = drive
        v1 = self.pid_p1.update(p1_ref, m.p1_Pa, ff_v1)
        v2 = self.pid_p2.update(p2_ref, m.p2_Pa, ff_v2)
        self.last.update(force_N=F, p1_ref_Pa=p1_ref, p2_ref_Pa=p2_ref, w_high1=w,
                         ff_drive_V=ff_drive, ff_valve1_V=ff_v1, ff_valve2_V=ff_v2)
        return Commands(drive_V=drive, valve1_V=v1, valve2_V=v2)
