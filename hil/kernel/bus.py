"""Bus factory: one configuration value picks the CAN backend.

The default is python-can's ``udp_multicast`` interface on an IPv6
*interface-local* multicast group (``ff11::/16`` with a random group id), so
frames never leave the host, and a random port, so that parallel runs on one
host never hear each other.  ``socketcan`` (``vcan0``, ``can0``) and any other
python-can interface are one value away::

    BusConfig(interface="socketcan", channel="vcan0")
    HIL_CAN_INTERFACE=socketcan HIL_CAN_CHANNEL=can0 hil run ...

A :class:`BusEndpoint` wraps the python-can bus of one node (plant, DUT, test
host).  It drops the node's own frames that ``udp_multicast`` delivers back,
never raises out of :meth:`BusEndpoint.poll` for a datagram the backend cannot
unpack (it counts it), and can be waited on with :meth:`wait_readable`.
"""

from __future__ import annotations

import json
import os
import secrets
import select
import socket
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import can

from hil.kernel.errors import ConfigError, HilError

ENV_INTERFACE = "HIL_CAN_INTERFACE"
ENV_CHANNEL = "HIL_CAN_CHANNEL"
ENV_PORT = "HIL_CAN_PORT"
ENV_BITRATE = "HIL_CAN_BITRATE"
ENV_OPTIONS = "HIL_CAN_OPTIONS"  # JSON object of extra python-can keyword arguments

DEFAULT_INTERFACE = "udp_multicast"
UDP_RCVBUF_BYTES = 8 * 1024 * 1024


@dataclass(frozen=True)
class BusConfig:
    """Which bus to open.  ``channel`` / ``port`` None on udp_multicast means "pick unique ones"."""

    interface: str = DEFAULT_INTERFACE
    channel: str | None = None
    port: int | None = None
    bitrate: int = 1_000_000
    options: Mapping[str, Any] = field(default_factory=dict)

    def resolved(self) -> "BusConfig":
        """A config with a concrete channel (and port): unique ones for udp_multicast."""
        if self.interface == "udp_multicast":
            channel = self.channel or unique_multicast_group()
            port = self.port or unique_port()
            if not is_host_local_group(channel):
                raise ConfigError(
                    f"bus channel {channel!r}: udp_multicast needs an IPv6 interface-local group "
                    "(ff01::/16 or ff11::/16) so that frames never leave this host"
                )
            return replace(self, channel=channel, port=port)
        if not self.channel:
            raise ConfigError(f"bus interface {self.interface!r} needs a channel (e.g. vcan0, can0)")
        return self

    def to_env(self) -> dict[str, str]:
        """Environment variables that tell a DUT process this bus (see docs/dut.md)."""
        cfg = self.resolved()
        env = {ENV_INTERFACE: cfg.interface, ENV_CHANNEL: str(cfg.channel), ENV_BITRATE: str(cfg.bitrate)}
        if cfg.port is not None:
            env[ENV_PORT] = str(cfg.port)
        if cfg.options:
            env[ENV_OPTIONS] = json.dumps(dict(cfg.options))
        return env

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> "BusConfig":
        """The bus described by ``HIL_CAN_*`` environment variables."""
        environ = os.environ if environ is None else environ
        interface = environ.get(ENV_INTERFACE, DEFAULT_INTERFACE)
        channel = environ.get(ENV_CHANNEL) or None
        try:
            port = int(environ[ENV_PORT]) if environ.get(ENV_PORT) else None
            bitrate = int(environ.get(ENV_BITRATE, "1000000"))
        except ValueError as err:
            raise ConfigError(f"environment {ENV_PORT}/{ENV_BITRATE}: not an integer: {err}") from err
        options: dict[str, Any] = {}
        if environ.get(ENV_OPTIONS):
            try:
                options = json.loads(environ[ENV_OPTIONS])
            except json.JSONDecodeError as err:
                raise ConfigError(f"environment {ENV_OPTIONS}: not a JSON object: {err}") from err
            if not isinstance(options, dict):
                raise ConfigError(f"environment {ENV_OPTIONS}: must be a JSON object")
        return cls(interface=interface, channel=channel, port=port, bitrate=bitrate, options=options)

    def describe(self) -> str:
        cfg = self.resolved()
        port = f":{cfg.port}" if cfg.port else ""
        return f"{cfg.interface}:{cfg.channel}{port}"


def unique_multicast_group() -> str:
    """A random IPv6 transient interface-local multicast group (``ff11::/16``)."""
    words = secrets.token_bytes(8)
    return "ff11::" + ":".join(f"{int.from_bytes(words[i:i + 2], 'big'):x}" for i in range(0, 8, 2))


def unique_port() -> int:
    """A random UDP port from the dynamic range."""
    return 49152 + secrets.randbelow(65535 - 49152)


def is_host_local_group(channel: str) -> bool:
    """True for IPv6 multicast groups of interface-local scope (never routed off the host)."""
    try:
        raw = socket.inet_pton(socket.AF_INET6, channel)
    except OSError:
        return False
    return raw[0] == 0xFF and (raw[1] & 0x0F) == 0x1


def afcan_available() -> bool:
    """Whether this kernel offers SocketCAN (AF_CAN) at all."""
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError:
        return False
    sock.close()
    return True


def open_bus(config: BusConfig) -> can.BusABC:
    """Open the python-can bus ``config`` names (resolved first)."""
    cfg = config.resolved()
    kwargs: dict[str, Any] = dict(cfg.options)
    if cfg.interface == "udp_multicast":
        kwargs.setdefault("port", cfg.port)
        kwargs.setdefault("hop_limit", 1)
        # Receive FD frames too, so that a misbehaving node's FD frames are counted, not silently lost.
        kwargs.setdefault("fd", True)
    elif cfg.interface not in ("socketcan", "virtual"):
        kwargs.setdefault("bitrate", cfg.bitrate)
    try:
        bus = can.Bus(interface=cfg.interface, channel=cfg.channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as err:
        raise HilError(f"cannot open CAN bus {cfg.describe()}: {err}") from err
    if cfg.interface == "udp_multicast":
        _enlarge_receive_buffer(bus)
    return bus


def _enlarge_receive_buffer(bus: can.BusABC) -> None:
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    if sock is None:
        return
    for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, UDP_RCVBUF_BYTES)
            return
        except OSError:
            continue


class BusEndpoint:
    """One node's connection to the bus.

    ``node`` tags the frames this endpoint sends (in the ``channel`` field that
    udp_multicast carries), so the echo of its own frames can be dropped.
    """

    def __init__(self, config: BusConfig, node: str) -> None:
        self.config = config.resolved()
        self.node = node
        self._tag = f"{node}-{os.getpid()}-{secrets.token_hex(3)}"
        self._echoes = self.config.interface == "udp_multicast"
        self.bus = open_bus(self.config)
        self.own_echo = 0
        self.undecodable = 0
        self.send_errors = 0
        self._fileno = self._get_fileno()
        self._closed = False

    def _get_fileno(self) -> int:
        try:
            fd = self.bus.fileno()
        except (NotImplementedError, AttributeError):
            return -1
        return fd if isinstance(fd, int) else -1

    def send(self, msg: can.Message) -> bool:
        """Send one frame; returns False (and counts) if the backend refused it."""
        if self._echoes:
            msg.channel = self._tag
        try:
            self.bus.send(msg)
        except (can.CanError, OSError):
            self.send_errors += 1
            return False
        return True

    def recv(self, timeout: float | None = 0.0) -> can.Message | None:
        """One foreign frame, or None if none arrived within ``timeout`` s."""
        while True:
            try:
                msg = self.bus.recv(timeout)
            except (can.CanError, OSError, ValueError, TypeError):
                self.undecodable += 1
                timeout = 0.0
                continue
            if msg is None:
                return None
            if self._echoes and msg.channel == self._tag:
                self.own_echo += 1
                timeout = 0.0
                continue
            return msg

    def poll(self, limit: int = 100_000) -> list[can.Message]:
        """Every foreign frame waiting now (non-blocking)."""
        out = []
        while len(out) < limit:
            msg = self.recv(0.0)
            if msg is None:
                break
            out.append(msg)
        return out

    def wait_readable(self, timeout: float) -> bool:
        """Block until a frame may be waiting, or ``timeout`` s passed."""
        if self._fileno < 0:
            return True
        try:
            ready, _, _ = select.select([self._fileno], [], [], max(timeout, 0.0))
        except (OSError, ValueError):
            return True
        return bool(ready)

    def close(self) -> None:
        """Shut the bus down; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self.bus.shutdown()
        except Exception:  # shutdown must never mask the error that led here
            pass

    def __enter__(self) -> "BusEndpoint":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
