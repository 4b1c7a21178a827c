"""The plant object the emulator process steps once per control period.

:class:`Plant` ties together the actuator stage (command voltages -> model
inputs), the compiled model (:mod:`plant_emulator.model.equations`, eqs. 1-24 plus the
loading rig), and the sensor stage (true quantities -> ADC millivolts, eq. 25).
One :meth:`Plant.step` is one call into compiled code (:mod:`plant_emulator.model.period`:
actuators, model, encoder and sensors of one control period).
"""

from __future__ import annotations

import math

import numpy as np

from hil_shared.errors import ConfigError, HilError
from plant_emulator.model import equations as m
from plant_emulator.model import period as per
from plant_emulator.model.actuators import COUNTER_NAMES, Actuators
from plant_emulator.model.params import PlantParams
from plant_emulator.model.sensors import SensorReading, Sensors

#: Largest integration step (s) of the fixed-step RK4; the default sub-step count
#: is ceil(control_period / MAX_SUBSTEP_S).  See docs/model.md, "Integrator".
MAX_SUBSTEP_S = 1.0e-4

COMMAND_NAMES = (
    "drive_cmd_V",  # applied (sanitised, saturated) command voltages
    "valve1_cmd_V",
    "valve2_cmd_V",
    "xL_ref_m",  # the rig's position reference held this period
    "xL_ref_velocity_m_s",
    "valve1_spool_ref_m",
    "valve2_spool_ref_m",
    "motor_speed_rpm",  # true speed, not the encoder's
)
TRUTH_NAMES = ("t_s",) + m.STATE_NAMES + m.AUX_NAMES + COMMAND_NAMES
#: the flow and volume diagnostics of the truth vector: every flow ``q_k`` and its integral ``vol_k``
#: (the chamber balances of eqs. 6-9 and 18-21 checked afterwards); the lean recording profile leaves them out
DIAGNOSTIC_NAMES = m.STATE_NAMES[m.X_Q0:] + m.AUX_NAMES[len(m.AUX_NAMES) - m.NQ:]


def recorded_truth(profile: str) -> tuple[tuple[str, ...], np.ndarray | None]:
    """The truth names a recording of ``profile`` keeps (without ``t_s``) and their indices in
    :meth:`Plant.truth_vector` (None: all after ``t_s``, the ``full`` profile)."""
    if profile == "full":
        return TRUTH_NAMES[1:], None
    if profile != "lean":
        raise ConfigError(f"recording profile {profile!r} is not one of full, lean")
    dropped = set(DIAGNOSTIC_NAMES)
    index = [i for i, n in enumerate(TRUTH_NAMES) if i > 0 and n not in dropped]
    return tuple(TRUTH_NAMES[i] for i in index), np.array(index, dtype=np.intp)


class ModelDivergedError(HilError, ArithmeticError):
    """The integration produced a non-finite state (step too large or broken parameters)."""


def default_substeps(control_period_s: float) -> int:
    """Sub-steps per control period so that the RK4 step is at most MAX_SUBSTEP_S."""
    return max(1, math.ceil(control_period_s / MAX_SUBSTEP_S - 1e-9))


class Plant:
    """Nonlinear PCDS joint plus loading rig, with sensors and actuators.

    Parameters
    ----------
    params:
        Validated parameters (:func:`~plant_emulator.model.params.load_plant_params`).
    control_period_s:
        Period of :meth:`step`; commands are held over it (zero-order hold).
    seed:
        Seed of the sensor noise; same seed and inputs give the same run bit for bit.
    substeps:
        RK4 steps per control period; default :func:`default_substeps`.
    """

    STATE_NAMES: tuple[str, ...] = m.STATE_NAMES
    TRUTH_NAMES: tuple[str, ...] = TRUTH_NAMES

    def __init__(
        self, params: PlantParams, control_period_s: float = 1e-3, seed: int = 0, substeps: int | None = None
    ) -> None:
        if not (math.isfinite(control_period_s) and 1e-5 <= control_period_s <= 0.1):
            raise ConfigError(f"control_period_s = {control_period_s!r} is not allowed; expected a number in [1e-05, 0.1] s")
        n = default_substeps(control_period_s) if substeps is None else int(substeps)
        if n < 1:
            raise ConfigError(f"substeps = {substeps!r} is not allowed; expected an integer >= 1")
        self.params = params
        self.control_period_s = float(control_period_s)
        self.substeps = n
        self.dt_s = self.control_period_s / n
        self.seed = int(seed)
        self._p = m.pack_params(params)
        self._x = np.zeros(m.NX)
        self._u = np.zeros(m.NU)
        self._aux = np.zeros(m.NA)
        self._work = np.zeros((5, m.NX))
        self._actuators = Actuators(params)
        self._sensors = Sensors(params, self.control_period_s, seed)
        self._consts = per.pack_consts(self._actuators, self._sensors, self.control_period_s)
        self._io = np.zeros(per.IO_N)
        self._counts = np.zeros(len(COUNTER_NAMES), dtype=np.int64)  # actuator counters, COUNTER_NAMES order
        self._state = np.zeros(per.S_N, dtype=np.int64)  # tick, encoder counts (previous, now)
        self._applied = np.zeros(3)  # the command voltages as applied (sanitised, saturated)
        self._truth = np.zeros(len(TRUTH_NAMES))  # the truth vector step_period fills in
        self._truth_valid = False  # whether _truth is the current state's (False until a step, after faults)
        self._reading: SensorReading | None = None
        self._reading_tick = -1
        self._faults = {"drive_torque_limit_Nm": None, "valve1_stuck_at": None, "valve2_stuck_at": None, "tank_pressure_lost": False}
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self, x_L0_m: float = 0.0) -> None:
        """Consistent initial state at rest.

        Both chambers at tank pressure, motor and valves at rest, loading piston at
        ``x_L0_m`` with its reference there too, the PCDS piston offset from it by
        the link deflection that carries the resulting force ``(A1 - A2) p_tank``
        (77 N with the defaults: "force ~0"), loading chambers balancing that
        force.  Fault settings and actuator counters are cleared; the sensor noise
        stream restarts from the seed.
        """
        x_L0 = float(x_L0_m)
        p = self._p
        half = 0.5 * p[m.P_STROKE]
        if not (math.isfinite(x_L0) and abs(x_L0) < half):
            raise ConfigError(f"x_L0_m = {x_L0_m!r} is not allowed; expected a number in (-{half:g}, {half:g}) m")
        x = np.zeros(m.NX)
        pt = p[m.P_PTSET]
        f0 = p[m.P_A1] * pt - p[m.P_A2] * pt
        xp = x_L0 + f0 / p[m.P_K]
        beta, pf, knee = p[m.P_BETA], p[m.P_PFLOOR], p[m.P_PKNEE]
        V1 = p[m.P_V01] + p[m.P_A1] * (half + xp)
        V2 = p[m.P_V02] + p[m.P_A2] * (half - xp)
        x[m.X_N1] = m.oil_for_pressure(pt, V1, beta, pf, knee)
        x[m.X_N2] = m.oil_for_pressure(pt, V2, beta, pf, knee)
        x[m.X_XP] = xp
        x[m.X_XL] = x_L0
        # loading chambers: rod side at half supply, rodless side balancing the link force
        pLb = 0.5 * p[m.P_PSL]
        pLa = (f0 + p[m.P_A2] * pLb) / p[m.P_A1]
        VLa = p[m.P_VDL] + p[m.P_A1] * (half - x_L0)
        VLb = p[m.P_VDL] + p[m.P_A2] * (half + x_L0)
        x[m.X_NLA] = m.oil_for_pressure(pLa, VLa, beta, pf, knee)
        x[m.X_NLB] = m.oil_for_pressure(pLb, VLb, beta, pf, knee)
        self._x[:] = x
        self._u[:] = 0.0
        self._u[m.U_XLREF] = x_L0
        self._u[m.U_ILIM] = math.inf
        self._t = 0.0
        self._reading = None
        self._reading_tick = -1
        self._truth_valid = False
        count0 = self._sensors.encoder_count(0.0)
        self._state[:] = (0, count0, count0)
        self._sensors.forget()
        self._counts[:] = 0
        self._applied[:] = 0.0
        self.set_actuator_fault()
        self._aux[:] = m.auxiliary(self._x, self._u, self._p)

    def step(self, drive_cmd_V: float, valve1_cmd_V: float, valve2_cmd_V: float, x_L_ref_m: float) -> None:
        """Advance one control period with the commands held (zero-order hold).

        Commands are volts (+-10 V full scale); ``x_L_ref_m`` is the loading rig's
        position reference for this period (its slope feeds the rig's velocity
        feedforward).  Non-finite inputs never reach the model (see actuators).
        """
        io = self._io
        io[0] = drive_cmd_V
        io[1] = valve1_cmd_V
        io[2] = valve2_cmd_V
        io[3] = x_L_ref_m
        tick = int(self._state[per.S_TICK]) + 1
        ok = per.step_period(self._x, self._u, self._p, self._work, self._aux, self.dt_s, self.substeps, io,
                             self._consts, self._counts, self._applied, self._state,
                             self._sensors.noise_row(tick), self._truth)
        if not ok:
            self._truth_valid = False
            raise ModelDivergedError(
                f"plant state became non-finite at t = {self._t + self.control_period_s:.6f} s "
                f"(substeps = {self.substeps}, inputs = {dict(zip(m.INPUT_NAMES, self._u.tolist()))})"
            )
        self._t = tick * self.control_period_s
        self._reading = SensorReading(*io[per.IO_P1_MV:].tolist())
        self._reading_tick = tick
        self._truth_valid = True

    def prefetch_noise(self) -> None:
        """Draw ahead a slice of the sensor noise the next ticks need (call once a tick, after its frames went
        out: :meth:`Sensors.prefetch`)."""
        self._sensors.prefetch(int(self._state[per.S_TICK]) + 1)

    # ------------------------------------------------------------------ outputs
    @property
    def _tick(self) -> int:
        return int(self._state[per.S_TICK])

    def sensor_voltages(self) -> SensorReading:
        """What the ECU reads this period (noise + ADC; the same value however often asked).

        :meth:`step` computes it (compiled); at tick 0 and after :meth:`reset` it is made here."""
        if self._reading_tick != self._tick:
            p1, p2, pt = self._aux[m.A_P1 : m.A_PT + 1].tolist()
            st = self._state
            self._reading = self._sensors.read(
                self._tick, p1, p2, pt, float(self._x[m.X_XL]), int(st[per.S_COUNT_NOW] - st[per.S_COUNT_PREV])
            )
            self._reading_tick = self._tick
        return self._reading  # type: ignore[return-value]

    def truth_vector(self) -> np.ndarray:
        """All true quantities as one new array in :data:`TRUTH_NAMES` order (for recorders).

        After :meth:`step` a copy of what the compiled period filled in; at tick 0, after :meth:`reset`
        and after an actuator fault changed the state, assembled here (the same values)."""
        if self._truth_valid:
            return self._truth.copy()
        u = self._u
        a = self._applied
        cmds = (
            a[0], a[1], a[2], u[m.U_XLREF], u[m.U_VLREF], u[m.U_XV1], u[m.U_XV2],
            self._x[m.X_W] * 60.0 / (2.0 * math.pi),
        )  # fmt: skip
        return np.concatenate(([self._t], self._x, self._aux, cmds))

    def truth(self) -> dict[str, float]:
        """Every true state and derived quantity, keyed by :data:`TRUTH_NAMES`."""
        return dict(zip(TRUTH_NAMES, self.truth_vector().tolist()))

    @property
    def force_N(self) -> float:
        """True output force ``A1 p1 - A2 p2`` (eq. 24)."""
        return float(self._aux[m.A_FORCE])

    @property
    def t_s(self) -> float:
        return self._t

    @property
    def state(self) -> np.ndarray:
        """Copy of the state vector (layout :data:`STATE_NAMES`)."""
        return self._x.copy()

    @property
    def inputs(self) -> np.ndarray:
        """Copy of the model input vector of the last period (layout ``model.INPUT_NAMES``)."""
        return self._u.copy()

    @property
    def param_vector(self) -> np.ndarray:
        """Copy of the packed model parameter vector (layout ``model.PVEC_NAMES``)."""
        return self._p.copy()

    @property
    def actuator_counters(self) -> dict[str, int]:
        """Counts of saturated and non-finite commands since reset."""
        return dict(zip(COUNTER_NAMES, self._counts.tolist()))

    @property
    def faults(self) -> dict[str, object]:
        """The active actuator faults (as last set)."""
        return dict(self._faults)

    # ------------------------------------------------------------------ faults
    def set_actuator_fault(
        self,
        *,
        drive_torque_limit_Nm: float | None = None,
        valve1_stuck_at: float | None = None,
        valve2_stuck_at: float | None = None,
        tank_pressure_lost: bool = False,
    ) -> None:
        """Set (or, with None / False, clear) actuator faults. Each call replaces all faults.

        ``drive_torque_limit_Nm``: the drive delivers at most this torque (>= 0).
        ``valveN_stuck_at``: spool N freezes at this fraction of full stroke
        (-1 .. 1; 0 = stuck closed) and ignores its command until cleared.
        ``tank_pressure_lost``: the tank is vented to return pressure and the
        filling pump stops; the check valves can then no longer hold the
        low-pressure chamber up.
        """
        p = self._p
        u = self._u
        self._truth_valid = False  # a stuck spool moves the state
        if drive_torque_limit_Nm is None:
            u[m.U_ILIM] = math.inf
        else:
            lim = float(drive_torque_limit_Nm)
            if not (math.isfinite(lim) and lim >= 0.0):
                raise ConfigError(f"drive_torque_limit_Nm = {drive_torque_limit_Nm!r} is not allowed; expected a number >= 0 N*m")
            u[m.U_ILIM] = lim / p[m.P_KT]
        for name, value, flag, xs, vs in (
            ("valve1_stuck_at", valve1_stuck_at, m.U_STUCK1, m.X_XV1, m.X_VV1),
            ("valve2_stuck_at", valve2_stuck_at, m.U_STUCK2, m.X_XV2, m.X_VV2),
        ):
            if value is None:
                u[flag] = 0.0
                continue
            frac = float(value)
            if not (math.isfinite(frac) and -1.0 <= frac <= 1.0):
                raise ConfigError(f"{name} = {value!r} is not allowed; expected a fraction of stroke in [-1, 1]")
            u[flag] = 1.0
            self._x[xs] = frac * p[m.P_XMAXV]
            self._x[vs] = 0.0
        u[m.U_TANKLOST] = 1.0 if tank_pressure_lost else 0.0
        self._faults = {
            "drive_torque_limit_Nm": drive_torque_limit_Nm,
            "valve1_stuck_at": valve1_stuck_at,
            "valve2_stuck_at": valve2_stuck_at,
            "tank_pressure_lost": bool(tank_pressure_lost),
        }
