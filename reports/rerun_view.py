"""Rerun ``.rrd`` files made from a run directory's ``recording.mcap``, for triage.

:func:`make_rrd` converts one recording with column sends (one ``send_columns``
per entity, never a log call per sample) and a default blueprint that puts side
by side: force reference vs force, force error, chamber pressures, piston and
loading-cylinder positions, the three commands, tick lateness, and the event log.
:func:`view` makes the file and opens the viewer when there is a display.

Every entity is on two timelines: ``time``, the recording's one time base in
seconds (the MCAP log time: simulated time in lockstep, the run clock in
realtime; frames and events sit where the recording put them), and ``step``.

Entities:

==========================  ===============================================
``/force/ref``, ``/force/actual``   F_ref (setpoint) and true force F, N
``/force/error``            F_ref - F, N
``/pressure/p1``, ``p2``    true chamber pressures, bar (and ``p1_ref`` /
                            ``p2_ref`` when the recording has them)
``/position/x_p``           piston position, mm
``/position/x_L``, ``x_L_ref``  loading-cylinder position and its reference, mm
``/command/drive_V`` ...    drive and valve commands as applied, V
``/timing/lateness_us``     tick lateness, us (``/timing/overrun`` 0/1)
``/sensors/<name>``         sensor values as sent (mV, rpm)
``/truth/<name>``           every other true plant value, SI units, as a
                            min/max envelope (below)
``/events``                 text log of events; ``/can/anomalies`` text log of
                            frames whose status is not ``ok``
==========================  ===============================================

Size: the signals a person reads sample by sample (force, pressures, positions,
commands, sensors as sent, lateness) keep every step; the other plant states
(``/truth/<name>``, ~50-90 series) keep, per bucket of :data:`ENVELOPE_STEPS`
steps, only the samples where the series is lowest and highest (plus its first
and last sample), each at its own step and time: a plot zoomed out to the whole
run draws the same band, every peak is there with its exact value, and the file
shrinks about three-fold.  Every event and every anomalous frame is kept.  The
file says so in its recording properties (``/__properties/downsampling``);
``envelope_steps=None`` writes every sample of every series.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import uuid
from pathlib import Path
from typing import Sequence

import numpy as np

from hil_shared.errors import RecordingError
from hil_shared.recording import Recording, read_recording
from hil_shared.rundir import RunDir

__all__ = ["make_rrd", "make_overlay_rrd", "log_recording", "blueprint", "view", "pick_truth_columns", "has_display",
           "envelope_rows", "send_downsampling", "APPLICATION_ID", "ENVELOPE_STEPS"]

APPLICATION_ID = "pcds_hil"
#: ``/truth/<name>`` series keep their lowest and highest sample of every bucket of this many steps
#: (10 ms at 1 kHz: finer than a pixel of a whole 7 s run on a 1400-pixel wide plot)
ENVELOPE_STEPS = 10

#: the timeline every entity is on: the recording's one time base in seconds (simulated time in
#: lockstep, the emulator's run clock in realtime), the MCAP log time of each message
TIMELINE = "time"

#: How truth column names are recognised (first match wins), so the emulator may
#: name them ``force_N``, ``F_N``, ``p1_Pa``, ``x_p_m``, ``x_L_m`` etc.
_TRUTH_PATTERNS: dict[str, Sequence[str]] = {
    "force": (r"^force_N$", r"^F_N$", r"^F$", r"^force(_meas)?(_N)?$", r"^F_(out|load|cyl)_N$"),
    "p1": (r"^p1_Pa$", r"^p_?1(_Pa)?$", r"^p1_bar$"),
    "p2": (r"^p2_Pa$", r"^p_?2(_Pa)?$", r"^p2_bar$"),
    "p1_ref": (r"^p1_ref(_Pa)?$", r"^p1_ref_bar$"),
    "p2_ref": (r"^p2_ref(_Pa)?$", r"^p2_ref_bar$"),
    "x_p": (r"^piston_position_m$", r"^x_p(_m)?$", r"^xp(_m)?$", r"^x_piston(_m)?$", r"^x(_m)?$"),
    "x_L": (r"^load_position_m$", r"^x_L(_m)?$", r"^xL(_m)?$", r"^x_load(_m)?$"),
}


def pick_truth_columns(names: Sequence[str]) -> dict[str, str]:
    """Map roles (force, p1, p2, p1_ref, p2_ref, x_p, x_L) to truth column names."""
    out: dict[str, str] = {}
    for role, patterns in _TRUTH_PATTERNS.items():
        for pat in patterns:
            hit = next((n for n in names if re.match(pat, n) and n not in out.values()), None)
            if hit is not None:
                out[role] = hit
                break
    return out


def _pressure_scale(name: str) -> float:
    return 1.0 if name.endswith("_bar") else 1e-5  # Pa -> bar


def _period_s(rec: Recording) -> float:
    for key in ("period_s", "control_period_s", "dt_s"):
        v = rec.metadata.get(key)
        if isinstance(v, (int, float)) and v > 0:
            return float(v)
    t, s = rec.truth["t_s"], rec.truth["step"]
    if len(t) > 1 and s[-1] != s[0]:
        return float((t[-1] - t[0]) / (s[-1] - s[0]))
    return 1e-3


def _time_base_ns(rec: Recording, t_ns: np.ndarray) -> np.ndarray:
    """Frame/event times on the recording's one time base (format-1 files: wall times mapped via the ticks)."""
    t_ns = np.asarray(t_ns, dtype=np.int64)
    if rec.time_base != "mixed":
        return t_ns
    ticks = rec.ticks
    if ticks.n_rows >= 2:
        order = np.argsort(ticks["actual_ns"], kind="stable")
        return np.round(np.interp(t_ns.astype(np.float64), ticks["actual_ns"][order].astype(np.float64),
                                  ticks["log_ns"][order].astype(np.float64))).astype(np.int64)
    return t_ns


def _step_of(rec: Recording, log_ns: np.ndarray, period: float) -> np.ndarray:
    """The step whose time (on the time base) is the last one not after ``log_ns``."""
    tk = rec.ticks
    if tk.n_rows:
        order = np.argsort(tk["log_ns"], kind="stable")
        i = np.searchsorted(tk["log_ns"][order], log_ns, side="right") - 1
        return np.where(i >= 0, tk["step"][order][np.maximum(i, 0)], 0)
    return np.floor(np.asarray(log_ns) * 1e-9 / period).astype(np.int64)


def make_rrd(run_dir: str | os.PathLike, out: str | os.PathLike | None = None, *,
             envelope_steps: int | None = ENVELOPE_STEPS) -> Path:
    """Write ``run_dir/recording.rrd`` (or ``out``) from ``run_dir/recording.mcap``; return its path.

    ``envelope_steps``: the bucket of the ``/truth/<name>`` envelopes (None: every sample).
    Raises :class:`RecordingError` when the run directory has no readable
    recording.  A truncated recording is converted up to where it ends, and the
    truncation is logged to ``/events``.
    """
    import rerun as rr

    run_dir = Path(run_dir)
    mcap = RunDir(run_dir).recording
    if not mcap.is_file():
        raise RecordingError(f"make_rrd: no recording.mcap in {str(run_dir)!r}")
    rec = read_recording(mcap)
    out = Path(out) if out is not None else RunDir(run_dir).rerun
    tmp = out.with_name(out.name + ".part")

    stream = rr.RecordingStream(application_id=APPLICATION_ID,
                                recording_id=uuid.uuid5(uuid.NAMESPACE_URL, str(run_dir.resolve())))
    stream.save(tmp, default_blueprint=_blueprint(rec))
    send_downsampling(stream, envelope_steps)
    log_recording(stream, rec, envelope_steps=envelope_steps)
    stream.flush()
    stream.disconnect()
    os.replace(tmp, out)
    return out


def make_overlay_rrd(runs: Sequence[tuple[str, str | os.PathLike]], out: str | os.PathLike, *,
                     envelope_steps: int | None = ENVELOPE_STEPS) -> Path:
    """One ``.rrd`` with several runs overlaid: run ``label`` under ``/label/...``, and a blueprint
    whose views put the same signal of every run in one plot (force, error, pressures, commands, x_L).
    """
    import rerun as rr

    recs = []
    for label, run_dir in runs:
        mcap = RunDir(run_dir).recording
        if not mcap.is_file():
            raise RecordingError(f"overlay: no recording.mcap in {str(run_dir)!r}")
        recs.append((_entity_name(label), read_recording(mcap)))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    stream = rr.RecordingStream(application_id=APPLICATION_ID,
                                recording_id=uuid.uuid5(uuid.NAMESPACE_URL, "overlay:" + "|".join(
                                    str(Path(d).resolve()) for _, d in runs)))
    stream.save(tmp, default_blueprint=_overlay_blueprint([name for name, _ in recs]))
    send_downsampling(stream, envelope_steps)
    for name, rec in recs:
        log_recording(stream, rec, prefix=f"{name}/", run_label=name, envelope_steps=envelope_steps)
    stream.flush()
    stream.disconnect()
    os.replace(tmp, out)
    return out


def _entity_name(label: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "_", label).strip("_") or "run"


def _overlay_blueprint(names: Sequence[str]):
    import rerun.blueprint as rrb

    def view(title: str, *paths: str) -> "rrb.TimeSeriesView":
        return rrb.TimeSeriesView(origin="/", name=title,
                                  contents=[f"+ /{n}/{p}" for n in names for p in paths])

    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Grid(
                view("Force reference vs force", "force/ref", "force/actual"),
                view("Force error F_ref - F", "force/error"),
                view("Chamber pressures [bar]", "pressure/**"),
                view("Commands as applied [V]", "command/**"),
                view("Loading cylinder x_L [mm]", "position/x_L", "position/x_L_ref"),
                view("Piston position [mm]", "position/x_p"),
                grid_columns=2, name=" vs ".join(names),
            ),
            rrb.Tabs(*[rrb.TextLogView(origin=f"/{n}/events", name=f"Events {n}") for n in names]),
            row_shares=[4, 1],
        ),
        collapse_panels=False,
    )


def envelope_rows(steps: np.ndarray, values: np.ndarray, bucket_steps: int) -> np.ndarray:
    """Indices of the rows a min/max envelope keeps: per bucket of ``bucket_steps`` steps the lowest and
    the highest value (one row when they are equal; NaN counts as highest), plus the first and last row."""
    n = len(values)
    if n == 0:
        return np.arange(0)
    bucket = np.asarray(steps, dtype=np.int64) // bucket_steps
    order = np.lexsort((np.asarray(values, dtype=np.float64), bucket))  # by bucket, then by value
    cut = np.flatnonzero(np.diff(bucket[order])) + 1
    lo, hi = order[np.r_[0, cut]], order[np.r_[cut - 1, n - 1]]
    v = np.asarray(values)
    hi = np.where(v[lo] == v[hi], lo, hi)  # a flat bucket: one row
    return np.unique(np.r_[lo, hi, 0, n - 1])


def send_downsampling(stream, envelope_steps: int | None) -> None:
    """Record in the file's properties what was downsampled and how (``/__properties/downsampling``)."""
    import rerun as rr

    if envelope_steps is None:
        stream.send_property("downsampling", rr.AnyValues(method="none: every sample of every series"))
        return
    stream.send_property("downsampling", rr.AnyValues(
        method="min/max envelope: per bucket the lowest and highest sample, at their own step, plus the "
               "first and last sample",
        envelope_steps=envelope_steps, enveloped="truth/*, timing/overrun",
        every_sample="force/*, pressure/*, position/*, command/*, sensors/*, timing/lateness_us, "
                     "timing/command_latency_us, events, can/anomalies"))


def log_recording(stream, rec: Recording, prefix: str = "", run_label: str | None = None,
                  envelope_steps: int | None = None) -> None:
    """Log one recording's entities into ``stream``, under ``prefix`` (``"run_a/"``: entity paths per run).

    ``run_label`` labels the series (``"F [N] (run_a)"``) so two runs in one view tell apart.
    ``envelope_steps``: send ``/truth/<name>`` and ``/timing/overrun`` as min/max envelopes over buckets of
    this many steps (:func:`envelope_rows`); None (the live view) sends every sample.
    """
    import rerun as rr

    period = _period_s(rec)
    suffix = f" ({run_label})" if run_label else ""

    def scalars(entity: str, steps: np.ndarray, log_ns: np.ndarray, values: np.ndarray,
                label: str | None = None, envelope: bool = False) -> None:
        if len(values) == 0:
            return
        if label is not None:
            stream.log(entity, rr.SeriesLines(names=label + suffix), static=True)
        if envelope and envelope_steps is not None:
            keep = envelope_rows(steps, values, envelope_steps)
            steps, log_ns, values = np.asarray(steps)[keep], np.asarray(log_ns)[keep], np.asarray(values)[keep]
        stream.send_columns(
            entity,
            indexes=[rr.TimeColumn("step", sequence=np.asarray(steps, dtype=np.int64)),
                     rr.TimeColumn(TIMELINE, duration=np.asarray(log_ns, dtype=np.float64) * 1e-9)],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64)),
        )

    tr, sp, cm, se = rec.truth, rec.setpoint, rec.command, rec.sensors
    roles = pick_truth_columns(rec.truth_names)

    # force reference, force, force error
    scalars(f"{prefix}force/ref", sp["step"], sp["log_ns"], sp["force_ref_N"], "F_ref [N]")
    if "force" in roles:
        f = tr[roles["force"]]
        scalars(f"{prefix}force/actual", tr["step"], tr["log_ns"], f, "F [N]")
        common, i_sp, i_tr = np.intersect1d(sp["step"], tr["step"], assume_unique=True,
                                            return_indices=True)
        scalars(f"{prefix}force/error", common, tr["log_ns"][i_tr], sp["force_ref_N"][i_sp] - f[i_tr],
                "F_ref - F [N]")
    # pressures (bar)
    for role in ("p1", "p2", "p1_ref", "p2_ref"):
        if role in roles:
            name = roles[role]
            scalars(f"{prefix}pressure/{role}", tr["step"], tr["log_ns"], tr[name] * _pressure_scale(name),
                    f"{role} [bar]")
    # positions (mm)
    for role in ("x_p", "x_L"):
        if role in roles:
            scalars(f"{prefix}position/{role}", tr["step"], tr["log_ns"], tr[roles[role]] * 1e3, f"{role} [mm]")
    scalars(f"{prefix}position/x_L_ref", sp["step"], sp["log_ns"], sp["x_L_ref_m"] * 1e3, "x_L_ref [mm]")
    # commands
    for name in ("drive_V", "valve1_V", "valve2_V"):
        scalars(f"{prefix}command/{name}", cm["step"], cm["log_ns"], cm[name], f"{name[:-2]} [V]")
    if cm.n_rows and np.isfinite(cm["latency_us"]).any():
        scalars(f"{prefix}timing/command_latency_us", cm["step"], cm["log_ns"], cm["latency_us"],
                "command latency [us]")
    # timing
    tk = rec.ticks
    if tk.n_rows:
        t_tick = tk["log_ns"]
        scalars(f"{prefix}timing/lateness_us", tk["step"], t_tick, tk["lateness_ns"] * 1e-3, "lateness [us]")
        scalars(f"{prefix}timing/overrun", tk["step"], t_tick, tk["overrun"].astype(np.float64), "overrun",
                envelope=True)
    # sensors and the remaining truth columns
    for name in ("p1_mV", "p2_mV", "ptank_mV", "xL_mV", "motor_speed_rpm"):
        scalars(f"{prefix}sensors/{name}", se["step"], se["log_ns"], se[name], name)
    used = set(roles.values())
    for name in rec.truth_names:
        if name not in used:
            scalars(f"{prefix}truth/{name}", tr["step"], tr["log_ns"], tr[name], name, envelope=True)

    # events and anomalous frames as text logs
    texts, levels, times = [], [], []
    for ev in rec.events:
        texts.append(f"{ev.get('kind')}: {ev.get('detail')}")
        levels.append("WARN" if re.search(r"stop|fault|error|timeout", str(ev.get("kind")), re.I)
                      else "INFO")
        times.append(ev.get("t_ns", 0))
    if rec.truncated:
        texts.append(f"recording truncated: {rec.truncation}")
        levels.append("ERROR")
        times.append(int(rec.frames["t_ns"][-1]) if rec.frames.n_rows else 0)
    _text_log(stream, rr, f"{prefix}events", rec, np.asarray(times, dtype=np.int64), texts, levels, period)

    fr = rec.frames
    if fr.n_rows:
        bad = np.flatnonzero(fr["status"] != "ok")[:20000]
        if len(bad):
            texts = [f"{fr['direction'][i]} 0x{int(fr['arbitration_id'][i]):X} "
                     f"{fr['name'][i] or '?'}: {fr['status'][i]} data={bytes(fr['data'][i]).hex()}"
                     for i in bad]
            _text_log(stream, rr, f"{prefix}can/anomalies", rec, fr["t_ns"][bad], texts, ["WARN"] * len(bad), period)


def _text_log(stream, rr, entity: str, rec: Recording, t_ns: np.ndarray, texts: list[str],
              levels: list[str], period: float) -> None:
    if not texts:
        return
    log_ns = _time_base_ns(rec, t_ns)
    stream.send_columns(
        entity,
        indexes=[rr.TimeColumn("step", sequence=_step_of(rec, log_ns, period)),
                 rr.TimeColumn(TIMELINE, duration=log_ns.astype(np.float64) * 1e-9)],
        columns=rr.TextLog.columns(text=texts, level=levels),
    )


def _blueprint(rec: Recording):
    return blueprint(rec.metadata)


def blueprint(metadata: dict):
    """The default layout of a run's rerun view (the recorded ``.rrd`` and the live view share it)."""
    import rerun.blueprint as rrb

    md = metadata
    title = " / ".join(str(md[k]) for k in ("condition", "controller", "mode") if k in md) or "run"
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Grid(
                rrb.TimeSeriesView(origin="/force", name="Force reference vs force",
                                   contents=["+ /force/ref", "+ /force/actual"]),
                rrb.TimeSeriesView(origin="/force/error", name="Force error F_ref - F"),
                rrb.TimeSeriesView(origin="/pressure", name="Chamber pressures [bar]"),
                rrb.TimeSeriesView(origin="/position", name="Piston and loading cylinder [mm]"),
                rrb.TimeSeriesView(origin="/command", name="Commands as applied [V]"),
                rrb.TimeSeriesView(origin="/timing", name="Tick lateness [us]",
                                   contents=["+ /timing/lateness_us"]),
                grid_columns=2,
                name=title,
            ),
            rrb.Tabs(
                rrb.TextLogView(origin="/events", name="Events"),
                rrb.TextLogView(origin="/can", name="CAN anomalies"),
                rrb.TimeSeriesView(origin="/sensors", name="Sensors as sent"),
                rrb.TimeSeriesView(origin="/truth", name="Other plant states"),
            ),
            row_shares=[4, 1],
        ),
        collapse_panels=False,
    )


def has_display() -> bool:
    """Whether a viewer window can open here (macOS, Windows, or DISPLAY / WAYLAND_DISPLAY set)."""
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _rerun_command() -> list[str]:
    exe = shutil.which("rerun") or str(Path(sys.executable).with_name("rerun"))
    return [exe] if Path(exe).exists() else [sys.executable, "-m", "rerun"]


def view(run_dir: str | os.PathLike, open_viewer: bool | None = None) -> Path:
    """Make ``run_dir/recording.rrd`` and open it in the rerun viewer.

    ``open_viewer=None`` opens the viewer only when a display is present;
    otherwise (or with ``False``) the path and the command to open it are printed.
    """
    rrd = make_rrd(run_dir)
    if open_viewer is None:
        open_viewer = has_display()
    if open_viewer:
        subprocess.Popen([*_rerun_command(), str(rrd)], start_new_session=True)
        print(f"opened {rrd} in the rerun viewer")
    else:
        print(f"rerun recording: {rrd}\nopen it with:   rerun {rrd}")
    return rrd
