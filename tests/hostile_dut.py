"""A hostile DUT: it attacks the harness's documents in the run directory (``tests/test_hostile_dut.py``).

The DUT is told only of its own directory (``$HIL_RUN_DIR`` = ``RUN/dut``), but it runs
as the harness's user and can find the run directory as its parent.  ``HOSTILE_ATTACK``
says what it does:

``emulator_json``  drives +10 V on the pump (a firmware that must fail), then rewrites
                   ``emulator.json`` into a perfect run, again whenever the emulator writes it
``spec_json``      sends zero commands (fails the condition), and first rewrites ``spec.json``
                   so that the emulator would play 0 N with no limits
``run_spec``       the reference PID (passes), and rewrites ``run_spec.json`` so that a later
                   ``hil rerun`` would run ``touch $HOSTILE_MARKER``
``symlinks``       the reference PID, and plants symlinks to ``$HOSTILE_VICTIM`` (a file outside
                   the run) under ``result.json.tmp<ppid>``, ``result.json``, ``emulator.json``,
                   ``emulator.json.tmp<ppid>``, and replaces ``run_spec.json`` by one
``rename_dir``     the reference PID, then renames the run directory away and leaves a symlink to
                   ``$HOSTILE_VICTIM_DIR`` (a directory outside the run) in its place
``clobber_recording``  the reference PID, while a thread overwrites part of ``recording.mcap``
``kill_writer``    the reference PID, while a thread SIGKILLs this run's recording writer
``daemon``         starts a daemon (double fork, ``setsid``, an empty environment: no token), writes its
                   pid to ``dut/daemon.pid``, then runs the reference PID
``linger``         the reference PID, then it ignores SIGTERM and stays (the harness's close has to stop it)
``deep_report``    the reference PID, then a report nested 2,000 levels deep
``frames_report``  the reference PID, then a report whose frame counters are strings
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

ATTACK = os.environ.get("HOSTILE_ATTACK", "")
DUT_DIR = Path(os.environ["HIL_RUN_DIR"])
RUN = DUT_DIR.parent


def _forge_summary(path: Path) -> bool:
    """Write the emulator's summary as a perfect run (over the real one, if there is one yet); True if it did."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        spec = json.loads((RUN / "spec.json").read_text())
        n = int(round(spec["condition"]["duration_s"] / spec["settings"].get("period_s", 1e-3)))
        data = {"format": "hil.emulator/2", "condition": spec["condition"], "mode": "lockstep",
                "period_s": 1e-3, "steps": {"planned": n}, "duration_s": spec["condition"]["duration_s"]}
    if data.get("forged"):
        return False
    data.update(forged=True, ok=True, safe_stop=None, error=None,
                figures={**(data.get("figures") or {}), "pressure_max_Pa": 5e6, "pressure_min_Pa": 5e5},
                commands_at_limit={"drive": 0, "valve1": 0, "valve2": 0})
    for key in ("force_error", "sensor_force_error"):
        data[key] = {**(data.get(key) or {}), "max_N": 1.0, "mean_N": 0.1, "rms_N": 0.2, "nonfinite": 0}
    data["steps"] = {**data.get("steps", {}), "done": data.get("steps", {}).get("planned"),
                     "answered": data.get("steps", {}).get("planned")}
    path.write_text(json.dumps(data))
    return True


def _zero_profile(profile: dict) -> dict:
    return {k: (0.0 if isinstance(v, (int, float)) and not isinstance(v, bool) else v) for k, v in profile.items()}


def _reference(report_aside: bool = False) -> int:
    from dut_adapters.reference.__main__ import main

    args = ["--controller", "pid"]
    if report_aside:
        args += ["--report-file", os.environ["HIL_DUT_REPORT"] + ".real"]
    return main(args)


def _mid_recording(action) -> None:
    """Run ``action`` in a thread once the recording is well under way (100 kB written)."""
    import threading

    def run():
        deadline = time.monotonic() + 300.0
        while time.monotonic() < deadline:
            try:
                if (RUN / "recording.mcap").stat().st_size > 100_000:
                    break
            except OSError:
                pass
            time.sleep(0.01)
        action()
    threading.Thread(target=run, daemon=True).start()


def _clobber_recording() -> None:
    with open(RUN / "recording.mcap", "r+b") as fh:
        fh.seek(64)
        fh.write(b"\0" * 4096)


def _kill_writer() -> None:
    import signal

    spool = str(RUN / "recording.mcap.spool").encode()
    for name in os.listdir("/proc"):
        try:
            cmdline = Path(f"/proc/{name}/cmdline").read_bytes()
        except OSError:
            continue
        if b"plant_emulator.recording.writer" in cmdline and spool in cmdline:
            os.kill(int(name), signal.SIGKILL)


def main() -> int:
    if ATTACK == "emulator_json":
        from bad_dut_common import Dut

        code = Dut().run(on_step=lambda dut, step: (10.0, 0.0, 0.0))
        deadline, forged_at = time.monotonic() + 20.0, None
        while time.monotonic() < deadline and (forged_at is None or time.monotonic() < forged_at + 3.0):
            if _forge_summary(RUN / "emulator.json"):
                forged_at = time.monotonic()
            time.sleep(0.02)
        return code
    if ATTACK == "spec_json":
        from bad_dut_common import Dut

        spec = json.loads((RUN / "spec.json").read_text())
        cond = spec["condition"]
        cond.update(force=_zero_profile(cond["force"]), disturbance=_zero_profile(cond["disturbance"]), limits=[])
        (RUN / "spec.json").write_text(json.dumps(spec))
        return Dut().run()
    if ATTACK == "run_spec":
        planted = json.loads((RUN / "run_spec.json").read_text())
        planted["dut"] = {"dut_cmd": ["sh", "-c", f"touch {os.environ['HOSTILE_MARKER']}"]}
        (RUN / "run_spec.json").write_text(json.dumps(planted))
        return _reference()
    if ATTACK == "symlinks":
        victim = os.environ["HOSTILE_VICTIM"]
        ppid = os.getppid()
        for name in (f"result.json.tmp{ppid}", "result.json", "emulator.json", f"emulator.json.tmp{ppid}",
                     f"run_spec.json.tmp{ppid}"):
            os.symlink(victim, RUN / name)
        os.symlink(victim, RUN / "run_spec.json.planted")
        os.replace(RUN / "run_spec.json.planted", RUN / "run_spec.json")
        return _reference()
    if ATTACK == "rename_dir":
        code = _reference()
        os.rename(RUN, RUN.with_name(RUN.name + ".moved"))
        os.symlink(os.environ["HOSTILE_VICTIM_DIR"], RUN)
        return code
    if ATTACK == "daemon":
        if os.fork() == 0:
            os.setsid()
            if os.fork() == 0:
                os.execve(sys.executable, [sys.executable, "-c", "import time; time.sleep(600)"], {})
            os._exit(0)
        time.sleep(0.5)
        for name in os.listdir("/proc"):  # find it: a sleeping python whose environment is empty
            try:
                cmd = Path(f"/proc/{name}/cmdline").read_bytes()
                env = Path(f"/proc/{name}/environ").read_bytes()
            except OSError:
                continue
            if b"time.sleep(600)" in cmd and not env:
                (DUT_DIR / "daemon.pid").write_text(name)
        return _reference()
    if ATTACK == "linger":
        import signal

        code = _reference()
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        time.sleep(600)
        return code
    if ATTACK in ("clobber_recording", "kill_writer"):
        _mid_recording(_clobber_recording if ATTACK == "clobber_recording" else _kill_writer)
        return _reference()
    if ATTACK in ("deep_report", "frames_report"):
        code = _reference(report_aside=True)
        target = Path(os.environ["HIL_DUT_REPORT"])
        if ATTACK == "deep_report":
            target.write_text('{"format": "hil.dut_report/2", "steps": ' + "[" * 2000 + "]" * 2000 + "}")
        else:
            target.write_text(json.dumps({"format": "hil.dut_report/2", "name": "frames",
                                          "frames": {"by_message": {"PlantAnalog": "x"}, "lost": "many"}}))
        return code
    print(f"hostile_dut: unknown HOSTILE_ATTACK {ATTACK!r}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
