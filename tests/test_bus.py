"""The bus factory: host-local default, run isolation, own-echo filtering,
configuration through the environment, and SocketCAN where the kernel has it."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import can
import pytest

from hil_shared.bus import BusConfig, BusEndpoint, afcan_available, is_host_local_group
from hil_shared.errors import ConfigError
from hil_shared.protocol import Protocol
from hil_shared.udp_interface import INTERFACE_NAME, HilUdpMulticastBus

PROTO = Protocol()


def _frame(step: int) -> can.Message:
    return PROTO.can_message("ForceSetpoint", {"ForceRef": float(step), "Step": step}, step)


def _collect(endpoint: BusEndpoint, want: int, timeout_s: float = 3.0) -> list[can.Message]:
    got: list[can.Message] = []
    deadline = time.monotonic() + timeout_s
    while len(got) < want and time.monotonic() < deadline:
        endpoint.wait_readable(0.05)
        got.extend(endpoint.poll())
    return got


def test_default_bus_is_interface_local_and_unique_per_run():
    a, b = BusConfig().resolved(), BusConfig().resolved()
    assert a.interface == "udp_multicast"
    assert is_host_local_group(a.channel)
    assert (a.channel, a.port) != (b.channel, b.port)


@pytest.mark.parametrize("group", ["ff15::1234", "ff02::1", "239.1.2.3", "not-an-address"])
def test_groups_that_could_leave_the_host_are_refused(group):
    with pytest.raises(ConfigError, match="interface-local"):
        BusConfig(channel=group, port=50000).resolved()


def test_environment_round_trip():
    cfg = BusConfig(options={"hop_limit": 1}).resolved()
    back = BusConfig.from_env(cfg.to_env())
    assert back == cfg
    with pytest.raises(ConfigError, match="HIL_CAN_OPTIONS"):
        BusConfig.from_env({"HIL_CAN_OPTIONS": "[1, 2]"})


def test_own_frames_are_dropped_and_counted():
    cfg = BusConfig().resolved()
    with BusEndpoint(cfg, "plant") as plant, BusEndpoint(cfg, "dut") as dut:
        for step in range(5):
            plant.send(_frame(step))
        got = _collect(dut, 5)
        assert [PROTO.decode(m).signals["Step"] for m in got] == [0, 1, 2, 3, 4]
        _collect(plant, 1, timeout_s=0.2)
        assert plant.poll() == []
        assert plant.own_echo == 5


def test_frames_cross_processes_and_parallel_runs_do_not_hear_each_other():
    run_a, run_b = BusConfig().resolved(), BusConfig().resolved()
    script = textwrap.dedent(
        """
        import sys, time
        from hil_shared.bus import BusConfig, BusEndpoint
        from hil_shared.protocol import Protocol
        p = Protocol()
        with BusEndpoint(BusConfig.from_env(), "sender") as ep:
            time.sleep(0.3)
            for i in range(20):
                ep.send(p.can_message("ForceSetpoint", {"ForceRef": 1.0, "Step": i}, i))
        """
    )
    with BusEndpoint(run_a, "listener-a") as listen_a, BusEndpoint(run_b, "listener-b") as listen_b:
        env = {**__import__("os").environ, **run_a.to_env()}
        subprocess.run([sys.executable, "-c", script], env=env, check=True, timeout=60)
        got_a = _collect(listen_a, 20)
        got_b = _collect(listen_b, 1, timeout_s=0.3)
    assert len(got_a) == 20
    assert got_b == []


def test_undecodable_datagrams_are_counted_not_raised():
    import socket

    cfg = BusConfig().resolved()
    with BusEndpoint(cfg, "plant") as plant:
        sock = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, 1)
        sock.sendto(b"\xc1 garbage", (cfg.channel, cfg.port))
        sock.close()
        plant.wait_readable(1.0)
        assert plant.poll() == []
        assert plant.undecodable == 1


@pytest.mark.skipif(not afcan_available(), reason="this kernel has no SocketCAN (AF_CAN); vcan tests need it")
def test_socketcan_vcan0_round_trip():
    cfg = BusConfig(interface="socketcan", channel="vcan0")
    try:
        a, b = BusEndpoint(cfg, "a"), BusEndpoint(cfg, "b")
    except Exception as err:  # AF_CAN exists but no vcan0 configured
        pytest.skip(f"AF_CAN present but vcan0 unavailable: {err}")
    with a, b:
        a.send(_frame(3))
        got = _collect(b, 1)
    assert PROTO.decode(got[0]).signals["Step"] == 3


def test_fast_send_path_is_byte_identical_to_python_can_pack_message():
    from can.interfaces.udp_multicast.utils import pack_message

    cfg = BusConfig().resolved()
    with BusEndpoint(cfg, "plant") as ep:
        wire = ep.bus
        assert isinstance(wire, HilUdpMulticastBus)
        for msg in (can.Message(arbitration_id=0x110, data=bytes(range(8)), is_extended_id=False),
                    can.Message(arbitration_id=0x18FF0001, data=b"\x01\x02", is_extended_id=True),
                    can.Message(arbitration_id=0x111, data=bytes(range(64)), is_fd=True, is_extended_id=False)):
            msg.channel, msg.timestamp = wire.tag, 0.0
            assert wire.pack(msg) == pack_message(msg)


def test_endpoint_interoperates_with_a_plain_python_can_udp_multicast_bus():
    """Frames from a stock python-can peer are read (twice: the cached path too), ours reach it."""
    cfg = BusConfig().resolved()
    plain = can.Bus(interface="udp_multicast", channel=cfg.channel, port=cfg.port, hop_limit=1, fd=True)
    try:
        with BusEndpoint(cfg, "plant") as ep:
            for step in (1, 2):
                plain.send(_frame(step))
            got = _collect(ep, 2)
            assert [PROTO.decode(m).signals["Step"] for m in got] == [1, 2]
            assert [m.arbitration_id for m in got] == [0x112, 0x112] and got[1].dlc == 8
            ep.send(_frame(7))
            deadline = time.monotonic() + 3
            seen = None
            while seen is None and time.monotonic() < deadline:
                m = plain.recv(0.1)
                if m is not None and m.channel == ep.bus.tag:
                    seen = m
            assert seen is not None and PROTO.decode(seen).signals["Step"] == 7
            assert ep.undecodable == 0
    finally:
        plain.shutdown()


def test_hil_udp_is_a_python_can_interface_found_by_its_entry_point():
    """A user's ``can.Bus(interface="hil_udp")`` gets the backend the harness uses, and talks to the harness."""
    cfg = BusConfig().resolved()
    user = can.Bus(interface=INTERFACE_NAME, channel=cfg.channel, port=cfg.port)
    try:
        assert isinstance(user, HilUdpMulticastBus)
        with BusEndpoint(cfg, "plant") as ep:
            user.send(_frame(4))
            got = _collect(ep, 1)
            assert [PROTO.decode(m).signals["Step"] for m in got] == [4]
            ep.send(_frame(5))
            seen = user.recv(3.0)
            assert seen is not None and PROTO.decode(seen).signals["Step"] == 5
            assert user.recv(0.2) is None  # its own frame came back and was dropped
            assert user.own_echoes == 1 and user.undecodable == 0
    finally:
        user.shutdown()
        user.shutdown()  # safe twice


def test_two_groups_on_one_port_do_not_hear_each_other():
    """IPV6_MULTICAST_ALL off: a socket bound to [::]:port hears only the group it joined."""
    a = BusConfig().resolved()
    b = BusConfig(port=a.port).resolved()
    assert a.channel != b.channel and a.port == b.port
    with BusEndpoint(a, "a") as ep_a, BusEndpoint(b, "b") as ep_b, BusEndpoint(b, "c") as ep_c:
        ep_a.send(_frame(1))
        ep_b.send(_frame(2))
        got_c = _collect(ep_c, 1)
        assert [PROTO.decode(m).signals["Step"] for m in got_c] == [2]
        _collect(ep_b, 1, timeout_s=0.2)
        assert ep_b.poll() == []  # only its own echo, dropped
        assert ep_b.own_echo == 1


def test_source_uses_no_private_python_can_names():
    """The harness extends python-can through its front door: no backend internals are read anywhere."""
    import pathlib
    import re

    root = pathlib.Path(__file__).resolve().parent.parent
    private = re.compile(r"\._multicast\b|_send_destination|GeneralPurposeUdpMulticastBus|\._recv_internal\(")
    offenders = []
    for path in root.rglob("*.py"):
        if any(part in (".git", "build", ".venv") for part in path.parts) or path.name == "test_bus.py":
            continue
        for n, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if private.search(line):
                offenders.append(f"{path.relative_to(root)}:{n}: {line.strip()}")
    assert offenders == []
