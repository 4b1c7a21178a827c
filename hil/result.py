"""``result.json``: the :class:`~hil_shared.documents.RunResult` built from the run's documents, and its summary text."""

from __future__ import annotations

from datetime import datetime, timezone
from typing import Any, Mapping

from hil_shared import settings
from hil_shared.documents import DutInfo, DutReport, EmulatorSummary, ForceWindow, RunResult, versions
from hil import verdict
from hil.spec import ResolvedRun
from hil_shared.rundir import RunDir

#: the frame counters summarised per side
FRAME_SUMMARY_KEYS = ("sent", "received", "lost", "repeated", "stale", "corrupt", "bad_length",
                      "unknown_id", "extended_id", "remote", "error_frame", "fd_frame", "undecodable",
                      "send_errors", "kernel_rx_drops", "foreign")


def frame_summary(side: Mapping[str, Any] | None) -> dict[str, int] | None:
    """Totals of one side's frame counts (None when the side reported nothing)."""
    if not isinstance(side, Mapping) or not side:
        return None
    out = {}
    for k in FRAME_SUMMARY_KEYS:
        v = side.get(k)
        out[k] = int(v) if isinstance(v, int) and not isinstance(v, bool) else 0
    return out


def per_message(side: Mapping[str, Any] | None) -> dict[str, dict]:
    per = side.get("by_message") if isinstance(side, Mapping) else None
    return {k: dict(v) for k, v in per.items() if isinstance(v, Mapping)} if isinstance(per, Mapping) else {}


def build(r: ResolvedRun, rd: RunDir, summary: EmulatorSummary | None, summary_problem: str | None,
          dut: DutInfo, report: DutReport | None, sup: verdict.Supervision, started_at: str,
          run_wall_s: float) -> RunResult:
    """The run's result: measurements judged, outcome decided, every figure carried over."""
    v = verdict.evaluate(summary, summary_problem, report, r.limits, sup)
    outcome, code, reason, failure, measurements = v.outcome, v.reason_code, v.reason, v.failure, v.measurements
    s = r.settings
    emu = summary if summary is not None else EmulatorSummary(ok=False)
    timing = emu.timing.__dict__.copy() if emu.timing is not None else {"period_s": s.period_s}
    timing.update(wall_s=emu.wall_s, realtime_factor=emu.realtime_factor, run_wall_s=run_wall_s,
                  dut_step_cost_us=((report.timing or {}).get("step_cost_us") if report else None),
                  dut_realtime_measures=report.realtime_measures if report else None)
    if sup.dut_placement is not None:
        timing["dut_placement"] = sup.dut_placement
    if sup.dut_exit_seen_ns is not None:
        timing["dut_exit"] = dut_exit_timing(sup, summary)
    rep_frames = report.frames if report is not None else None
    return RunResult(
        outcome=outcome, exit_code=verdict.exit_code(outcome, code), run_dir=str(rd.path), condition=r.condition.id,
        reason_code=code, reason=reason, measurements=measurements, failure=failure,
        created_at=datetime.now(timezone.utc).isoformat(timespec="milliseconds"), started_at=started_at,
        condition_detail=r.condition.as_dict(), mode=s.mode,
        duration_s=emu.duration_s if emu.duration_s is not None else r.condition.duration_s,
        period_s=s.period_s, seed=r.condition.seed, dut=dut,
        force_window=ForceWindow(samples=emu.force_error.samples, nonfinite=emu.force_error.nonfinite,
                                 window_from_s=emu.force_error.window_from_s), steps=emu.steps,
        safe_stop=emu.safe_stop, timing=timing,
        frames={"plant": frame_summary(emu.frames), "dut": frame_summary(rep_frames),
                "plant_per_message": per_message(emu.frames), "dut_per_message": per_message(rep_frames)},
        actuators=emu.actuators,
        faults=_faults(emu, r.faults), response=emu.response,
        emulator={"exit_code": sup.emulator_exit, "started": sup.emulator_started, "ok": emu.ok if summary is not None else None,
                  "error": emu.error, "problem": summary_problem, "events": emu.events},
        bus={"interface": r.bus.interface, "channel": r.bus.channel, "port": r.bus.port, "bitrate": r.bus.bitrate},
        settings={"run": settings.to_mapping(s), "dut": settings.to_mapping(r.dut),
                  "reference": settings.to_mapping(r.request.reference),
                  "limits": [lim.text() for lim in r.limits]},
        notes=list(sup.notes), undeclared_environment=dict(sup.undeclared_environment), versions=versions(),
        files=rd.existing())


def dut_exit_timing(sup: verdict.Supervision, summary: EmulatorSummary | None) -> dict[str, Any]:
    """How fast a DUT that ended early was seen and the run stopped (``result.json`` ``timing.dut_exit``).

    ``seen_after_start_s``: when the harness saw the exit (its pidfd woke it), from the run's start;
    ``emulator_told_after_s``: from that moment to the signal to the emulator; ``run_stopped_after_s``: to the
    emulator's safe stop (its event, on the same CLOCK_MONOTONIC; None when it left no such event, e.g. it
    was killed before it could arm its signals), ``stop_step`` that stop's step; ``emulator_ended_after_s``:
    to the emulator's exit (recording closed, summary written).
    """
    seen = sup.dut_exit_seen_ns

    def after(ns: int | None) -> float | None:
        return None if ns is None or seen is None else round((ns - seen) * 1e-9, 6)
    stopped_ns = stop_step = None
    t0 = summary.timing.t0_ns if summary is not None and summary.timing is not None else None
    if t0 is not None:
        for e in summary.events:
            if isinstance(e, Mapping) and e.get("kind") == "safe_stop" and isinstance(e.get("t_ns"), int):
                stopped_ns, stop_step = t0 + e["t_ns"], e.get("step")
                break
    return {"seen_after_start_s": sup.dut_ended_wall_s, "emulator_told_after_s": after(sup.emulator_told_ns),
            "run_stopped_after_s": after(stopped_ns), "stop_step": stop_step,
            "emulator_ended_after_s": after(sup.emulator_ended_ns)}


def _faults(emu: EmulatorSummary, scheduled: list[dict]) -> dict:
    """The injected faults as scheduled and as the emulator applied them, with its fault events."""
    f = emu.faults if isinstance(emu.faults, Mapping) else {}
    events = [e for e in emu.events if isinstance(e, Mapping) and e.get("kind") in ("fault", "fault_end")]
    return {"scheduled": f.get("scheduled", scheduled), "events": events, "bus_counts": f.get("bus_counts", {}),
            "suppressed_setpoint_steps": f.get("suppressed_setpoint_steps", 0)}


def _fmt(value: Any, fmt: str = "{:.1f}") -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return fmt.format(value)
    return str(value)


def summary_table(res: RunResult) -> str:
    """The human summary of one result: figures, then the measurements (failing ones first), then the verdict."""
    t = res.timing or {}
    lat = t.get("lateness_us") or {}
    cl = t.get("command_latency_us") or {}
    fp = res.frames.get("plant") or {}
    fd = res.frames.get("dut") or {}
    dut = res.dut
    dut_cmd = dut.controller or " ".join(dut.argv or []) or dut.adapter
    rows = [
        ("condition", res.condition),
        ("DUT", f"{dut.name or dut.label or '-'} {dut.firmware_version or ''}".strip()),
        ("DUT command", dut_cmd),
        ("mode", res.mode),
        ("duration", f"{_fmt(res.duration_s, '{:.3f}')} s simulated"),
        ("steps done / answered", f"{_fmt(res.steps.done)} / {_fmt(res.steps.answered)}"),
        ("command latency p50/p99", f"{_fmt(cl.get('p50'))} / {_fmt(cl.get('p99'))} us"),
    ]
    if res.mode == "realtime":
        rows.append(("tick lateness p50/p99/max",
                     f"{_fmt(lat.get('p50'))} / {_fmt(lat.get('p99'))} / {_fmt(lat.get('max'))} us"))
        rows.append(("overruns / missed commands", f"{_fmt(t.get('overruns'))} / {_fmt(t.get('missed_commands'))}"))
    rows += [
        ("realtime factor", _fmt(t.get("realtime_factor"), "{:.2f}")),
        ("frames plant sent/recv", f"{_fmt(fp.get('sent'))} / {_fmt(fp.get('received'))}"),
        ("frames DUT sent/recv", f"{_fmt(fd.get('sent'))} / {_fmt(fd.get('received'))}"),
        ("lost / stale / corrupt",
         f"plant {_fmt(fp.get('lost'))}/{_fmt(fp.get('stale'))}/{_fmt(fp.get('corrupt'))}, "
         f"DUT {_fmt(fd.get('lost'))}/{_fmt(fd.get('stale'))}/{_fmt(fd.get('corrupt'))}"),
        ("DUT pid / exit", f"{_fmt(dut.pid)} / "
                           f"{_fmt(dut.exit_code) if dut.signal is None else 'signal ' + str(dut.signal)}"),
    ]
    width = max(len(k) for k, _ in rows)
    lines = [f"  {k:<{width}}  {v}" for k, v in rows]
    judged = sorted((m for m in res.measurements if m.limit is not None or m.value is not None),
                    key=lambda m: {"fail": 0, "skip": 1, "pass": 2}[m.outcome])
    if judged:
        lines.append("  measurements:")
        w = max(len(m.name) for m in judged)
        for m in judged:
            value = "-" if m.value is None else (f"{m.value:.4g}" if isinstance(m.value, float) else str(m.value))
            limit = f"limit {m.limit}" if m.limit else "(recorded)"
            mark = {"fail": "FAIL", "skip": "skip", "pass": "ok"}[m.outcome] if m.limit else ""
            lines.append(f"    {m.name:<{w}}  {value:>10} {m.unit:<3} {limit:<16} {mark}".rstrip())
    return "\n".join(lines)


def verdict_line(res: RunResult) -> str:
    """The last line ``hil run`` prints: the outcome and, when not pass, why."""
    if res.outcome == "pass":
        n = sum(1 for m in res.measurements if m.limit is not None)
        return f"PASS: {res.condition} {res.dut.label or ''}: all {n} limits met".replace("  ", " ")
    return f"{res.outcome.upper()}: {res.condition} {res.dut.label or ''}: {res.reason}".replace("  ", " ")
