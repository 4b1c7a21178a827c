"""What one run is asked to do, and everything checked about it before anything starts.

A :class:`RunRequest` is the run's settings (:class:`~hil_shared.run_settings.RunSettings`),
which DUT runs (:class:`DutChoice`) and, for the reference DUT, its options
(:class:`~dut_adapters.reference.options.ReferenceOptions`).  :func:`resolve` turns
it into a :class:`ResolvedRun` or raises :class:`~hil_shared.errors.ConfigError` naming
what is wrong: condition, faults, limits, parameter files and overrides, the DUT
choice, the bus, the output directory.  Nothing has been started or written then.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

from dut_adapters.reference.options import ReferenceOptions
from dut_adapters.runtime.options import RuntimeOptions
from hil_shared import limits as limits_mod
from hil_shared import settings
from hil_shared.bus import BusConfig, afcan_available
from hil_shared.conditions import Condition, resolve_condition
from hil_shared.documents import EmulatorSpec
from hil_shared.errors import ConfigError
from hil_shared.faults import FaultSchedule, parse_faults
from hil_shared.run_settings import RunSettings
from hil_shared.settings import borrow, setting

H = ("harness",)
#: the reference DUT's longest wait in realtime: it wakes for a frame or for its next heartbeat (20 ms)
REALTIME_SELECT_TIMEOUT_S = 0.02


@dataclass(frozen=True)
class DutChoice:
    """Which DUT a run talks to: a reference controller, your executable, or hardware already on the bus."""

    controller: str | None = borrow(ReferenceOptions, "controller", scopes=H, default=None)
    dut_cmd: tuple | None = setting(None, "your DUT's command line, run without a shell (must come last)",
                                    kind="argv", scopes=H)
    external: str | None = setting(None, "the DUT is already running on the bus (real hardware); nothing is "
                                   "started; the text describes it", type=str, scopes=H, metavar="DESCRIPTION")
    dut_lib: str | None = setting(None, "your firmware built as a shared library (fw_init/fw_step, "
                                  "docs/c_dut_kit.md), run in the shared-library host process", kind="path",
                                  scopes=H, metavar="LIB.so")
    dut_lib_args: tuple = setting((), "the --dut-lib firmware's own arguments: fw_config.argv[1:] (on the command "
                                  "line: everything after --)", kind="list", cli=False, scopes=H)
    dut_adapter: str = setting("process", "DUT adapter for --dut-cmd (process, or a plugin's name)", type=str,
                               scopes=H, metavar="NAME")
    dut_env: Mapping[str, Any] = setting({}, "extra environment variables for the DUT process", kind="json",
                                         type=dict, cli=False, scopes=H)
    dut_name: str | None = setting(None, "the DUT's name as people know it (run-directory name, tables, report "
                                   "header, history; default: derived from the command or controller)", type=str,
                                   scopes=H, metavar="NAME")
    firmware_version: str | None = setting(None, "the firmware's version string (tables, report header, history; "
                                           "default: the version the DUT reports in dut_report.json)", type=str,
                                           scopes=H, metavar="TEXT")
    dut_realtime: bool = setting(True, "realtime mode: the harness runs the DUT's process at SCHED_FIFO "
                                 "dut_rt_priority on dut_cpu, as the emulator runs its loop (docs/timing.md); "
                                 "turn off for firmware that sets its own scheduling", type=bool, scopes=H)
    dut_rt_priority: int = setting(5, "realtime: SCHED_FIFO priority the harness gives the DUT's process (below the "
                                   "emulator loop's 10)", type=int, min=1, max=98, scopes=H)
    dut_cpu: str = setting("auto", "realtime: CPUs for the DUT's process: auto (those the emulator's loop does "
                           "not use), none (leave it), or indexes such as 0 or 0,1", type=str, scopes=H,
                           metavar="CPUS")
    #: reference DUT: busy-poll the bus (None: in lockstep when the run has the machine to itself)
    dut_poll: bool | None = setting(None, "reference DUT: busy-poll the bus (default: in lockstep)", type=bool,
                                    cli=False, scopes=H)

    def __post_init__(self) -> None:
        settings.check(self, "DUT choice")
        given = [n for n in ("controller", "dut_cmd", "external", "dut_lib") if getattr(self, n)]
        if len(given) > 1:
            raise ConfigError(f"DUT choice: give one of controller, dut_cmd, external, dut_lib "
                              f"(got {', '.join(given)})")
        if self.dut_lib_args and not self.dut_lib:
            raise ConfigError(f"DUT choice: dut_lib_args ({' '.join(self.dut_lib_args)}) are the arguments of a "
                              f"--dut-lib firmware, and no dut_lib is given")

    def lib_text(self) -> str:
        """``LIB.so -- ARG ...``: the shared-library firmware and its own arguments, as the command line gives them."""
        import shlex

        return shlex.join([self.dut_lib, "--", *self.dut_lib_args] if self.dut_lib_args else [self.dut_lib])

    def label(self) -> str:
        """Short name of the DUT for directory names and tables (``dut_name`` when given)."""
        if self.dut_name:
            return self.dut_name
        if self.dut_cmd:
            return Path(self.dut_cmd[-1] if len(self.dut_cmd) > 1 else self.dut_cmd[0]).stem or "dut"
        if self.external:
            return "external"
        if self.dut_lib:
            return Path(self.dut_lib).name.split(".")[0].removeprefix("lib") or "firmware"
        return self.controller or "pid"


@dataclass(frozen=True)
class RunRequest:
    """One run as asked: settings, DUT, reference-DUT options, optionally a condition object."""

    settings: RunSettings = field(default_factory=RunSettings)
    dut: DutChoice = field(default_factory=DutChoice)
    reference: ReferenceOptions = field(default_factory=ReferenceOptions)
    condition: Condition | None = None  # an object instead of settings.condition (an id)

    FORMAT = "hil.run_request/1"

    def as_json(self) -> dict:
        """``run_spec.json``: everything needed to run it again (``hil rerun``)."""
        return {"format": self.FORMAT, "settings": settings.to_mapping(self.settings),
                "dut": settings.to_mapping(self.dut), "reference": settings.to_mapping(self.reference),
                "condition": self.condition.as_dict() if self.condition is not None else None}

    @classmethod
    def from_json(cls, data: Any, where: str) -> "RunRequest":
        """The request a ``run_spec.json`` holds (ConfigError naming the file and key otherwise)."""
        from hil_shared.conditions import condition_from_document

        if not isinstance(data, Mapping) or data.get("format") != cls.FORMAT:
            found = data.get("format") if isinstance(data, Mapping) else type(data).__name__
            raise ConfigError(f"{where}: format {found!r} is not understood (this harness reads {cls.FORMAT!r})")
        cond = data.get("condition")
        return cls(settings=settings.load(RunSettings, file_values=data.get("settings") or {}, use_env=False,
                                          where=f"{where}: settings"),
                   dut=settings.load(DutChoice, file_values=data.get("dut") or {}, use_env=False,
                                     where=f"{where}: dut"),
                   reference=settings.load(ReferenceOptions, file_values=data.get("reference") or {}, use_env=False,
                                           where=f"{where}: reference"),
                   condition=condition_from_document(cond, f"{where}: condition") if cond else None)

    @classmethod
    def of_run(cls, run_dir: str | Path) -> "RunRequest":
        """The request a run directory was made with, only if it is the one the harness wrote.

        ``run_spec.json`` is checked against the SHA-256 that the harness put in the run's
        ``result.json`` (written after every DUT process had ended): a request a DUT
        rewrote, or one with no such record, is refused (``docs/security.md``).
        """
        import hashlib

        from hil_shared.rundir import RUN_SPEC, RunDir, parse_json_bounded, read_json_bounded

        rd = RunDir(run_dir)
        raw = rd.read_held(RUN_SPEC)
        if raw is None:
            raise ConfigError(f"{run_dir}: cannot read the run's request: {RUN_SPEC} is missing or not a regular file")
        result, problem = read_json_bounded(rd.result)
        recorded = result.get("documents") if isinstance(result, Mapping) else None
        expected = recorded.get(RUN_SPEC) if isinstance(recorded, Mapping) else None
        if not isinstance(expected, str):
            why = problem or "it records no digest of the request"
            raise ConfigError(f"{run_dir}: the run's request cannot be verified ({rd.result.name}: {why}); only a "
                              f"request the harness recorded is run again")
        if hashlib.sha256(raw).hexdigest() != expected:
            raise ConfigError(f"{run_dir}: {RUN_SPEC} is not the request the harness recorded (its SHA-256 differs "
                              f"from the one in result.json): it was changed after the run; not run")
        data, problem = parse_json_bounded(raw, RUN_SPEC)
        if problem is not None:
            raise ConfigError(f"{run_dir}: cannot read the run's request: {problem}")
        return cls.from_json(data, str(rd.run_spec))

    def describe_dut(self) -> str:
        """The DUT this request runs, as a user should see it before it runs (the full command line)."""
        import shlex

        d = self.dut
        if d.dut_cmd:
            return f"command: {shlex.join(d.dut_cmd)}"
        if d.dut_lib:
            return f"shared library: {d.lib_text()}"
        if d.external:
            return f"external DUT: {d.external}"
        return f"reference controller: {d.controller or self.reference.controller}"


#: which settings class each keyword of :func:`request_from_kwargs` belongs to
_TABLES = (RunSettings, DutChoice, ReferenceOptions)


def request_from_kwargs(condition: str | Condition, dut: str | list | tuple | None = None,
                        **kwargs: Any) -> RunRequest:
    """``hil.run("table1-1", dut="pid", duration_s=2.0)`` -> RunRequest.

    ``dut``: a reference controller name, or an argv list for your own DUT.
    Every other keyword is a setting of one of the tables (run settings, DUT
    choice, reference options) by its declared name; an unknown one is an error.
    """
    names = {cls: {s.name for s in settings.settings_of(cls)} for cls in _TABLES}
    values: dict[type, dict] = {cls: {} for cls in _TABLES}
    for key, value in kwargs.items():
        owner = next((cls for cls in _TABLES if key in names[cls]), None)
        if owner is None:
            known = sorted(set().union(*names.values()))
            raise ConfigError(f"hil.run: unknown setting {key!r}; known: {', '.join(known)}")
        values[owner][key] = value
    if isinstance(dut, str):
        values[DutChoice].setdefault("controller", dut)
    elif dut is not None:
        values[DutChoice]["dut_cmd"] = tuple(dut)
    if "controller" in values[DutChoice] and "controller" not in values[ReferenceOptions]:
        values[ReferenceOptions]["controller"] = values[DutChoice]["controller"]
    cond_obj = condition if isinstance(condition, Condition) else None
    run_values = dict(values[RunSettings])
    run_values["condition"] = condition.id if cond_obj is not None else condition
    if isinstance(run_values.get("bus"), Mapping):
        run_values["bus"] = BusConfig(**run_values["bus"])
    return RunRequest(settings=RunSettings(**run_values), dut=DutChoice(**values[DutChoice]),
                      reference=ReferenceOptions(**values[ReferenceOptions]) if values[ReferenceOptions]
                      else ReferenceOptions(), condition=cond_obj)


@dataclass(frozen=True)
class ResolvedRun:
    """A request checked and resolved: the condition as played, faults, limits, bus, bounds."""

    request: RunRequest
    condition: Condition
    faults: list[dict]
    fault_schedule: FaultSchedule
    limits: tuple
    bus: BusConfig
    wall_timeout_s: float

    @property
    def settings(self) -> RunSettings:
        return self.request.settings

    @property
    def dut(self) -> DutChoice:
        return self.request.dut

    def emulator_spec(self, run_dir: str = "", progress: bool = True) -> EmulatorSpec:
        """The ``spec.json`` the emulator of this run reads (its settings, the condition as played, faults)."""
        return EmulatorSpec(run_dir=str(run_dir), settings={**self.settings.emulator_part(),
                                                              "bus": settings.to_mapping(self.bus)},
                            condition=self.condition.as_dict(), faults=self.faults, progress=progress)


def _check_bus(bus: BusConfig) -> BusConfig:
    if bus.interface == "socketcan" and not afcan_available():
        raise ConfigError("bus interface 'socketcan': this kernel has no SocketCAN (AF_CAN); use the default "
                          "udp_multicast bus, or a machine with vcan/can (README, 'Real CAN')")
    return bus.resolved()


def wall_timeout_s(s: RunSettings, condition: Condition) -> float:
    """The bound on the whole run: start-up, the run (lockstep may be slower than real time on a loaded
    machine), the recording's close and the DUT's exit."""
    if s.wall_timeout_s is not None:
        return s.wall_timeout_s
    return s.startup_timeout_s + 120.0 + 10.0 * condition.duration_s + s.dut_exit_grace_s + 2 * s.stop_timeout_s


#: the most steps one run may have: the emulator keeps a log of about 140 bytes per step in memory
#: (1e7 steps: 2.8 h at 1 kHz, about 1.4 GB)
MAX_RUN_STEPS = 10_000_000


def resolve(req: RunRequest) -> ResolvedRun:
    """Check everything about ``req``; ConfigError (naming the file, key or value) otherwise.

    The emulator's own checks run here too (:func:`plant_emulator.session.prepare` on
    the very ``spec.json`` it will read), so a value the emulator would refuse is
    refused before the run directory is made and the DUT is started.
    """
    s, dut = req.settings, req.dut
    if req.condition is None and not s.condition:
        raise ConfigError("no condition given (--condition ID; see `hil conditions`)")
    cond = resolve_condition(req.condition or s.condition, s.conditions_file, duration_s=s.duration_s, seed=s.seed)
    if cond.duration_s <= cond.settle_s:
        raise ConfigError(f"duration_s = {cond.duration_s:g} must exceed condition {cond.id!r}'s settle_s = "
                          f"{cond.settle_s:g} (the metrics window starts there)")
    n_steps = cond.duration_s / s.period_s
    if not (1 <= n_steps <= MAX_RUN_STEPS) or not math.isfinite(n_steps):
        raise ConfigError(f"duration_s / period_s = {cond.duration_s:g} s / {s.period_s:g} s = {n_steps:.4g} steps; "
                          f"a run may have 1 to {MAX_RUN_STEPS:.0e} steps (the emulator logs every step in memory)")
    faults = list(cond.faults) + [dict(f) for f in s.faults]
    where = f"condition {cond.id}" + (f" (file {cond.source})" if cond.source else "")
    schedule = parse_faults(faults, s.period_s, where)
    lims = limits_mod.run_limits(cond.limits, s.limit)
    _check_cpu(s.cpu)
    from hil.placement import check_cpu_list

    check_cpu_list(dut.dut_cpu)
    if dut.dut_lib is not None and not Path(dut.dut_lib).is_file():
        raise ConfigError(f"--dut-lib {dut.dut_lib}: no such file")
    if dut.external is None and dut.dut_cmd is None and dut.dut_lib is None:
        from dut_adapters.reference.control import CONTROLLERS
        from dut_adapters.reference.nominal import load_nominal_params

        ctrl = dut.controller or req.reference.controller
        if ctrl not in CONTROLLERS:
            raise ConfigError(f"controller {ctrl!r}: expected one of {', '.join(CONTROLLERS)} (or give dut_cmd)")
        load_nominal_params(req.reference.nominal, dict(req.reference.nominal_set) or None)
    elif dut.dut_cmd is not None:
        from dut_adapters.launch.registry import adapter_names

        if dut.dut_adapter not in adapter_names():
            raise ConfigError(f"DUT adapter {dut.dut_adapter!r}: expected one of {', '.join(adapter_names())}")
    bus = _check_bus(s.bus)
    resolved = ResolvedRun(request=req, condition=cond, faults=faults, fault_schedule=schedule, limits=lims,
                           bus=bus, wall_timeout_s=wall_timeout_s(s, cond))
    from plant_emulator.session import prepare

    prepare(resolved.emulator_spec())  # the emulator's checks: settings as it reads them, parameters, faults
    return resolved


def _check_cpu(cpu: str) -> None:
    """``cpu``: auto, none, or the index of a CPU this process may run on."""
    if cpu in ("auto", "none"):
        return
    allowed = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else list(range(os.cpu_count() or 1))
    if not cpu.isdigit() or int(cpu) not in allowed:
        raise ConfigError(f"cpu = {cpu!r}: expected auto, none, or a CPU index this process may use "
                          f"({', '.join(map(str, allowed))})")


def reference_dut_argv(r: ResolvedRun) -> list[str]:
    """The reference DUT's argv for this run (busy-polls in lockstep unless told otherwise).  In realtime the
    harness places and schedules it as it does any DUT (:mod:`hil.placement`), so it asks for no priority."""
    from dut_adapters.reference import reference_argv

    s, dut = r.settings, r.dut
    poll = dut.dut_poll if dut.dut_poll is not None else s.mode == "lockstep"
    # realtime: a blocking receive bounded by the next heartbeat (measured against waking every 0.2 ms and
    # against spinning, which the kernel's RT throttle punishes at SCHED_FIFO: docs/timing.md)
    runtime = RuntimeOptions(poll=bool(poll), select_timeout_s=REALTIME_SELECT_TIMEOUT_S if s.mode == "realtime"
                             else RuntimeOptions.select_timeout_s)
    ref = r.request.reference
    if dut.controller and dut.controller != ref.controller:
        ref = replace(ref, controller=dut.controller)
    return reference_argv(ref, runtime)
