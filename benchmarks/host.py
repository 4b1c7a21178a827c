"""What the host was doing while a benchmark ran: one helper every benchmark prints through.

A figure taken on a shared or throttled machine says so beside itself:

* ``cpu_probe_s``: the time of a fixed plain-Python loop of 2 million additions (best of 3;
  about 0.12 s on this project's unloaded 2-core machine, :data:`QUIET_PROBE_S`), and
  ``cpu_slowdown``, that time over the quiet one (1.0 on a quiet host; 2.0: half the CPU);
* ``load_average``: ``os.getloadavg()`` (1, 5, 15 minutes) and the CPU count;
* ``<figure>_limit_ratio``: a figure over the limit measured in the same round
  (:func:`print_limit_ratio`), so that rounds on different hosts compare.

Usage in a benchmark (``benchmarks/`` is on ``sys.path`` when a script there runs)::

    from host import print_host, print_limit_ratio
    print_host()                 # at the start (and again at the end: print_host("end"))
    ...
    print_limit_ratio("lockstep_realtime_factor", factor, limit)
"""

from __future__ import annotations

import os
import time

__all__ = ["QUIET_PROBE_S", "cpu_probe_s", "load_text", "host_line", "print_host", "print_limit_ratio", "run_with_host"]

#: the probe on the project's quiet 2-core machine (issue 22: 0.117 s)
QUIET_PROBE_S = 0.117
PROBE_ADDITIONS = 2_000_000


def cpu_probe_s(repeat: int = 3) -> float:
    """Seconds for a plain Python loop of 2 million additions (best of ``repeat``)."""
    best = float("inf")
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        total = 0
        for i in range(PROBE_ADDITIONS):
            total += i
        best = min(best, time.perf_counter() - t0)
    return best


def load_text() -> str:
    """The 1 / 5 / 15 minute load averages as ``"a b c"``."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def host_line(label: str = "start") -> str:
    """One line: probe, slowdown, load and CPUs."""
    probe = cpu_probe_s()
    return (f"host ({label}): cpu_probe_s {probe:.3f} (cpu_slowdown {probe / QUIET_PROBE_S:.2f}x of a quiet "
            f"{QUIET_PROBE_S:.3f} s), load_average {load_text()}, cpus {os.cpu_count()}")


def print_host(label: str = "start") -> None:
    """Print :func:`host_line` (flushed)."""
    print(host_line(label), flush=True)


def print_limit_ratio(name: str, value: float, limit: float, higher_is_better: bool = True) -> float:
    """Print ``<name>_limit_ratio``: the figure over the limit of the same round (inverted for costs)."""
    if not (value > 0 and limit > 0):
        print(f"{name}_limit_ratio: n/a (figure {value!r}, limit {limit!r})", flush=True)
        return float("nan")
    ratio = value / limit if higher_is_better else limit / value
    print(f"{name}_limit_ratio: {ratio:.3f} (figure {value:.4g}, limit {limit:.4g} measured in this round)",
          flush=True)
    return ratio


def run_with_host(main, *args) -> int:
    """Run a benchmark's ``main`` between two host lines (start, end); returns its exit code."""
    print_host("start")
    try:
        return main(*args) or 0
    finally:
        print_host("end")
