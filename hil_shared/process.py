"""A child process with an explicit lifecycle that leaves nothing behind: start, poll, wait, stop, info.

The harness runs two children per run, the emulator and (usually) the DUT; both
go through :class:`ManagedProcess`: started without a shell in a session of their
own, with stdout/stderr to files (or stdout to a pipe).  What it guarantees:

* **Its whole tree is stopped.** ``stop`` signals the process group (SIGTERM,
  SIGKILL after the timeout) and signals it once more at the end even when the
  leader has already exited, so children left in the group go too.  Children that
  left the group (``setsid()``, a daemonising double fork) are found by the token
  every descendant inherits in its environment (:data:`ENV_TOKEN`) and stopped
  with the group; the harness is a child subreaper (``PR_SET_CHILD_SUBREAPER``),
  so such orphans are re-parented to it, not to init, and it reaps the ones it
  kills.  :meth:`ManagedProcess.lingering` names the descendants still running
  after the leader ended (a launcher script that exits while its child runs on).
* **It dies with the harness.** Each child is started through a tiny exec shim
  that sets ``PR_SET_PDEATHSIG`` before it execs the real program (the pid stays
  the same), so ``kill -9`` of the harness takes the emulator and the DUT with it.
  The shim does this in the child after the fork, not in a ``preexec_fn``
  (unsafe with the harness's threads); an exec failure comes back through a
  close-on-exec pipe, as :mod:`subprocess` does it, so a program that cannot be
  started is still an error at :meth:`ManagedProcess.start`.  The signal is sent
  when the *thread* that started the child ends, so a child is always started and
  stopped by the same, longer-lived, thread (the run's).
* ``stop`` is safe to call twice and after the process ended by itself.

Linux only for the prctl parts; elsewhere they are skipped (the group kill stays).
"""

from __future__ import annotations

import os
import secrets
import select
import signal
import subprocess
import sys
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import IO, Mapping, Sequence

from hil_shared.errors import HilError

#: environment variable every descendant of a managed child inherits (its tree's token)
ENV_TOKEN = "HIL_PROCESS_TOKEN"
#: how long :meth:`ManagedProcess.start` waits for the shim to exec (python start-up on a loaded machine)
EXEC_TIMEOUT_S = 60.0

_PR_SET_PDEATHSIG = 1
_PR_SET_CHILD_SUBREAPER = 36

#: runs in the child between fork and the real program: parent-death signal, then exec (errors to a pipe)
_SHIM = r"""
import os, sys
sig, parent, fd = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
argv = sys.argv[4:]
try:
    import ctypes
    ctypes.CDLL(None, use_errno=True).prctl(1, sig, 0, 0, 0)
except Exception:
    pass
if os.getppid() != parent:  # the harness died before the signal was armed
    os._exit(0)
os.set_inheritable(fd, False)
try:
    os.execvp(argv[0], argv)
except OSError as e:
    os.write(fd, ("%d:%s" % (e.errno or 0, e.strerror or e)).encode())
    os._exit(127)
"""

_subreaper_on = False


def now_iso() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def exit_text(status: int | None) -> str:
    """``exit code 3`` / ``signal SIGKILL`` / ``still running``."""
    if status is None:
        return "still running"
    if status < 0:
        try:
            return f"signal {signal.Signals(-status).name}"
        except ValueError:
            return f"signal {-status}"
    return f"exit code {status}"


def tail(path: str | os.PathLike | None, n: int = 3, max_bytes: int = 65536) -> str:
    """The last ``n`` non-empty lines of a text file, joined with `` | `` ('' if unreadable)."""
    from hil_shared.rundir import read_tail

    raw = read_tail(path, max_bytes) if path is not None else None
    if raw is None:
        return ""
    text = raw.decode("utf-8", errors="replace")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    return " | ".join(lines[-n:])


def _prctl(option: int, value: int) -> bool:
    if not sys.platform.startswith("linux"):
        return False
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl(option, value, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def end_with_parent(sig: int = signal.SIGTERM, parent: int | None = None) -> bool:
    """Have this process get ``sig`` when its parent dies (``PR_SET_PDEATHSIG``); True if armed.
    For worker processes a pool starts without the exec shim (a campaign's cell workers).  ``parent``: the pid
    that started this process, when known; a parent that died before this call (while this process was still
    starting up: it has a new parent by now) then ends this process at once too."""
    parent = os.getppid() if parent is None else int(parent)
    armed = _prctl(_PR_SET_PDEATHSIG, int(sig))
    if armed and os.getppid() != parent:  # the parent died before the signal was armed
        os.kill(os.getpid(), int(sig))
    return armed


def become_subreaper() -> bool:
    """Make this process a child subreaper (orphaned descendants are re-parented here); once; True if on."""
    global _subreaper_on
    if not _subreaper_on:
        _subreaper_on = _prctl(_PR_SET_CHILD_SUBREAPER, 1)
    return _subreaper_on


def _proc_stat(pid: int) -> tuple[str, int, int] | None:
    """``(state letter, parent pid, process group)`` of ``pid`` from /proc, None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            data = fh.read()
    except OSError:
        return None
    rest = data[data.rfind(b")") + 2:].split()
    try:
        return rest[0].decode(), int(rest[1]), int(rest[2])
    except (IndexError, ValueError):
        return None


def processes_with_token(token: str) -> list[int]:
    """Pids of the live processes whose environment carries ``HIL_PROCESS_TOKEN=token`` (zombies excluded)."""
    needle = f"{ENV_TOKEN}={token}".encode()
    me = os.getpid()
    found = []
    try:
        names = os.listdir("/proc")
    except OSError:
        return found
    for name in names:
        if not name.isdigit() or int(name) == me:
            continue
        try:
            with open(f"/proc/{name}/environ", "rb") as fh:
                env = fh.read()
        except OSError:
            continue
        if needle in env and any(item == needle for item in env.split(b"\0")):
            st = _proc_stat(int(name))
            if st is not None and st[0] not in ("Z", "X"):
                found.append(int(name))
    return found


def _reap(pid: int) -> bool:
    """Collect ``pid`` if it is an adopted child of this process that has ended; True once it needs nothing more.

    Never blocks.  A process whose parent is another (a live intermediate of the
    DUT's tree, or init) is its parent's to collect: nothing to do here once it is dead.
    """
    st = _proc_stat(pid)
    if st is None:
        return True
    state, ppid, _ = st
    if ppid != os.getpid():
        return state in ("Z", "X")
    if state not in ("Z", "X"):
        return False
    try:
        os.waitpid(pid, os.WNOHANG)
    except ChildProcessError:
        pass
    return _proc_stat(pid) is None


def children_of_this_process() -> set[int]:
    """Pids of the live processes whose parent is this one (its own children and, as a subreaper, adopted ones)."""
    me, out = os.getpid(), set()
    try:
        names = os.listdir("/proc")
    except OSError:
        return out
    for name in names:
        if name.isdigit():
            st = _proc_stat(int(name))
            if st is not None and st[1] == me and st[0] not in ("Z", "X"):
                out.add(int(name))
    return out


#: every ManagedProcess of this process that is started and not yet stopped (runs in other threads included)
_LIVE: "set[ManagedProcess]" = set()


def _belongs_to_a_live_tree(pid: int) -> bool:
    """True for a process some live ManagedProcess of this process started, or one carrying such a tree's token."""
    live = list(_LIVE)
    if any(mp.pid == pid for mp in live):
        return True
    try:
        with open(f"/proc/{pid}/environ", "rb") as fh:
            env = fh.read().split(b"\0")
    except OSError:
        return False
    return any(f"{ENV_TOKEN}={mp.token}".encode() in env for mp in live)


def stop_adopted(before: set[int], known: set[int]) -> list[int]:
    """SIGKILL and reap the children of this process that appeared since ``before``, are none of ``known`` and
    belong to no live managed tree (another run's processes in another thread are left alone).

    This process is a child subreaper, so a daemon a DUT left behind (double fork,
    ``setsid``, an emptied environment, hence no token) is re-parented here when its
    parents exit: it is found as a child nobody started.  Returns their pids.
    """
    strays = sorted(p for p in children_of_this_process() - set(before) - set(known)
                    if not _belongs_to_a_live_tree(p))
    for pid in strays:
        try:
            os.kill(pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
    deadline = time.monotonic() + 5.0
    pending = list(strays)
    while pending and time.monotonic() < deadline:
        pending = [pid for pid in pending if not _reap(pid)]
        if pending:
            time.sleep(0.02)
    return strays


class ManagedProcess:
    """One child process: ``argv`` (a list; no shell), environment on top of this process's, output files.

    ``death_signal`` is what the child gets when the harness dies (``PR_SET_PDEATHSIG``;
    None: nothing).  The emulator takes SIGTERM (it closes its recording on the way
    out), a DUT SIGKILL (it may ignore SIGTERM).  ``leader_first``: :meth:`stop`
    signals the leader alone and lets it stop its own helpers (see there).
    """

    def __init__(self, argv: Sequence[str], *, name: str, env: Mapping[str, str] | None = None,
                 stdout: str | os.PathLike | None = None, stderr: str | os.PathLike | None = None,
                 pipe_stdout: bool = False, cwd: str | os.PathLike | None = None,
                 death_signal: int | None = signal.SIGKILL, leader_first: bool = False,
                 stdin_data: bytes | None = None, pass_fds: Sequence[int] = ()) -> None:
        if isinstance(argv, (str, bytes)) or not argv or not all(isinstance(a, str) for a in argv):
            raise HilError(f"{name}: argv must be a non-empty list of strings, got {argv!r}")
        self.argv = list(argv)
        self.name = name
        self.env = dict(env or {})
        self.stdout_path = Path(stdout) if stdout is not None else None
        self.stderr_path = Path(stderr) if stderr is not None else None
        self.pipe_stdout = pipe_stdout
        self.cwd = cwd
        self.death_signal = death_signal
        self.leader_first = leader_first
        #: bytes fed to the child's stdin through a pipe (then closed): a channel no other process holds
        self.stdin_data = stdin_data
        #: file descriptors the child inherits under the same numbers (a private socket)
        self.pass_fds = tuple(pass_fds)
        self.token = secrets.token_hex(8)
        self.proc: subprocess.Popen | None = None
        self.started_at: str | None = None
        self.ended_at: str | None = None
        self.stopped_by_harness = False
        #: descendants found outside the process group and stopped by token (setsid, double fork)
        self.strays_stopped: list[int] = []
        self._files: list[IO] = []

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    @property
    def stdout(self) -> IO | None:
        """The stdout pipe (``pipe_stdout=True``)."""
        return self.proc.stdout if self.proc is not None else None

    def start(self) -> "ManagedProcess":
        """Start it; raises HilError (naming the program) when it cannot be started."""
        if self.proc is not None:
            raise HilError(f"{self.name}: started twice")
        become_subreaper()
        full_env = dict(os.environ)
        full_env.update(self.env)
        full_env[ENV_TOKEN] = self.token
        out = subprocess.PIPE if self.pipe_stdout else (self._open(self.stdout_path) or subprocess.DEVNULL)
        err = self._open(self.stderr_path) or subprocess.DEVNULL
        self.started_at = now_iso()
        r_fd, w_fd = os.pipe()
        sig = int(self.death_signal or 0)
        argv = [sys.executable, "-I", "-S", "-c", _SHIM, str(sig), str(os.getpid()), str(w_fd), *self.argv]
        try:
            stdin = subprocess.DEVNULL if self.stdin_data is None else subprocess.PIPE
            self.proc = subprocess.Popen(argv, env=full_env, stdin=stdin, stdout=out, stderr=err,
                                         cwd=self.cwd, start_new_session=True, close_fds=True,
                                         pass_fds=(w_fd, *self.pass_fds))
        except OSError as e:
            os.close(r_fd)
            self._close_files()
            self.ended_at = now_iso()
            raise HilError(f"cannot start {self.name} {self.argv[0]!r} (argv {self.argv}): {e.strerror or e}") from e
        finally:
            os.close(w_fd)
        failure = self._exec_result(r_fd)
        if failure is not None:
            self.proc.wait()
            self._close_files()
            self.ended_at = now_iso()
            raise HilError(f"cannot start {self.name} {self.argv[0]!r} (argv {self.argv}): {failure}")
        _LIVE.add(self)
        if self.stdin_data is not None:
            threading.Thread(target=self._feed_stdin, name=f"{self.name}-stdin", daemon=True).start()
        return self

    @classmethod
    def adopt(cls, proc, *, name: str, token: str, argv: Sequence[str], stdin_data: bytes | None = None,
              leader_first: bool = False) -> "ManagedProcess":
        """A child this process did not start itself but was re-parented to (a warm worker's fork), managed
        from here on like one it started.

        ``proc`` has the :class:`subprocess.Popen` calls used here (``pid``, ``poll``,
        ``wait``, ``send_signal``, ``stdin``, ``stdout``); it leads its own process group, and
        ``token`` is the :data:`ENV_TOKEN` its descendants carry.  ``stdin_data`` goes to
        ``proc.stdin`` as for a started child.
        """
        mp = cls(argv, name=name, death_signal=None, leader_first=leader_first, stdin_data=stdin_data)
        mp.token, mp.proc, mp.started_at = token, proc, now_iso()
        _LIVE.add(mp)
        if stdin_data is not None:
            threading.Thread(target=mp._feed_stdin, name=f"{name}-stdin", daemon=True).start()
        return mp

    def _feed_stdin(self) -> None:
        try:
            self.proc.stdin.write(self.stdin_data)
        except (OSError, ValueError):
            pass  # it ended (or closed stdin) before reading: its exit says why
        finally:
            try:
                self.proc.stdin.close()
            except (OSError, ValueError):
                pass

    def _exec_result(self, r_fd: int) -> str | None:
        """None once the shim has exec'd the program (the pipe closed empty), else why the exec failed."""
        data = b""
        deadline = time.monotonic() + EXEC_TIMEOUT_S
        try:
            while time.monotonic() < deadline:
                ready, _, _ = select.select([r_fd], [], [], 0.5)
                if not ready:
                    if self.proc.poll() is not None:  # died without exec and without a word
                        break
                    continue
                chunk = os.read(r_fd, 4096)
                if not chunk:
                    break
                data += chunk
        finally:
            os.close(r_fd)
        if not data:
            return None
        text = data.decode("utf-8", "replace")
        return text.split(":", 1)[-1] or text

    def _open(self, path: Path | None):
        if path is None:
            return None
        from hil_shared.rundir import create_new

        fh = os.fdopen(create_new(path), "wb")
        self._files.append(fh)
        return fh

    def poll(self) -> int | None:
        """Exit status (negative: killed by that signal), or None while it runs (or before start)."""
        if self.proc is None:
            return None
        status = self.proc.poll()
        if status is not None and self.ended_at is None:
            self.ended_at = now_iso()
        return status

    def wait(self, timeout_s: float) -> int | None:
        """Wait up to ``timeout_s`` for it to end by itself; its exit status or None."""
        if self.proc is None:
            return None
        try:
            self.proc.wait(timeout=max(timeout_s, 0.0))
        except subprocess.TimeoutExpired:
            return None
        return self.poll()

    def lingering(self) -> list[int]:
        """Descendants still running (by token), the leader excluded: what outlives a launcher that exited."""
        if self.proc is None:
            return []
        return [p for p in processes_with_token(self.token) if p != self.proc.pid]

    def send_signal(self, sig: int) -> bool:
        """``sig`` to the process itself (not its group) while it runs; True if sent."""
        if self.proc is None or self.proc.poll() is not None:
            return False
        try:
            self.proc.send_signal(sig)
        except ProcessLookupError:
            return False
        return True

    def signal_group(self, sig: int) -> None:
        """Send ``sig`` to its process group (its session; children included), even after the leader exited."""
        if self.proc is None:
            return
        try:
            os.killpg(self.proc.pid, sig)  # its own session: pgid == pid
        except (ProcessLookupError, PermissionError):
            if self.proc.poll() is None:
                try:
                    self.proc.send_signal(sig)
                except ProcessLookupError:
                    pass

    def signal_tree(self, sig: int) -> list[int]:
        """``sig`` to the group and to every descendant that left it; returns the pids signalled by token."""
        self.signal_group(sig)
        if self.proc is None:
            return []
        strays = self.lingering()
        for pid in strays:
            try:
                os.kill(pid, sig)
            except (ProcessLookupError, PermissionError):
                pass
        return strays

    def stop(self, timeout_s: float = 5.0) -> int | None:
        """Ask it to end, SIGKILL after ``timeout_s``; then what it left behind; safe twice; the leader's status.

        With ``leader_first`` (the emulator) SIGTERM goes to the leader alone, which
        winds its own helpers down (the recording writer finishing the file), and
        what outlives it gets ``timeout_s`` to end by itself; otherwise (a DUT) the
        whole tree gets SIGTERM at once.
        """
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.stopped_by_harness = True
            if self.leader_first:
                try:
                    self.proc.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
            else:
                self.signal_tree(signal.SIGTERM)
            if self.wait(timeout_s) is None:
                self.signal_tree(signal.SIGKILL)
                self.wait(max(timeout_s, 1.0))
        self._kill_leftovers(timeout_s)
        self._close_files()
        _LIVE.discard(self)
        return self.poll()

    def _kill_leftovers(self, timeout_s: float) -> None:
        """Whatever it left behind: (``leader_first``: after ``timeout_s`` to end by itself) SIGKILL to the group
        and to every descendant found by token; adopted ones are reaped."""
        left = self.lingering()
        if left and self.leader_first:
            deadline = time.monotonic() + timeout_s
            while left and time.monotonic() < deadline:
                time.sleep(0.05)
                left = self.lingering()
        self.signal_group(signal.SIGKILL)
        if not left:
            return
        for pid in left:
            try:
                os.kill(pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
            st = _proc_stat(pid)
            if st is not None and st[2] != self.proc.pid and pid not in self.strays_stopped:
                self.strays_stopped.append(pid)  # it had left the group (setsid, daemonised)
        deadline = time.monotonic() + max(timeout_s, 1.0)
        while True:
            pending = [pid for pid in left if not _reap(pid)]
            if not pending or time.monotonic() > deadline:
                break
            time.sleep(0.02)

    def _close_files(self) -> None:
        for f in self._files:
            try:
                f.close()
            except OSError:
                pass
        self._files = []

    def info(self) -> dict:
        status = self.poll()
        return {
            "pid": self.pid, "argv": self.argv,
            "exit_code": status if status is not None and status >= 0 else None,
            "signal": -status if status is not None and status < 0 else None,
            "started_at": self.started_at, "ended_at": self.ended_at,
            "stopped_by_harness": self.stopped_by_harness,
        }
