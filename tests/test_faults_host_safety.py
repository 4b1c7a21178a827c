"""Safety of the host: the emulator listens on nothing but the bus, the DUT command runs without a shell."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

from dut_adapters.launch.process import ProcessAdapter
from hil_shared.bus import BusConfig


def _socket_inodes(pid: int) -> set[str]:
    out = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            out.add(target[8:-1])
    return out


def _inet_sockets(pid: int, inodes: set[str]) -> list[tuple[str, int, str]]:
    """(table, local port, state hex) of the process's inet sockets."""
    found = []
    for table in ("tcp", "tcp6", "udp", "udp6", "raw", "raw6"):
        try:
            lines = Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if cols[9] in inodes:
                found.append((table, int(cols[1].rsplit(":", 1)[1], 16), cols[3]))
    return found


def test_emulator_listens_only_on_the_multicast_bus_port(tmp_path):
    bus = BusConfig().resolved()
    env = dict(os.environ)
    env.update(bus.to_env())
    emu = subprocess.Popen([sys.executable, "-m", "plant_emulator", "--condition", "table1-1", "--no-record",
                            "--startup-timeout-s", "60", "--run-dir", str(tmp_path / "run")],
                           env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        sockets = []
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and emu.poll() is None:  # wait until its bus is open
            sockets = _inet_sockets(emu.pid, _socket_inodes(emu.pid))
            if sockets:
                break
            time.sleep(0.1)
        time.sleep(0.5)
        sockets = _inet_sockets(emu.pid, _socket_inodes(emu.pid))
        assert emu.poll() is None, emu.stderr.read().decode()
    finally:
        emu.terminate()
        emu.wait(timeout=30)
    assert sockets, "the emulator opened no bus socket"
    assert {t for t, _, _ in sockets} <= {"udp6"}, sockets  # no TCP, no raw, no IPv4
    assert {port for _, port, _ in sockets} == {bus.port}, sockets


def test_dut_command_runs_without_a_shell(tmp_path):
    out = tmp_path / "argv.json"
    marker = tmp_path / "pwned"
    argv = [sys.executable, "-c", "import json, sys; open(sys.argv[1], 'w').write(json.dumps(sys.argv[1:]))",
            str(out), f"a b; touch {marker}", "$(touch " + str(marker) + ")", "*", "$HOME"]
    a = ProcessAdapter(argv)
    a.start(BusConfig().resolved(), tmp_path)
    assert a.wait(30) == 0
    a.stop(5)
    assert json.loads(out.read_text()) == argv[3:]  # every argument literally, no expansion
    assert not marker.exists()
