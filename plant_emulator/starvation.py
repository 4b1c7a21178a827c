"""Was the host starving the run?  Who had the CPU around each missed deadline (realtime mode).

A realtime miss (no ``DutCommand`` answering step n by tick n+1) is the firmware's only when the firmware
could have answered: its process had a CPU and spent the period computing, or idled of its own accord.  A
miss while the DUT's process was *waiting for a CPU* (runnable, not running: another task held its core),
or while the emulator itself was held off its CPU, is the host's: the run says so (``host_overloaded``)
instead of failing the firmware.

What is measured, every tick (after the tick's frames went out, so off the critical path):

* the DUT's cumulative run-queue wait, summed over its threads, from ``/proc/PID/task/TID/schedstat``
  (field 2, ``run_delay``, ns; one ``pread`` per thread on a file kept open), and its CPU time from its
  process CPU clock (``clock_gettime`` on the pid's CPUCLOCK_SCHED clock: exact, where schedstat's
  ``sum_exec_runtime`` of a running task lags by up to a scheduler tick, 4 ms here);
* the emulator loop thread's own run-queue wait (``/proc/thread-self/schedstat``) and CPU time
  (``time.thread_time_ns``, exact where schedstat's lags by up to a scheduler tick).

The kernel credits a wait to ``run_delay`` only when the task finally gets the CPU: a DUT still queued at
tick n+1 shows nothing yet.  So a miss's DUT wait is read with lookahead: the wait credited from the window's
start to any later sample c, less the time from the window's end to c (waits credited after the window
can lie after it by at most that much), is a lower bound of the wait that overlapped the window (or led
into it); its largest value over the next :data:`LOOKAHEAD_TICKS` ticks counts.  When misses stop the run,
the DUT is sampled every :data:`SETTLE_STEP_S` for up to :data:`SETTLE_S` more, until it has run again
(:meth:`SchedWatch.settle`), so that a wait still under way at the stop is credited and read.  A DUT that a
busier task keeps off its CPU for longer than that is caught by its state instead: a thread runnable
(``R`` in ``/proc/PID/task/TID/stat``) at the stopping tick whose CPU time and credited wait do not move
through the whole settle was runnable and never ran all that time (a task leaves ``R`` only by running), so
that span is a run-queue wait too (``stop_unrun_us``).

Around each missed step n the window is ticks ``n - 1 .. n + 1`` (:data:`WINDOW_TICKS` periods: the step's own
period and the one before, since a DUT starved there answers late here). A miss is **the host's** when it
belongs to a run of consecutive misses (an episode) of which one is, and one is when the DUT waited for a CPU
at least :data:`HOST_WAIT_FRACTION` of a period around it, or the emulator did, or the emulator started a tick
at least that late without a flood of frames to handle (more than :data:`FLOOD_FRAMES_PER_PERIOD` a period):
held off its CPU (a hypervisor's steal shows in no run-queue figure) or slowed by it (its own step costing
several times what it costs on a quiet core). Or when the DUT sat idle (its CPU time in the window below
:data:`BUSY_FRACTION` of it) while its CPU or its frames were held: the kernel's softirq threads
(``ksoftirqd/N``, which carry network receive work when it is deferred) waited that long for a CPU, or the
wake-up canary on the DUT's CPUs (:mod:`plant_emulator.canary`, a cyclictest at the DUT's priority + 1) woke
that late. An emulator late because it was draining a DUT's flood of frames does not excuse the DUT; a DUT
that computed through the window, or sat idle while its CPU answered wake-ups on time, missed by itself, and so
does one that held its CPU for :data:`BUSY_FRACTION` of the last :data:`SPIN_TICKS` periods (a spinning
SCHED_FIFO task: the kernel's RT throttle, 95 % of each second, makes it wait).
Involuntary context switches of the DUT (``nonvoluntary_ctxt_switches`` of ``/proc/PID/status``) are counted
over the run, at its start and end.

The DUT's pid comes from the harness (``dut.pid`` in the run directory, :func:`read_dut_pid`); the harness
checks that the pid watched is the one it started before it trusts any of this.
"""

from __future__ import annotations

import os
import time

import numpy as np

from plant_emulator.canary import WakeupCanary

__all__ = ["SchedWatch", "read_dut_pid", "HOST_WAIT_FRACTION", "BUSY_FRACTION", "WINDOW_TICKS"]

#: run-queue wait (or tick lateness) over a miss's window, as a fraction of one period, that makes it the host's
HOST_WAIT_FRACTION = 0.5
#: the emulator counts as busy (late by its own work) when its CPU time covers this much of the window
BUSY_FRACTION = 0.9
#: frames a period beyond which the emulator's lateness is its own work on a flood, not the host's (a run
#: brings about one DutCommand a period and a heartbeat every 20)
FLOOD_FRAMES_PER_PERIOD = 4
#: a DUT whose CPU time over this many periods before a miss covers BUSY_FRACTION of them spins: the waits
#: the kernel's RT throttle then imposes on it are its own doing
SPIN_TICKS = 1000
#: periods in a miss's window: the missed step's own and the one before it
WINDOW_TICKS = 2
#: the most misses listed one by one in the summary (the counts cover all of them)
MAX_LISTED = 20
#: how far past a miss's window the DUT's credited wait is read (module docstring)
LOOKAHEAD_TICKS = 50
#: after a stop for misses: sample the DUT this often, this long at most, until it has run again
SETTLE_STEP_S = 0.00025
SETTLE_S = 0.05
#: how often (ticks) the DUT's thread list is read again (threads started later are watched from then on)
RESCAN_TICKS = 1000


def read_dut_pid(path) -> int | None:
    """The DUT's pid as the harness wrote it (a decimal number), None if the file is missing or malformed."""
    try:
        with open(path, "rb") as fh:
            text = fh.read(32).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() and 0 < int(text) < 2 ** 31 else None


def _open_softirq_threads() -> list[int]:
    """Open the schedstat files of the kernel's per-CPU softirq threads (``ksoftirqd/N``): when the network
    receive work is deferred to them, a frame waits as long as they wait for a CPU."""
    fds = []
    try:
        names = os.listdir("/proc")
    except OSError:
        return fds
    for name in names:
        if not name.isdigit() or int(name) > 4096:  # kernel threads start early: low pids
            continue
        try:
            with open(f"/proc/{name}/comm", "rb") as fh:
                if not fh.read(32).startswith(b"ksoftirqd/"):
                    continue
            fds.append(os.open(f"/proc/{name}/schedstat", os.O_RDONLY))
        except OSError:
            continue
    return fds


def _schedstat(fd: int) -> tuple[int, int]:
    """``(cpu_ns, wait_ns)`` from an open schedstat file."""
    fields = os.pread(fd, 96, 0).split()
    return int(fields[0]), int(fields[1])


def _nonvoluntary_switches(pid: int) -> int | None:
    """The sum of ``nonvoluntary_ctxt_switches`` over the process's threads (None once it is gone)."""
    total = 0
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return None
    for tid in tids:
        try:
            with open(f"/proc/{pid}/task/{tid}/status", "rb") as fh:
                for line in fh:
                    if line.startswith(b"nonvoluntary_ctxt_switches:"):
                        total += int(line.split()[1])
                        break
        except (OSError, ValueError, IndexError):
            continue
    return total


class SchedWatch:
    """Per-tick CPU time and run-queue wait of the DUT's process and of the emulator's loop thread.

    ``ticks`` is the run's tick count + 1; :meth:`attach` the DUT (by pid) once it is known; :meth:`sample`
    at every tick; :meth:`judge` after the run.  Nothing here raises for a DUT that is gone or a /proc
    that is not there: the figures then say what is missing.
    """

    def __init__(self, ticks: int, period_ns: int) -> None:
        self.period_ns = int(period_ns)
        self.dut_cpu = np.full(ticks, -1, dtype=np.int64)
        self.dut_wait = np.full(ticks, -1, dtype=np.int64)
        self.emu_cpu = np.full(ticks, -1, dtype=np.int64)
        self.emu_wait = np.full(ticks, -1, dtype=np.int64)
        self.t_ns = np.full(ticks, -1, dtype=np.int64)
        #: wall time of the emulator's plant step ending at each tick (fixed work: a slowed host shows in it)
        self.step_ns = np.full(ticks, -1, dtype=np.int64)
        #: frames the emulator had handled by each tick (a flood makes the emulator late by its own work)
        self.frames_in = np.full(ticks, -1, dtype=np.int64)
        #: the run-queue wait of the kernel's softirq threads (ksoftirqd/N), summed: frames wait with them
        self.kernel_wait = np.full(ticks, -1, dtype=np.int64)
        self._kernel_fds = _open_softirq_threads()
        #: the DUT's figures after the steps: ``[(t_ns, cpu_ns, wait_ns), ...]``
        self.after: list[tuple[int, int, int]] = []
        #: after a stop for misses: how long a DUT thread runnable at the stopping tick stayed runnable and
        #: unrun (ns; None: not seen so)
        self.stop_unrun_ns: int | None = None
        self._dut_clock: int | None = None
        #: the wake-up canary on the DUT's CPUs (:mod:`plant_emulator.canary`), once the DUT is attached
        self.canary: WakeupCanary | None = None
        #: the DUT may run on the (single) CPU the loop is pinned to: its wait there less the loop's own CPU
        #: time is what the host took
        self.shares_loop_cpu = False
        self.pid: int | None = None
        self.problem: str | None = None
        self._dut_fds: dict[str, int] = {}
        self._next_rescan = 0
        self._switches_start: int | None = None
        self._switches_end: int | None = None
        try:
            self._emu_fd: int | None = os.open("/proc/thread-self/schedstat", os.O_RDONLY)
        except OSError as err:
            self._emu_fd = None
            self.problem = f"no /proc/thread-self/schedstat: {err.strerror}"

    # -- attaching and sampling ----------------------------------------------------------------------
    def attach(self, pid: int) -> bool:
        """Watch the DUT process ``pid``; False (and :attr:`problem` says why) if its schedstat is unreadable."""
        self.pid = int(pid)
        self._dut_clock = ((~self.pid) << 3) | 2  # the kernel's MAKE_PROCESS_CPUCLOCK(pid, CPUCLOCK_SCHED)
        try:
            time.clock_gettime_ns(self._dut_clock)
        except OSError:
            self._dut_clock = None
        try:  # a DUT on the loop's own CPU waits while the loop runs: that is the rig, not the host
            dut_cpus, loop_cpus = os.sched_getaffinity(self.pid), os.sched_getaffinity(0)
            self.shares_loop_cpu = bool(dut_cpus & loop_cpus) and len(loop_cpus) == 1
            fifo = os.sched_getscheduler(self.pid) == os.SCHED_FIFO
            prio = os.sched_getparam(self.pid).sched_priority if fifo else None
            if dut_cpus - loop_cpus:
                self.canary = WakeupCanary(dut_cpus - loop_cpus, prio)
                if not self.canary.start():
                    self.canary = None
        except OSError:
            self.shares_loop_cpu = False
        self._rescan()
        if not self._dut_fds:
            self.problem = f"cannot read /proc/{pid}/task/*/schedstat (the DUT's process is gone or hidden)"
            return False
        self._switches_start = _nonvoluntary_switches(self.pid)
        return True

    def _rescan(self) -> None:
        try:
            tids = set(os.listdir(f"/proc/{self.pid}/task"))
        except OSError:
            tids = set()
        for tid in list(self._dut_fds):
            if tid not in tids:
                os.close(self._dut_fds.pop(tid))
        for tid in tids - set(self._dut_fds):
            try:
                self._dut_fds[tid] = os.open(f"/proc/{self.pid}/task/{tid}/schedstat", os.O_RDONLY)
            except OSError:
                continue

    def sample(self, tick: int, frames_in: int = 0) -> None:
        """Record the cumulative figures at ``tick`` (a few microseconds: one ``pread`` per watched thread)."""
        self.t_ns[tick] = time.perf_counter_ns()
        self.emu_cpu[tick] = time.thread_time_ns()
        self.frames_in[tick] = frames_in
        if self._kernel_fds:
            wait = 0
            for fd in self._kernel_fds:
                wait += _schedstat(fd)[1]
            self.kernel_wait[tick] = wait
        if self._emu_fd is not None:
            self.emu_wait[tick] = _schedstat(self._emu_fd)[1]
        if not self._dut_fds:
            return
        if tick >= self._next_rescan:
            self._next_rescan = tick + RESCAN_TICKS
            self._rescan()
            if self.canary is not None:
                self.canary.collect()
        figures = self._dut_figures()
        if figures is not None:
            self.dut_cpu[tick], self.dut_wait[tick] = figures

    def _dut_figures(self) -> tuple[int, int] | None:
        """The DUT's CPU time and run-queue wait summed over its threads (None once none can be read)."""
        cpu = wait = 0
        read = False
        for fd in self._dut_fds.values():
            try:
                c, w = _schedstat(fd)
            except (OSError, ValueError, IndexError):  # a thread that ended keeps its last figures out
                continue
            cpu += c
            wait += w
            read = True
        if not read:
            return None
        if self._dut_clock is not None:
            try:
                cpu = time.clock_gettime_ns(self._dut_clock)
            except OSError:
                self._dut_clock = None
        return cpu, wait

    def settle(self, tick: int) -> None:
        """After a stop for misses at ``tick``: sample the DUT densely until it has run again (its credited
        wait grew, or it computed for another :data:`SETTLE_STEP_S`), :data:`SETTLE_S` at most.  A DUT
        runnable at the start that never ran through it sets :attr:`stop_unrun_ns` (module docstring)."""
        if not self._dut_fds or self.dut_wait[tick] < 0:
            return
        w0, c0 = self.dut_wait[tick], self.dut_cpu[tick]
        start = time.perf_counter_ns()
        runnable = self._runnable()
        deadline = start + int(SETTLE_S * 1e9)
        while time.perf_counter_ns() < deadline:
            time.sleep(SETTLE_STEP_S)
            figures = self._dut_figures()
            if figures is None:
                return
            self.after.append((time.perf_counter_ns(), *figures))
            if figures[1] > w0 or figures[0] - c0 > SETTLE_STEP_S * 1e9:
                return
        figures = self._dut_figures()
        if runnable and figures is not None and figures[1] == w0 and figures[0] == c0 and self._runnable():
            self.stop_unrun_ns = time.perf_counter_ns() - start

    def _runnable(self) -> bool:
        """Is one of the DUT's threads runnable (state ``R``: running or waiting for a CPU) now?"""
        for tid in list(self._dut_fds):
            try:
                with open(f"/proc/{self.pid}/task/{tid}/stat", "rb") as fh:
                    text = fh.read(512)
            except OSError:
                continue
            fields = text[text.rfind(b")") + 1:].split()
            if fields and fields[0] == b"R":
                return True
        return False

    def sample_after(self) -> None:
        """The DUT's figures after the steps (during the safe stop's goodbye frames and at the end), for waits
        the kernel credits only once a starved DUT runs again."""
        if self._dut_fds:
            figures = self._dut_figures()
            if figures is not None:
                self.after.append((time.perf_counter_ns(), *figures))

    def end_of_steps(self) -> None:
        """The run's steps are over (finished or stopped): the DUT's involuntary switches at the end (it may
        exit at the plant's next status frame)."""
        if self.pid is not None and self._switches_end is None:
            self._switches_end = _nonvoluntary_switches(self.pid)

    def close(self) -> None:
        """Read the involuntary switches at the end; close every file; safe twice."""
        self.sample_after()
        self.end_of_steps()
        if self.canary is not None:
            self.canary.stop()
        for fd in self._dut_fds.values():
            os.close(fd)
        self._dut_fds = {}
        if self._emu_fd is not None:
            os.close(self._emu_fd)
            self._emu_fd = None
        for fd in self._kernel_fds:
            os.close(fd)
        self._kernel_fds = []

    # -- judging ---------------------------------------------------------------------------------------
    def judge(self, missed_steps: np.ndarray, lateness_ns: np.ndarray, stop_steps: range | None,
              stopping=None, send_late_ns: np.ndarray | None = None) -> dict:
        """The ``timing.host`` figures: every miss of ``missed_steps`` judged by its window (module docstring).

        ``lateness_ns`` is the tick lateness (ticks 0..n); ``stop_steps`` the run of misses that made a
        command-timeout safe stop (None: the run did not stop for misses); ``stopping`` those steps when only
        they are judged (their own listing), without a summary of the stop; ``send_late_ns[n]`` how long after
        tick n's planned time step n's frames went out (a tick that starts on time can still send late: the
        DUT then has that much less of its period, and the emulator was late all the same).
        """
        stopping = stop_steps if stopping is None else stopping
        p = self.period_ns
        limit = HOST_WAIT_FRACTION * p
        listed, host, dut_waiting, emu_held, kernel_held = [], 0, 0, 0, 0
        host_steps = set()
        last = len(lateness_ns) - 1
        for n in (int(x) for x in missed_steps):
            a, b = max(0, n + 1 - WINDOW_TICKS), min(last, n + 1)
            fig = {"step": n}
            dw = self._wait_around(self.dut_wait, a, b)
            kw = self._wait_around(self.kernel_wait, a, b)
            dc = _delta(self.dut_cpu, a, b)
            ew = _delta(self.emu_wait, a, b)
            ec = _delta(self.emu_cpu, a, b)
            late = np.nanmax(lateness_ns[a:b + 1]) if b >= a else np.nan
            late = None if late != late else float(late)
            sent_late = _sent_late(send_late_ns, n)
            if sent_late is not None:
                late = sent_late if late is None else max(late, sent_late)
            window = (b - a) * p
            if self.shares_loop_cpu and dw is not None and ec is not None:
                dw = max(0, dw - ec)
            # a DUT that held its CPU through the last second is throttled by the kernel (RT limit 95 %): its doing
            spinning = (_delta(self.dut_cpu, max(0, b - SPIN_TICKS), b) or 0) >= BUSY_FRACTION * min(b, SPIN_TICKS) * p
            waiting = dw is not None and dw >= limit and not spinning
            # the stopping misses of a DUT that was runnable and unrun from the stopping tick on (settle)
            unrun = (stopping is not None and n in stopping and self.stop_unrun_ns is not None
                     and self.stop_unrun_ns >= limit and dc is not None and dc < BUSY_FRACTION * window)
            waiting = waiting or (unrun and not spinning)
            idle = dc is not None and dc < BUSY_FRACTION * window  # the DUT was not computing through it
            frames_held = idle and kw is not None and kw >= limit
            cw = (self.canary.late_during(int(self.t_ns[a]), int(self.t_ns[b]), int(limit))
                  if self.canary is not None and self.t_ns[a] >= 0 and self.t_ns[b] >= 0 else None)
            frames_held = (frames_held or (idle and bool(cw))) and not spinning
            flooded = (_delta(self.frames_in, a, b) or 0) > FLOOD_FRAMES_PER_PERIOD * (b - a)
            held = (ew is not None and ew >= limit) or (late is not None and late >= limit and not flooded)
            steps = self.step_ns[a:b + 1]
            fig.update(emulator_step_us=_us(int(steps.max())) if steps.size and steps.max() >= 0 else None)
            fig.update(emulator_send_late_us=_us(sent_late))
            fig.update(dut_wait_us=_us(dw), dut_cpu_us=_us(dc), emulator_wait_us=_us(ew),
                       emulator_cpu_us=_us(ec), emulator_late_us=_us(late), softirq_wait_us=_us(kw),
                       canary_late_us=_us(cw),
                       cause="host" if (waiting or held or frames_held) else "dut")
            if waiting or held or frames_held:
                host += 1
                host_steps.add(n)
                dut_waiting += bool(waiting)
                emu_held += bool(held)
                kernel_held += bool(frames_held)
            if len(listed) < MAX_LISTED:
                listed.append(fig)
        host = _spread_over_episodes(host_steps, [int(x) for x in missed_steps])
        for f in listed:
            if f["cause"] == "dut" and f["step"] in host_steps:
                f["cause"] = "host_episode"  # no evidence of its own: in an episode the host began
        stop = None
        if stop_steps is not None:
            steps = list(stop_steps)
            stop = {"steps": [steps[0], steps[-1]] if steps else [],
                    "host_misses": sum(1 for s in steps if s in host_steps),
                    "cause": "host" if any(s in host_steps for s in steps) else "dut"}
            listed += [f for f in self._figures_of(steps, lateness_ns, send_late_ns) if f["step"] not in
                       {x["step"] for x in listed}]
        overruns, host_overruns = self._overruns(lateness_ns)
        return {
            "measured": self.pid is not None and self.problem is None, "problem": self.problem, "dut_pid": self.pid,
            "misses": int(len(missed_steps)), "host_misses": host, "dut_waiting_misses": dut_waiting,
            "emulator_held_misses": emu_held, "cpu_unresponsive_misses": kernel_held, "stop": stop,
            "canary": None if self.canary is None else {"cpus": self.canary.cpus, "late_wakeups": len(self.canary.late),
                                                        "worst_late_us": _us(max((x[1] for x in self.canary.late),
                                                                                 default=0))}, "overruns": overruns, "host_overruns": host_overruns,
            "dut_wait_total_us": _us(self._dut_total(2, self.dut_wait)),
            "dut_cpu_total_us": _us(self._dut_total(1, self.dut_cpu)),
            "emulator_wait_total_us": _us(_span(self.emu_wait)),
            "stop_unrun_us": _us(self.stop_unrun_ns),
            "emulator_step_median_us": _us(int(np.median(self.step_ns[self.step_ns >= 0]))
                                           if (self.step_ns >= 0).any() else None),
            "dut_involuntary_switches": (self._switches_end - self._switches_start
                                         if self._switches_end is not None and self._switches_start is not None
                                         else None),
            "rule": {"host_wait_fraction": HOST_WAIT_FRACTION, "busy_fraction": BUSY_FRACTION,
                     "window_periods": WINDOW_TICKS, "lookahead_periods": LOOKAHEAD_TICKS},
            "listed": listed,
        }

    def _dut_total(self, field: int, series: np.ndarray) -> int | None:
        """From the first tick sampled to the last sample, the after-run ones included."""
        idx = np.flatnonzero(series >= 0)
        if not idx.size:
            return None
        last = self.after[-1][field] if self.after else int(series[idx[-1]])
        return int(last - series[idx[0]])

    def _overruns(self, lateness_ns: np.ndarray) -> tuple[int, int]:
        """``(overruns, the host's)``: ticks more than a period late, and those without a flood of frames to
        handle in the period before (the emulator was held off its CPU or slowed by the host)."""
        p = self.period_ns
        late = np.nan_to_num(np.asarray(lateness_ns, dtype=float), nan=0.0)
        ticks = np.flatnonzero(late > p)
        host = 0
        for i in ticks[ticks >= 1]:
            frames = _delta(self.frames_in, int(i) - 1, int(i))
            host += frames is not None and frames <= FLOOD_FRAMES_PER_PERIOD
        return int(ticks.size), host

    def _wait_around(self, w: np.ndarray, a: int, b: int) -> int | None:
        """A lower bound of the run-queue wait (series ``w``) that overlapped ticks ``a .. b`` (module
        docstring); the DUT's after-run samples count for the DUT's series."""
        t = self.t_ns
        if w[a] < 0 or t[b] < 0:
            return None
        end = min(len(w) - 1, b + LOOKAHEAD_TICKS)
        c = np.arange(b, end + 1)
        c = c[w[c] >= 0]
        bounds = (w[c] - w[a]) - (t[c] - t[b])
        best = int(bounds.max()) if bounds.size else 0
        for t_c, _, w_c in (self.after if w is self.dut_wait else ()):
            best = max(best, int((w_c - w[a]) - (t_c - t[b])))
        return max(best, 0)

    def _figures_of(self, steps, lateness_ns, send_late_ns) -> list[dict]:
        """The figures of the stopping run's misses (so the summary always shows why the run stopped)."""
        return [f for f in self.judge(np.asarray(steps), lateness_ns, None, stopping=steps,
                                      send_late_ns=send_late_ns)["listed"]]


def _spread_over_episodes(host_steps: set, missed: list[int]) -> int:
    """How many misses are the host's once each run of consecutive misses (an episode: a DUT that lost its
    CPU answers the steps after it late too) counts as the host's if any miss in it was; ``host_steps`` gets
    them all."""
    total, episode = 0, []
    for n in sorted(missed) + [None]:
        if episode and (n is None or n != episode[-1] + 1):
            if any(m in host_steps for m in episode):
                host_steps.update(episode)
                total += len(episode)
            episode = []
        if n is not None:
            episode.append(n)
    return total


def _sent_late(send_late_ns: np.ndarray | None, n: int) -> int | None:
    """How late step ``n``'s frames (and the step before's: its answer came in this window too) went out."""
    if send_late_ns is None or n >= len(send_late_ns):
        return None
    return int(max(send_late_ns[max(0, n - 1):n + 1]))


def _delta(series: np.ndarray, a: int, b: int) -> int | None:
    """``series[b] - series[a]`` when both ticks were sampled (else None)."""
    if a < 0 or b >= len(series) or series[a] < 0 or series[b] < 0:
        return None
    return int(series[b] - series[a])


def _span(series: np.ndarray) -> int | None:
    """From the first sampled tick to the last (None: never sampled)."""
    idx = np.flatnonzero(series >= 0)
    return int(series[idx[-1]] - series[idx[0]]) if idx.size else None


def _us(ns) -> float | None:
    return None if ns is None else round(ns * 1e-3, 1)
