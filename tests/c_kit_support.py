"""Shared by the C kit, shared-library and python-can DUT tests: the C build, runs through ``hil run``, figures.

Test code only.  The C build goes to pytest's cache directory (``.pytest_cache/d/c-dut-kit``),
so the kit's own content-hash cache makes every run after the first a copy.
"""

from __future__ import annotations

import json
import socket
import struct
import tempfile
from pathlib import Path

import pytest

from hil.cli import main as hil_main

_BUILDS: dict[str, object] = {}
_REFERENCE_RUNS: dict[str, tuple] = {}


def c_build(pytestconfig, **kwargs):
    """The kit and the example PID built once per session (skipped, with the reason, without a C compiler)."""
    from dut_adapters.c import CompilerNotFound, build, find_compiler

    try:
        find_compiler()
    except CompilerNotFound as err:
        pytest.skip(f"the C kit cannot be built here: {err}")
    cache = getattr(pytestconfig, "cache", None)  # None under -p no:cacheprovider
    out = Path(cache.mkdir("c-dut-kit")) if cache is not None else Path(tempfile.gettempdir()) / "pcds-hil-c-dut-kit"
    key = json.dumps(kwargs, sort_keys=True, default=str)
    if key not in _BUILDS:
        _BUILDS[key] = build(out, **kwargs)
    return _BUILDS[key]


#: a loaded CI machine can starve a DUT process for a while: the liveness limits these tests run with
#: (they judge what the DUT computes and counts, not how promptly the machine schedules it)
PATIENT = ("--heartbeat-timeout-s", "5", "--lockstep-timeout-s", "10")


def hil_run(out: Path, *args: str, condition: str = "table1-1") -> tuple[int, dict, Path]:
    """``hil run --condition ... --out OUT -q --no-record PATIENT ARGS``: exit status, result.json, run directory."""
    before = set(out.iterdir()) if out.exists() else set()
    code = hil_main(["run", "--condition", condition, "--out", str(out), "-q", "--no-record", *PATIENT, *args])
    (run_dir,) = set(out.iterdir()) - before
    return code, json.loads((run_dir / "result.json").read_text()), run_dir


def passed(result: dict) -> bool:
    """The run's verdict: ``outcome == "pass"`` (result format 2) or ``ok`` (format 1)."""
    return result["outcome"] == "pass" if "outcome" in result else result.get("ok") is True


def force_errors(result: dict) -> tuple[float, float, float]:
    """(max, mean, rms) force error, N, from any result format (the measurements, else the older copies)."""
    if isinstance(result.get("measurements"), list):
        v = {m["name"]: m["value"] for m in result["measurements"]}
        return v["max_force_error_N"], v["mean_force_error_N"], v["rms_force_error_N"]
    fe = result.get("force_error")
    if isinstance(fe, dict):
        return fe["max_N"], fe["mean_N"], fe["rms_N"]
    return result["max_force_error_N"], result["mean_force_error_N"], result["rms_force_error_N"]


def reference_pid_run(tmp_path_factory, condition: str = "table1-1") -> tuple[int, dict, Path]:
    """The Python reference PID on ``condition`` in lockstep, run once per session."""
    if condition not in _REFERENCE_RUNS:
        out = tmp_path_factory.mktemp(f"reference-pid-{condition}")
        _REFERENCE_RUNS[condition] = hil_run(out, "--controller", "pid", condition=condition)
    return _REFERENCE_RUNS[condition]


def assert_agrees_within(ours: tuple, reference: tuple, rel: float, what: str) -> None:
    for name, a, b in zip(("max", "mean", "rms"), ours, reference):
        assert abs(a - b) <= rel * abs(b), f"{what}: {name} force error {a:.3f} N vs reference {b:.3f} N"


def run_against_reference_pid(tmp_path, tmp_path_factory, what: str, *dut_cmd: str, rel: float = 0.01):
    """table1-1 lockstep with ``dut_cmd`` and with the Python PID: both pass, force errors within ``rel``.

    Returns the run's result and its DUT report.
    """
    code, result, run_dir = hil_run(tmp_path, "--dut-cmd", *dut_cmd)
    assert code == 0, result.get("reason")
    assert passed(result)
    ref_code, ref, _ = reference_pid_run(tmp_path_factory)
    assert ref_code == 0 and passed(ref)
    ours, theirs = force_errors(result), force_errors(ref)
    print(f"\ntable1-1 lockstep force errors max/mean/rms, N: {what} {ours}, Python PID {theirs}")
    assert_agrees_within(ours, theirs, rel, f"{what} vs Python PID")
    return result, json.loads((run_dir / "dut" / "dut_report.json").read_text())


def multicast_listener(group: str, port: int) -> socket.socket:
    """A raw UDP socket on the run's group and port (python-can's socket options), to see the datagrams."""
    sock = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    sock.bind(("::", port))
    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP, socket.inet_pton(socket.AF_INET6, group)
                    + struct.pack("@I", 0))
    sock.settimeout(10.0)
    return sock


def multicast_sender(group: str, port: int):
    """``send(datagram)`` to the run's group (hop limit 1: this host only)."""
    sock = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, 1)
    return lambda data: sock.sendto(data, (group, port))
