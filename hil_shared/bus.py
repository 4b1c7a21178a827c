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
On ``udp_multicast`` it reads and writes python-can's datagrams itself
(:class:`_MulticastWire`, same wire format): own echoes are recognised by
their sender tag in the raw bytes and never unpacked, and sends reuse a
msgpack header cached per frame kind (``docs/timing.md``, "The bus fast path").
"""

from __future__ import annotations

import json
import os
import secrets
import select
import socket
import sys
import time
from dataclasses import dataclass, replace
from typing import Any, Mapping

import can

from hil_shared import settings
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
UDP_RCVBUF_BYTES = 8 * 1024 * 1024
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


def bus_kwargs(config: BusConfig) -> dict[str, Any]:
    """The python-can keyword arguments (besides interface and channel) that open this bus."""
    cfg = config.resolved()
    kwargs: dict[str, Any] = dict(cfg.options)
    if cfg.interface == "udp_multicast":
        kwargs.setdefault("port", cfg.port)
        kwargs.setdefault("hop_limit", 1)
        # Receive FD frames too, so that a misbehaving node's FD frames are counted, not silently lost.
        kwargs.setdefault("fd", True)
    elif cfg.interface not in ("socketcan", "virtual"):
        kwargs.setdefault("bitrate", cfg.bitrate)
    return kwargs


def open_bus(config: BusConfig) -> can.BusABC:
    """Open the python-can bus ``config`` names (resolved first)."""
    cfg = config.resolved()
    kwargs = bus_kwargs(cfg)
    try:
        bus = can.Bus(interface=cfg.interface, channel=cfg.channel, **kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as err:
        raise HilError(f"cannot open CAN bus {cfg.describe()}: {err}") from err
    if cfg.interface == "udp_multicast":
        _enlarge_receive_buffer(bus)
        _only_own_groups(bus)
    return bus


def _multicast_socket(bus: can.BusABC) -> socket.socket | None:
    return getattr(getattr(bus, "_multicast", None), "_socket", None)


#: Linux ``IPV6_MULTICAST_ALL`` (include/uapi/linux/in6.h; Python's socket module does not name it)
IPV6_MULTICAST_ALL = getattr(socket, "IPV6_MULTICAST_ALL", 29)


def _only_own_groups(bus: can.BusABC) -> bool:
    """Deliver to this socket only the groups it joined (``IPV6_MULTICAST_ALL`` = 0); True if set.

    python-can binds its socket to ``[::]:port``.  With the kernel's default
    (``IPV6_MULTICAST_ALL`` = 1) such a socket receives every multicast datagram
    to that port for any group *any* socket on the host joined, so two runs that
    drew the same port would hear each other.  Set after python-can made the
    socket (it offers no hook); where the option does not exist (not Linux, a
    kernel before 4.20) the bus still works and isolation rests on the random port.
    Datagrams queued in the moment between python-can's bind and the option are
    dropped: they may be another run's (seen once: one foreign ForceSetpoint).
    """
    sock = _multicast_socket(bus)
    if sock is None or not sys.platform.startswith("linux"):
        return False
    try:
        sock.setsockopt(socket.IPPROTO_IPV6, IPV6_MULTICAST_ALL, 0)
    except OSError:
        return False
    _drop_queued(sock)
    return True


def _drop_queued(sock: socket.socket) -> int:
    """Read and drop every datagram already queued on ``sock`` (never blocks); how many."""
    dropped = 0
    while True:
        try:
            sock.recv(65536, socket.MSG_DONTWAIT)
        except (BlockingIOError, InterruptedError):
            return dropped
        except OSError:
            return dropped
        dropped += 1


def _enlarge_receive_buffer(bus: can.BusABC) -> None:
    sock = _multicast_socket(bus)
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


class _MulticastWire:
    """Raw datagram I/O for python-can's ``udp_multicast`` wire format (msgpack maps).

    Bypasses python-can's per-frame ``select`` + ``recvmsg`` + unpack on the
    receive side and its dict building + ``packb`` on the send side, while
    staying byte-compatible with it: any python-can ``udp_multicast`` peer
    reads what this sends, and this reads what any peer sends.

    * receive: ``recv(MSG_DONTWAIT)`` on python-can's own socket; a datagram
      that carries this node's sender tag (the packed ``"channel": tag``
      pair, found in the raw bytes) is an own echo and is dropped *before*
      any msgpack work; only foreign datagrams are unpacked.
    * send: the msgpack map is assembled from a header cached per frame kind
      (id, flags, dlc) plus the payload; the ``timestamp`` field is sent as
      0.0 (python-can receivers replace it with their receive time anyway).
    """

    KEYS_BEFORE_DATA = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame",
                        "channel", "dlc")
    KEYS_AFTER_DATA = ("is_fd", "bitrate_switch", "error_state_indicator")

    def __init__(self, bus: can.BusABC, tag: str) -> None:
        import msgpack

        self._msgpack = msgpack
        mc = bus._multicast  # python-can internals: checked here once, so a version change fails loudly
        self.sock: socket.socket = mc._socket
        self.dest = mc._send_destination
        self.max_buffer = int(getattr(mc, "max_buffer", 4096))
        self.sock.settimeout(None)  # blocking sends (recv uses MSG_DONTWAIT); python-can may re-set it
        self.tag = tag
        self.tag_bytes = msgpack.packb("channel") + msgpack.packb(tag)
        self._headers: dict[tuple, tuple[bytes, bytes]] = {}
        self._unpackb = msgpack.unpackb
        self._dontwait = socket.MSG_DONTWAIT
        self._poller = select.poll()
        self._poller.register(self.sock, select.POLLIN)
        self._rx_fields: dict[tuple, dict] = {}

    def _template(self, key: tuple) -> tuple[bytes, bytes]:
        arbitration_id, is_extended, is_remote, is_error, dlc, is_fd, brs, esi = key
        packb = self._msgpack.packb
        before = {"timestamp": 0.0, "arbitration_id": arbitration_id, "is_extended_id": is_extended,
                  "is_remote_frame": is_remote, "is_error_frame": is_error, "channel": self.tag, "dlc": dlc}
        after = {"is_fd": is_fd, "bitrate_switch": brs, "error_state_indicator": esi}
        head = b"\x8b" + b"".join(packb(k) + packb(v, use_bin_type=True) for k, v in before.items())
        head += packb("data")
        tail = b"".join(packb(k) + packb(v) for k, v in after.items())
        self._headers[key] = (head, tail)
        return head, tail

    def pack(self, msg: can.Message) -> bytes:
        """The datagram python-can's ``pack_message`` would make (timestamp 0.0, channel = tag)."""
        key = (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.dlc,
               msg.is_fd, msg.bitrate_switch, msg.error_state_indicator)
        ht = self._headers.get(key)
        if ht is None:
            ht = self._template(key)
        data = bytes(msg.data)
        return b"".join((ht[0], b"\xc4", bytes((len(data),)), data, ht[1]))

    def send(self, msg: can.Message) -> None:
        data = self.pack(msg)
        if self.sock.sendto(data, self.dest) < len(data):
            raise OSError(f"udp_multicast send: short write of {len(data)} bytes")

    def readable(self) -> bool:
        """Whether a datagram is waiting (``poll(0)``: cheaper than a failing non-blocking recv)."""
        return bool(self._poller.poll(0))

    def recv_raw(self) -> bytes | None:
        """One datagram waiting now, or None (never blocks)."""
        try:
            return self.sock.recv(self.max_buffer, self._dontwait)
        except (BlockingIOError, InterruptedError):
            return None

    def unpack(self, raw: bytes) -> can.Message:
        """A foreign datagram as a can.Message (raises on anything python-can would refuse).

        Datagrams laid out like ours (``... "data": bin8 payload, is_fd, ...``)
        whose fields around the payload were seen before skip msgpack: the
        fields are cached per (bytes before the payload, payload length,
        bytes after), validated once by a full unpack with ``check=True``.
        """
        i = raw.find(b"\xa4data\xc4")
        if i > 0:
            n = raw[i + 6] if len(raw) > i + 6 else -1
            key = (raw[:i], n, raw[i + 7 + n:])
            fields = self._rx_fields.get(key)
            if fields is not None:
                return can.Message(timestamp=time.time(), data=raw[i + 7:i + 7 + n], check=False, **fields)
        d = self._unpackb(raw, raw=False)
        d["timestamp"] = time.time()
        msg = can.Message(check=True, **d)
        if i > 0 and len(self._rx_fields) < 256 and isinstance(d.get("data"), bytes) and len(d["data"]) == n:
            del d["timestamp"], d["data"]
            self._rx_fields[key] = d
        return msg


class BusEndpoint:
    """One node's connection to the bus.

    ``node`` tags the frames this endpoint sends (in the ``channel`` field that
    udp_multicast carries), so the echo of its own frames can be dropped.
    On udp_multicast the endpoint reads and writes the raw datagrams itself
    (:class:`_MulticastWire`): own echoes are recognised by their tag in the
    raw bytes and never unpacked.  Other interfaces go through python-can.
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
        self._wire: _MulticastWire | None = None
        if self._echoes and getattr(self.bus, "_multicast", None) is not None:
            self._wire = _MulticastWire(self.bus, self._tag)
        #: frames taken by :meth:`wait_readable` on a bus without a file descriptor (python-can's virtual)
        self._pending: list[can.Message] = []

    def _get_fileno(self) -> int:
        try:
            fd = self.bus.fileno()
        except (NotImplementedError, AttributeError):
            return -1
        return fd if isinstance(fd, int) else -1

    def send(self, msg: can.Message) -> bool:
        """Send one frame; returns False (and counts) if the backend refused it."""
        wire = self._wire
        try:
            if wire is not None:
                wire.send(msg)
            else:
                if self._echoes:
                    msg.channel = self._tag
                self.bus.send(msg)
        except (can.CanError, OSError, ValueError, TypeError):
            self.send_errors += 1
            return False
        return True

    def _recv_now(self) -> can.Message | None:
        """udp_multicast: the next foreign frame waiting now, or None (never blocks)."""
        wire = self._wire
        if not wire.readable():
            return None
        tag = wire.tag_bytes
        while True:
            raw = wire.recv_raw()
            if raw is None:
                return None
            if tag in raw:
                self.own_echo += 1
                continue
            try:
                return wire.unpack(raw)
            except Exception:  # noqa: BLE001 - any malformed datagram is counted, never raised
                self.undecodable += 1

    def recv(self, timeout: float | None = 0.0) -> can.Message | None:
        """One foreign frame, or None if none arrived within ``timeout`` s (None: wait for ever)."""
        if self._pending:
            return self._pending.pop(0)
        if self._wire is not None:
            msg = self._recv_now()
            if msg is not None or timeout == 0.0:
                return msg
            deadline = None if timeout is None else time.monotonic() + max(timeout, 0.0)
            while True:
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0.0:
                    return None
                try:
                    ready, _, _ = select.select([self._fileno], [], [], left)
                except InterruptedError:
                    continue
                except (OSError, ValueError):
                    return None
                if ready:
                    msg = self._recv_now()
                    if msg is not None:
                        return msg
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
