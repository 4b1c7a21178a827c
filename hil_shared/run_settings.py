"""The settings of one run, declared once (see :mod:`hil_shared.settings` for what is derived from them).

``hil run`` takes them as flags, ``hil.run(...)`` as keyword arguments, the
emulator reads the ``emulator``-scoped ones from the run's ``spec.json``, and the
DUT gets the ``dut``-scoped ones (control period, bus) as ``HIL_*`` environment
variables.  Docs: ``docs/settings.md`` (generated from this class; a test keeps it
equal).  Which DUT runs is not a run setting: :mod:`hil.spec` declares it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Mapping

from hil_shared import settings
from hil_shared.bus import BusConfig
from hil_shared.measurements import EXAMPLE_LIMIT
from hil_shared.settings import group, setting

MODES = ("lockstep", "realtime")
H, E, D = "harness", "emulator", "dut"
ENV_PERIOD = "HIL_PERIOD_S"
REALTIME_HEARTBEAT_S = 0.5
LOCKSTEP_HEARTBEAT_S = 10.0


#: recording profiles (docs/recording.md, "Profiles"): full keeps every truth value as float64
RECORDING_PROFILES = ("full", "lean")

@dataclass(frozen=True)
class RunSettings:
    """Every setting of one run (see the module docstring).  All have defaults except ``condition``."""

    condition: str | None = setting(None, "condition id (see `hil conditions`)", type=str, scopes=(H, E),
                                    metavar="ID")
    conditions_file: tuple = setting((), "extra conditions TOML file (repeatable)", kind="list", metavar="FILE",
                                     scopes=(H, E))
    mode: str = setting("lockstep", "clock: lockstep (deterministic, as fast as the DUT answers) or realtime "
                        "(the wall clock)", type=str, choices=MODES, scopes=(H, E))
    duration_s: float | None = setting(None, "run length (default: the condition's)", unit="s", min=1e-3,
                                       max=86_400.0, scopes=(H, E))
    period_s: float = setting(1e-3, "control period", unit="s", min=1e-5, max=0.1, env=ENV_PERIOD,
                              scopes=(H, E, D))
    seed: int | None = setting(None, "sensor-noise seed (default: the condition's)", type=int, min=0,
                               max=2**31 - 1, scopes=(H, E))
    plant_params: str | None = setting(None, "plant parameter TOML file (default: the packaged one)", kind="path",
                                       scopes=(H, E))
    plant_set: Mapping[str, Any] = setting({}, "override one plant parameter (repeatable)", kind="assign",
                                           scopes=(H, E))
    faults: tuple = setting((), "extra fault tables, added to the condition's (as in a conditions file)",
                            kind="json", type=list, cli=False, scopes=(H, E))
    interlock: bool = setting(True, "the emulated rig's safety interlock: over-pressure, chamber pressure floor, "
                              "piston at an end stop, drive saturated too long stop the plant (the run fails: "
                              "rig_trip); limits from the plant file's [interlock]", type=bool, scopes=(H, E))
    actuation_delay_steps: int = setting(0, "lockstep: apply the command answering step n-d in step n", type=int,
                                         min=0, max=1000, scopes=(H, E))
    lockstep_timeout_s: float = setting(10.0, "lockstep: wall time to wait for each answer before a safe stop "
                                        "(generous: on a loaded machine a starved DUT is slow, not hung)",
                                        unit="s", min=1e-3, max=3600.0, scopes=(H, E))
    command_timeout_periods: int = setting(5, "realtime: unanswered periods in a row before a safe stop", type=int,
                                           min=1, max=100_000, scopes=(H, E))
    heartbeat_timeout_s: float | None = setting(None, "safe stop when no DutHeartbeat arrives for this long "
                                                "(default: 0.5 s in realtime, 10 s in lockstep)", unit="s",
                                                min=1e-3, max=3600.0, scopes=(H, E))
    startup_timeout_s: float = setting(15.0, "wait this long for the DUT's ready heartbeat", unit="s", min=1e-3,
                                       max=3600.0, scopes=(H, E))
    lockstep_spin_us: float = setting(100.0, "lockstep: poll the bus busily this long before blocking", unit="us",
                                      min=0.0, max=1e6, scopes=(E,))
    record: bool = setting(True, "write recording.mcap", type=bool, scopes=(H, E))
    recording_profile: str = setting("full", "what recording.mcap keeps: full (truth as float64 with every flow "
                                     "and volume diagnostic, MCAP indexes) or lean (truth as float32 without "
                                     "them, no MCAP indexes: campaigns; hil rerun regenerates a lockstep run "
                                     "in full)",
                                     type=str, choices=RECORDING_PROFILES, scopes=(H, E))
    realtime_measures: bool = setting(True, "realtime: SCHED_FIFO, mlockall, CPU affinity, no gc for the loop",
                                      type=bool, scopes=(E,))
    cpu: str = setting("auto", "realtime: CPU to pin the loop to: auto (the last), none, or an index", type=str,
                       scopes=(E,))
    bus: BusConfig = group(BusConfig, "the CAN bus", scopes=(H, E, D))
    limit: tuple = setting((), f"acceptance limit, e.g. {EXAMPLE_LIMIT.replace(' ', '')} (repeatable; replaces the "
                           "condition's limit of that measurement)", kind="list", metavar="EXPR", scopes=(H,))
    out: str = setting("runs", "output directory (run, rerun, replay: the run's directory is made in it; "
                       "campaign: its runs, table and report; diff: diff.md/.json/.png, overlay.rrd; trends: "
                       "summary.md, trends.json, figures; report: index.html and figures)", kind="path", scopes=(H,),
                       metavar="DIR")
    wall_timeout_s: float | None = setting(None, "bound on the whole run, start-up to collected result (default: "
                                           "derived from the duration)", unit="s", min=1.0, max=86_400.0,
                                           scopes=(H,))
    dut_exit_grace_s: float = setting(3.0, "how long the DUT may take to exit by itself after the run", unit="s",
                                      min=0.0, max=600.0, scopes=(H,))
    stop_timeout_s: float = setting(5.0, "SIGTERM to SIGKILL when a process is stopped", unit="s", min=0.1,
                                    max=600.0, scopes=(H,))

    def __post_init__(self) -> None:
        settings.check(self, "run settings")

    def heartbeat_limit_s(self) -> float:
        """The heartbeat bound in force: the explicit ``heartbeat_timeout_s``, else 0.5 s on the wall clock
        (realtime: the DUT's own 20 ms heartbeat period with room) and 10 s in lockstep, where nothing is
        late in simulated time and a DUT the scheduler starves for a second on a loaded machine is not hung
        (``docs/faults.md``)."""
        if self.heartbeat_timeout_s is not None:
            return float(self.heartbeat_timeout_s)
        return REALTIME_HEARTBEAT_S if self.mode == "realtime" else LOCKSTEP_HEARTBEAT_S

    def replace(self, **changes: Any) -> "RunSettings":
        """A copy with ``changes`` (checked like any other source)."""
        return replace(self, **changes)

    def emulator_part(self) -> dict[str, Any]:
        """What the emulator process needs (``spec.json``'s ``settings``)."""
        return settings.to_mapping(self, E)

    def dut_env(self) -> dict[str, str]:
        """The environment a DUT process is started with (bus and period; ``docs/dut.md``)."""
        return settings.to_env(replace(self, bus=self.bus.resolved()), D)
