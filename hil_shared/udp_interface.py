"""``hil_udp``: a python-can interface on python-can's own ``udp_multicast`` wire, made for lockstep speed.

Registered under python-can's ``can.interface`` entry-point group (``pyproject.toml``), so any
program opens it the ordinary way::

    bus = can.Bus(interface="hil_udp", channel="ff11::1234", port=50001)

It is what :class:`hil_shared.bus.BusEndpoint` opens on the default bus (the emulator, the
reference DUT, the test host), through python-can's public API only (``send``, ``recv``,
``fileno``, ``shutdown``).  The datagrams are python-can's ``udp_multicast`` ones byte for byte
(a msgpack map; ``can.interfaces.udp_multicast.utils.pack_message``), so a plain
``can.Bus(interface="udp_multicast")`` peer and the C kit's ``hil_bus.c`` talk to it unchanged.
What it adds over python-can's backend, each measured on the lockstep hot path
(``docs/timing.md``, "The bus fast path"):

* **own frames dropped before unpacking.**  udp_multicast hands every sender its own datagrams
  back; this bus writes a sender tag (``node-pid-random``) into the ``channel`` field of what it
  sends and drops a datagram carrying that tag by a byte search, without msgpack.  Counted in
  :attr:`own_echoes`.
* **only its own group.**  ``IPV6_MULTICAST_ALL`` = 0 before the group is joined, so two runs that
  drew the same port never hear each other (the kernel's default delivers every group joined by
  any socket on the host to a socket bound to ``[::]:port``).
* **never raises for a bad datagram.**  One that python-can would refuse is counted in
  :attr:`undecodable` and skipped: the sender is untrusted.
* **cheap sends and receives.**  The msgpack map is assembled from a header cached per frame kind
  plus the payload; received datagrams laid out like that skip msgpack too (fields cached per
  header bytes, validated by one full unpack the first time).  Sent ``timestamp`` is 0.0 (python-can
  receivers replace it with their receive time, as this bus does).
* a large receive buffer (8 MiB, ``SO_RCVBUFFORCE`` where permitted), and :meth:`kernel_rx_drops`:
  how many datagrams the kernel dropped on the socket (frame loss the rolling counters then show).
"""

from __future__ import annotations

import os
import secrets
import select
import socket
import struct
import sys
import time
from typing import Any

import can
import msgpack

__all__ = ["HilUdpMulticastBus", "INTERFACE_NAME", "socket_rx_drops"]

#: the name python-can knows this interface by (``can.Bus(interface=INTERFACE_NAME)``)
INTERFACE_NAME = "hil_udp"
#: Linux ``IPV6_MULTICAST_ALL`` (include/uapi/linux/in6.h; Python's socket module does not name it)
IPV6_MULTICAST_ALL = getattr(socket, "IPV6_MULTICAST_ALL", 29)
RCVBUF_BYTES = 8 * 1024 * 1024
MAX_DATAGRAM = 4096

_KEYS_BEFORE_DATA = ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame",
                     "channel", "dlc")
_DATA_MARK = b"\xa4data\xc4"  # msgpack: the key "data" then a bin8 value


class HilUdpMulticastBus(can.BusABC):
    """python-can's ``udp_multicast`` wire on IPv6, with own-echo dropping and counters.

    :param channel: the IPv6 multicast group (``ff11::...`` keeps frames on this host).
    :param port: UDP port.
    :param hop_limit: IPv6 multicast hop limit (1: never routed).
    :param fd: receive CAN FD frames too (False: they are dropped, and sending one raises).
    :param receive_own_messages: hand this bus its own frames back (python-can's meaning; default no).
    :param node: a name for the sender tag in the ``channel`` field (default ``"can"``).
    :param receive_buffer: the socket's receive buffer in bytes.
    """

    def __init__(self, channel: str, port: int = 43113, hop_limit: int = 1, fd: bool = True,
                 receive_own_messages: bool = False, node: str = "can", receive_buffer: int = RCVBUF_BYTES,
                 **kwargs: Any) -> None:
        super().__init__(channel, **kwargs)
        self.channel_info = f"hil_udp {channel} port {port}"
        self._fd = bool(fd)
        self._own = bool(receive_own_messages)
        #: the sender tag this bus writes into the ``channel`` field of every frame it sends
        self.tag = f"{node}-{os.getpid()}-{secrets.token_hex(3)}"
        self._tag_bytes = msgpack.packb("channel") + msgpack.packb(self.tag)
        #: own datagrams the loopback delivered back, dropped unread
        self.own_echoes = 0
        #: datagrams python-can's unpacking would refuse, counted and skipped
        self.undecodable = 0
        self._sock = _open_socket(str(channel), int(port), int(hop_limit), int(receive_buffer))
        self._dest = (str(channel), int(port))
        self._fileno = self._sock.fileno()
        self._poller = select.poll()
        self._poller.register(self._fileno, select.POLLIN)
        self._headers: dict[tuple, tuple[bytes, bytes]] = {}
        self._rx_fields: dict[tuple, dict] = {}
        self._closed = False
        self._can_protocol = can.CanProtocol.CAN_FD if self._fd else can.CanProtocol.CAN_20

    # ------------------------------------------------------------------ send
    def _template(self, key: tuple) -> tuple[bytes, bytes]:
        arbitration_id, is_extended, is_remote, is_error, dlc, is_fd, brs, esi = key
        packb = msgpack.packb
        before = {"timestamp": 0.0, "arbitration_id": arbitration_id, "is_extended_id": is_extended,
                  "is_remote_frame": is_remote, "is_error_frame": is_error, "channel": self.tag, "dlc": dlc}
        after = {"is_fd": is_fd, "bitrate_switch": brs, "error_state_indicator": esi}
        head = b"\x8b" + b"".join(packb(k) + packb(v, use_bin_type=True) for k, v in before.items())
        head += packb("data")
        tail = b"".join(packb(k) + packb(v) for k, v in after.items())
        self._headers[key] = (head, tail)
        return head, tail

    def pack(self, msg: can.Message) -> bytes:
        """The datagram python-can's ``pack_message`` makes of ``msg`` with ``timestamp`` 0.0 and ``channel`` the tag."""
        key = (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.dlc,
               msg.is_fd, msg.bitrate_switch, msg.error_state_indicator)
        ht = self._headers.get(key)
        if ht is None:
            ht = self._template(key)
        data = bytes(msg.data)
        if len(data) > 255:
            raise can.CanOperationError(f"hil_udp: a payload of {len(data)} bytes is not a CAN frame")
        return b"".join((ht[0], b"\xc4", bytes((len(data),)), data, ht[1]))

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send one frame to the group (blocking; a short write or a socket error raises ``CanOperationError``)."""
        if msg.is_fd and not self._fd:
            raise can.CanOperationError("hil_udp: cannot send an FD frame on a bus opened with fd=False")
        data = self.pack(msg)
        try:
            sent = self._sock.sendto(data, self._dest)
        except OSError as err:
            raise can.CanOperationError(f"hil_udp: send to {self._dest[0]} port {self._dest[1]} failed: {err}") \
                from err
        if sent < len(data):
            raise can.CanOperationError(f"hil_udp: short write ({sent} of {len(data)} bytes)")

    # --------------------------------------------------------------- receive
    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next foreign frame within ``timeout`` s (0: only one waiting now; None: for ever)."""
        if self._poller.poll(0):
            msg = self._take_waiting()
            if msg is not None:
                return msg, True
        if timeout is not None and timeout <= 0.0:
            return None, True
        deadline = None if timeout is None else time.monotonic() + timeout
        fds = (self._fileno,)
        while True:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0.0:
                return None, True
            try:
                ready, _, _ = select.select(fds, (), (), left)
            except InterruptedError:
                continue
            except (OSError, ValueError) as err:
                raise can.CanOperationError(f"hil_udp: waiting on the socket failed: {err}") from err
            if ready:
                msg = self._take_waiting()
                if msg is not None:
                    return msg, True

    def _take_waiting(self) -> can.Message | None:
        """Read datagrams waiting now until a foreign, decodable frame (or none is left)."""
        sock = self._sock
        tag = self._tag_bytes
        while True:
            try:
                raw = sock.recv(MAX_DATAGRAM, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return None
            except OSError as err:
                raise can.CanOperationError(f"hil_udp: receive failed: {err}") from err
            if tag in raw and not self._own:
                self.own_echoes += 1
                continue
            try:
                msg = self._unpack(raw)
            except Exception:  # noqa: BLE001 - any malformed datagram is counted, never raised
                self.undecodable += 1
                continue
            if msg.is_fd and not self._fd:
                continue
            return msg

    def _unpack(self, raw: bytes) -> can.Message:
        """A datagram as a ``can.Message`` (raises on anything python-can's unpacking would refuse).

        Datagrams laid out like this bus's own (``... "data": bin8 payload, is_fd, ...``) whose
        fields around the payload were seen before skip msgpack: the fields are cached per
        (bytes before the payload, payload length, bytes after), validated once by a full unpack
        with ``check=True``.
        """
        i = raw.find(_DATA_MARK)
        if i > 0:
            n = raw[i + 6] if len(raw) > i + 6 else -1
            key = (raw[:i], n, raw[i + 7 + n:])
            fields = self._rx_fields.get(key)
            if fields is not None:
                return can.Message(timestamp=time.time(), data=raw[i + 7:i + 7 + n], check=False, **fields)
        d = msgpack.unpackb(raw, raw=False)
        if not isinstance(d, dict):
            raise ValueError("hil_udp: datagram is not a msgpack map")
        d["timestamp"] = time.time()
        msg = can.Message(check=True, **d)
        if i > 0 and len(self._rx_fields) < 256 and isinstance(d.get("data"), bytes) and len(d["data"]) == n:
            del d["timestamp"], d["data"]
            self._rx_fields[key] = d
        return msg

    # ------------------------------------------------------------ the rest
    def fileno(self) -> int:
        """The socket's file descriptor (to wait on with ``select``)."""
        return self._fileno

    def kernel_rx_drops(self) -> int | None:
        """Datagrams the kernel dropped on this socket (receive buffer full); None where unknown."""
        return None if self._closed else socket_rx_drops(self._fileno)

    def shutdown(self) -> None:
        """Close the socket; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        super().shutdown()
        try:
            self._sock.close()
        except OSError:
            pass


def _open_socket(group: str, port: int, hop_limit: int, receive_buffer: int) -> socket.socket:
    """A UDP socket bound to ``[::]:port`` that hears only ``group`` (joined) and sends to it."""
    try:
        raw_group = socket.inet_pton(socket.AF_INET6, group)
    except OSError as err:
        raise can.CanInitializationError(f"hil_udp: channel {group!r} is not an IPv6 address") from err
    if raw_group[0] != 0xFF:
        raise can.CanInitializationError(f"hil_udp: channel {group!r} is not an IPv6 multicast group (ff00::/8)")
    sock = socket.socket(socket.AF_INET6, socket.SOCK_DGRAM)
    try:
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_HOPS, struct.pack("@I", hop_limit))
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_MULTICAST_LOOP, 1)
        # python-can's udp_multicast peers bind the same port the same way
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        if hasattr(socket, "SO_REUSEPORT"):
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
        for option in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):
            if option is None:
                continue
            try:
                sock.setsockopt(socket.SOL_SOCKET, option, receive_buffer)
                break
            except OSError:
                continue
        if sys.platform.startswith("linux"):
            try:  # before bind: no other group's datagram can be queued in between
                sock.setsockopt(socket.IPPROTO_IPV6, IPV6_MULTICAST_ALL, 0)
            except OSError:
                pass  # a kernel before 4.20: isolation rests on the random port
        sock.bind(("", port))
        sock.setsockopt(socket.IPPROTO_IPV6, socket.IPV6_JOIN_GROUP, raw_group + struct.pack("@I", 0))
    except OSError as err:
        sock.close()
        raise can.CanInitializationError(f"hil_udp: cannot open group {group} port {port}: {err}") from err
    return sock


def socket_rx_drops(fileno: int) -> int | None:
    """Datagrams the kernel dropped on UDP socket ``fileno`` (its ``drops`` column in /proc/self/net/udp6|udp)."""
    try:
        inode = str(os.fstat(fileno).st_ino)
    except (OSError, TypeError, ValueError):
        return None
    for table in ("udp6", "udp"):
        try:
            with open(f"/proc/self/net/{table}") as fh:
                lines = fh.read().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            cols = line.split()
            if len(cols) > 12 and cols[9] == inode:
                return int(cols[12])
    return None
