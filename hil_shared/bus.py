"""Bus factory: one configuration value picks the CAN backend.

The default is python-can's ``udp_multicast`` wire on an IPv6 *interface-local* multicast
group (``ff11::/16`` with a random group id), so frames never leave the host, and a random
port, so that parallel runs on one host never hear each other.  ``socketcan`` (``vcan0``,
``can0``) and any other python-can interface are one value away::

    BusConfig(interface="socketcan", channel="vcan0")
    HIL_CAN_INTERFACE=socketcan HIL_CAN_CHANNEL=can0 hil run ...

On that wire a node opens the ``hil_udp`` python-can interface
(:class:`hil_shared.udp_interface.HilUdpMulticastBus`, registered under python-can's
``can.interface`` entry points): the same datagrams as python-can's own ``udp_multicast``
backend, with the node's own echoes dropped before unpacking, only its own group heard and
bad datagrams counted.  A :class:`BusEndpoint` wraps the python-can bus of one node (plant,
DUT, test host) through python-can's public API: it drops the node's own frames on any
backend that hands them back, never raises out of :meth:`BusEndpoint.poll` for a frame the
backend cannot unpack (it counts it), and can be waited on with :meth:`wait_readable`.
"""

from __future__ import annotations

import json
import secrets
import select
import socket
from dataclasses import dataclass, replace
from typing import Any, Mapping

import can

from hil_shared import settings, udp_interface
from hil_shared.errors import ConfigError, HilError
from hil_shared.settings import setting

ENV_INTERFACE = "HIL_CAN_INTERFACE"
ENV_CHANNEL = "HIL_CAN_CHANNEL"
ENV_PORT = "HIL_CAN_PORT"
ENV_BITRATE = "HIL_CAN_BITRATE"
ENV_OPTIONS = "HIL_CAN_OPTIONS"  # JSON object of extra python-can keyword arguments
#: python-can's own configuration variables (can.util.load_config), exported beside HIL_CAN_*
PYTHON_CAN_ENV_INTERFACE = "CAN_INTERFACE"
PYTHON_CAN_ENV_CHANNEL = "CAN_CHANNEL"
PYTHON_CAN_ENV_CONFIG = "CAN_CONFIG"

DEFAULT_INTERFACE = "udp_multicast"
_ALL_SCOPES = ("harness", "emulator", "dut")


@dataclass(frozen=True)
class BusConfig:
    """Which bus to open.  ``channel`` / ``port`` None on udp_multicast means "pick unique ones".

    Every field is a declared setting (:mod:`hil_shared.settings`): ``hil run`` has them as
    ``--bus-interface`` etc., a DUT process reads them from ``HIL_CAN_*``.
    """

    interface: str = setting(DEFAULT_INTERFACE, "python-can interface: udp_multicast (this host only), "
                             "socketcan, pcan, kvaser, ...", type=str, env=ENV_INTERFACE, scopes=_ALL_SCOPES)
    channel: str | None = setting(None, "bus channel: an ff11:: multicast group on udp_multicast (default: a "
                                  "fresh one per run), vcan0 or can0 on socketcan", type=str, env=ENV_CHANNEL,
                                  scopes=_ALL_SCOPES, metavar="CHANNEL")
    port: int | None = setting(None, "UDP port on udp_multicast (default: a fresh one per run)", type=int,
                               min=1, max=65535, env=ENV_PORT, scopes=_ALL_SCOPES)
    bitrate: int = setting(1_000_000, "nominal bit rate (bus load figures; real interfaces)", type=int,
                           unit="bit/s", min=10_000, max=8_000_000, env=ENV_BITRATE, scopes=_ALL_SCOPES)
    options: Mapping[str, Any] = setting({}, "extra python-can keyword arguments, a JSON object",
                                         kind="json", type=dict, env=ENV_OPTIONS, scopes=_ALL_SCOPES)

    def __post_init__(self) -> None:
        settings.check(self, "bus")

    def resolved(self) -> "BusConfig":
        """A config with a concrete channel (and port): unique ones for udp_multicast."""
        if is_udp_wire(self.interface):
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
        """Environment variables that tell a DUT process this bus (see docs/dut.md).

        ``HIL_CAN_*`` (the declared settings) and python-can's own ``CAN_INTERFACE``,
        ``CAN_CHANNEL`` and ``CAN_CONFIG`` (JSON of the keyword arguments :func:`open_bus`
        passes: port, hop limit, FD, options), so that ``can.Bus()`` with no arguments
        joins the run's bus.
        """
        cfg = self.resolved()
        env = settings.to_env(cfg)
        env.update({PYTHON_CAN_ENV_INTERFACE: cfg.interface, PYTHON_CAN_ENV_CHANNEL: str(cfg.channel),
                    PYTHON_CAN_ENV_CONFIG: json.dumps(bus_kwargs(cfg), sort_keys=True)})
        return env

    @classmethod
    def from_env(cls, environ: Mapping[str, str] | None = None) -> "BusConfig":
        """The bus described by ``HIL_CAN_*`` environment variables."""
        return settings.load(cls, environ=environ, where="bus")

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


def is_udp_wire(interface: str) -> bool:
    """Whether ``interface`` names python-can's udp_multicast wire (its own backend or ``hil_udp``)."""
    return interface in ("udp_multicast", udp_interface.INTERFACE_NAME)


def bus_kwargs(config: BusConfig) -> dict[str, Any]:
    """The python-can keyword arguments (besides interface and channel) that open this bus."""
    cfg = config.resolved()
    kwargs: dict[str, Any] = dict(cfg.options)
    if is_udp_wire(cfg.interface):
        kwargs.setdefault("port", cfg.port)
        kwargs.setdefault("hop_limit", 1)
        # Receive FD frames too, so that a misbehaving node's FD frames are counted, not silently lost.
        kwargs.setdefault("fd", True)
    elif cfg.interface not in ("socketcan", "virtual"):
        kwargs.setdefault("bitrate", cfg.bitrate)
    return kwargs


def open_bus(config: BusConfig, node: str = "can") -> can.BusABC:
    """Open the python-can bus ``config`` names (resolved first).

    On the udp_multicast wire that is the ``hil_udp`` interface (``node`` names its sender
    tag); python-can finds it by its entry point, or, in a source tree that was never
    installed, it is opened directly.  Any other interface is python-can's own.
    """
    cfg = config.resolved()
    kwargs = bus_kwargs(cfg)
    interface = cfg.interface
    if is_udp_wire(cfg.interface):
        interface = udp_interface.INTERFACE_NAME
        kwargs["node"] = node
    try:
        try:
            return can.Bus(interface=interface, channel=cfg.channel, **kwargs)
        except can.CanInterfaceNotImplementedError:
            if interface != udp_interface.INTERFACE_NAME or interface in can.interfaces.BACKENDS:
                raise
            return udp_interface.HilUdpMulticastBus(channel=cfg.channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as err:
        raise HilError(f"cannot open CAN bus {cfg.describe()}: {err}") from err


class BusEndpoint:
    """One node's connection to the bus.

    ``node`` names the frames this endpoint sends.  On the udp_multicast wire the
    ``hil_udp`` bus itself drops and counts the node's own echoes (the loopback hands them
    back) and the datagrams it cannot unpack; other backends (socketcan, virtual) do not
    hand a sender its own frames back.
    """

    def __init__(self, config: BusConfig, node: str) -> None:
        self.config = config.resolved()
        self.node = node
        self.bus = open_bus(self.config, node)
        self._udp = isinstance(self.bus, udp_interface.HilUdpMulticastBus)
        self._undecodable = 0
        self.send_errors = 0
        self._fileno = self._get_fileno()
        self._closed = False
        #: frames taken by :meth:`wait_readable` on a bus without a file descriptor (python-can's virtual)
        self._pending: list[can.Message] = []

    @property
    def own_echo(self) -> int:
        """This node's own frames handed back by the bus and dropped."""
        return self.bus.own_echoes if self._udp else 0

    @property
    def undecodable(self) -> int:
        """Frames the backend could not unpack (counted, never raised)."""
        return self._undecodable + (self.bus.undecodable if self._udp else 0)

    def kernel_rx_drops(self) -> int | None:
        """Datagrams the kernel dropped on the bus socket (udp wire); None where unknown."""
        return self.bus.kernel_rx_drops() if self._udp else None

    def _get_fileno(self) -> int:
        try:
            fd = self.bus.fileno()
        except (NotImplementedError, AttributeError):
            return -1
        return fd if isinstance(fd, int) else -1

    def send(self, msg: can.Message) -> bool:
        """Send one frame; returns False (and counts) if the backend refused it."""
        try:
            self.bus.send(msg)
        except (can.CanError, OSError, ValueError, TypeError):
            self.send_errors += 1
            return False
        return True

    def recv(self, timeout: float | None = 0.0) -> can.Message | None:
        """One foreign frame, or None if none arrived within ``timeout`` s (None: wait for ever)."""
        if self._pending:
            return self._pending.pop(0)
        while True:
            try:
                msg = self.bus.recv(timeout)
            except (can.CanError, OSError, ValueError, TypeError):
                self._undecodable += 1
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
        if self._pending:
            return True
        if self._fileno < 0:  # no descriptor to wait on (python-can's virtual bus): wait in its queue
            msg = self.recv(timeout)
            if msg is None:
                return False
            self._pending.append(msg)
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
