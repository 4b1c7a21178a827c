"""A warm emulator worker: imports and compiles the emulator once, then forks a fresh emulator process per run.

``python -m plant_emulator.worker --control-fd N`` is started by the harness (:mod:`hil.warm`)
with one end of a Unix socket pair as fd ``N``, the only way in.  It imports the emulator,
builds and steps a plant once (numba's compiled model loaded), says ``{"ready": true}``, and
then serves one request at a time: a run's environment (its token in it), working directory,
the harness's pid and three file descriptors (the run's stdin, stdout and stderr, made by the
harness exactly as for a fresh ``python -m plant_emulator``).  For each it forks twice: the middle process exits at
once, so the run's emulator is re-parented to the harness (a child subreaper) and the harness
waits for it, signals it and stops its process group as it would its own child.  The reply is
the emulator's pid.

The run itself (:func:`run_one`) is what ``python -m plant_emulator --spec - --progress
--summary-stdout`` does: the spec read from stdin, :func:`plant_emulator.session.prepare`,
:func:`plant_emulator.session.run` under a fresh :class:`~plant_emulator.stop_request.StopRequest`
(SIGTERM/SIGINT an operator stop, SIGUSR1 the DUT gone), the summary as the marked line on
stdout.  Every run is a process of its own, forked from a worker that never ran one, so
nothing a run (or the firmware it faced) did can reach the next: no state is carried over
to reset.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import sys
import time
import traceback

#: the largest request (its environment above all) the worker reads
MAX_REQUEST_BYTES = 1 << 20
#: how long a forked run waits to be re-parented to the harness after the middle process exited
ADOPTION_TIMEOUT_S = 10.0
#: the signals a run takes as stop requests: blocked across the fork, so that none is lost or default-handled
STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1)
#: the worker's process name (``/proc/PID/comm``, what ``ps -o comm`` and ``top`` show); its runs keep the usual one
WORKER_NAME = b"emulator-worker"
_PR_SET_NAME = 15


def _set_name(name: bytes) -> None:
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_NAME, ctypes.c_char_p(name[:15]), 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _own_name() -> bytes:
    try:
        with open("/proc/self/comm", "rb") as fh:
            return fh.read().strip()
    except OSError:
        return b"python"


def warm_up() -> None:
    """Import what a run imports and run the plant's compiled model once (numba's cache loaded or compiled)."""
    from plant_emulator import link, session  # noqa: F401
    from hil_shared.protocol.codec import default_protocol
    from plant_emulator.loop import lockstep  # noqa: F401
    from plant_emulator.model.params import load_plant_params
    from plant_emulator.model.plant import Plant
    from plant_emulator.recording import RunRecorder  # noqa: F401
    from hil_shared.bus import BusEndpoint  # noqa: F401

    default_protocol()
    plant = Plant(load_plant_params(None, None), 1e-3, 0)
    plant.step(0.0, 0.0, 0.0, 0.0)


def run_one(stop_request) -> int:
    """One run from the spec on stdin to the summary line on stdout; the exit code ``python -m plant_emulator``
    would give."""
    from hil_shared.channel import read_spec, summary_line
    from hil_shared.documents import EmulatorSpec, EmulatorSummary
    from hil_shared.errors import ConfigError
    from plant_emulator import session

    t_start = time.time()

    def publish(summary: EmulatorSummary) -> None:
        sys.stdout.flush()
        sys.stdout.buffer.write(summary_line(summary.to_json()))
        sys.stdout.buffer.flush()

    def failed(code: str, text: str, exit_code: int, tb: str | None = None) -> int:
        print(f"plant_emulator: {code.replace('_', ' ')}: {text}" + (f"\n{tb}" if tb else ""), file=sys.stderr)
        publish(EmulatorSummary(ok=False, error={"code": code, "text": text, "traceback": tb},
                                wall_s=time.time() - t_start, pid=os.getpid()))
        return exit_code

    try:
        data, problem = read_spec()
        if problem is not None:
            raise ConfigError(problem)
        spec = EmulatorSpec.parse(data, "spec (stdin)")
        spec.progress = True  # the harness reads the progress lines
        prep = session.prepare(spec)
        code, summary = session.run(prep, stop_request)
    except ConfigError as err:
        return failed("config_error", str(err), session.EXIT_CONFIG)
    except BaseException as err:  # noqa: BLE001 - always a summary
        return failed("internal_error", f"{type(err).__name__}: {err}", session.EXIT_INTERNAL,
                      traceback.format_exc())
    publish(summary)
    if code != session.EXIT_OK:
        print(f"plant_emulator: run ended early: {summary.stop_code}: {summary.stop_text}", file=sys.stderr)
    return code


def _become_the_run(request: dict, fds: list[int], mask, name: bytes) -> None:
    """In the forked run: wait to be the harness's child, take the run's fds and environment, run; never returns."""
    code = 4
    try:
        os.setsid()  # the run's own process group (pgid == its pid): the harness stops it as a whole
        _set_name(name)
        harness = int(request["harness_pid"])
        deadline = time.monotonic() + ADOPTION_TIMEOUT_S
        while os.getppid() != harness:
            if time.monotonic() > deadline:
                os._exit(code)
            time.sleep(0.0005)
        from hil_shared.process import end_with_parent
        from plant_emulator.stop_request import StopRequest, arm

        end_with_parent(signal.SIGTERM, parent=harness)  # the harness gone: safe stop, recording closed
        for target, fd in enumerate(fds):
            os.dup2(fd, target)
            os.close(fd)
        os.environ.clear()
        os.environ.update(request["env"])
        os.chdir(request["cwd"])  # relative paths in the spec mean what they mean to the harness now
        stop_request = StopRequest()
        arm(stop_request)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # what came since the fork is delivered to this run
        code = run_one(stop_request)
    except BaseException:  # noqa: BLE001 - the exit code says it; the summary line is missing
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def fork_run(request: dict, fds: list[int], control: socket.socket, name: bytes = b"python") -> int:
    """The pid of a fresh emulator process for ``request`` (re-parented to the harness by the time this returns)."""
    r, w = os.pipe()
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        middle = os.fork()
        if middle == 0:
            try:
                control.close()
                os.close(r)
                pid = os.fork()
                if pid == 0:
                    os.close(w)
                    _become_the_run(request, fds, mask, name)
                os.write(w, str(pid).encode())
            finally:
                os._exit(0)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    os.close(w)
    with os.fdopen(r, "rb") as fh:
        text = fh.read().decode()
    os.waitpid(middle, 0)  # once it is reaped, the run has its new parent
    return int(text)


def serve(control: socket.socket, name: bytes = b"python") -> None:
    """Answer requests until the harness closes its end; the runs forked are named ``name``."""
    while True:
        try:
            msg, fds, _flags, _addr = socket.recv_fds(control, MAX_REQUEST_BYTES, 3)
        except OSError:
            return
        if not msg:
            return
        try:
            try:
                request = json.loads(msg)
                if len(fds) != 3 or not isinstance(request.get("env"), dict) or not isinstance(request.get("cwd"), str):
                    raise ValueError(f"a request needs 3 fds, an env and a cwd, got {len(fds)} fds")
                reply = {"pid": fork_run(request, fds, control, name)}
            except (ValueError, KeyError, TypeError, OSError) as err:
                reply = {"error": f"{type(err).__name__}: {err}"}
        finally:
            for fd in fds:
                os.close(fd)
        control.send(json.dumps(reply).encode())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m plant_emulator.worker", description=__doc__.split("\n\n")[0])
    ap.add_argument("--control-fd", type=int, required=True, help="the harness's end of a Unix socket pair")
    args = ap.parse_args(argv)
    control = socket.socket(fileno=args.control_fd)
    name = _own_name()
    _set_name(WORKER_NAME)
    try:
        warm_up()
    except BaseException as err:  # noqa: BLE001 - the harness runs its emulators cold then
        control.send(json.dumps({"ready": False, "error": f"{type(err).__name__}: {err}",
                                 "traceback": traceback.format_exc()}).encode())
        return 4
    sys.stdout.flush()
    sys.stderr.flush()
    control.send(json.dumps({"ready": True, "pid": os.getpid()}).encode())
    serve(control, name)
    return 0


if __name__ == "__main__":
    sys.exit(main())
