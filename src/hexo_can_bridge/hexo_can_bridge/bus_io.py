"""Open, read and write the CAN interface; survive it disappearing.

`BusIO` wraps a python-can Bus:
* open failures and receive errors (interface down, deleted, bus error) close the bus and retry
  the open with exponential backoff (`backoff_initial` doubling up to `backoff_max`); the backoff
  resets only once a frame was received again (on Linux, binding to a down interface succeeds
  and fails on the first read, so "open worked" does not yet mean "recovered").
* socketcan: frames are read with our own recvmsg so that, besides the kernel receive timestamp
  (SO_TIMESTAMPNS), the kernel's per-socket drop counter (SO_RXQ_OVFL) is read: frames the kernel
  discarded because this process read too slowly are counted, not silently lost. The socket
  receive buffer is sized with SO_RCVBUFFORCE (falls back to SO_RCVBUF, capped by rmem_max) so a
  slow moment (GC, a TCG VM) does not overflow it; the size obtained is reported.
* any other interface (virtual, for tests): the interface's own recv() and timestamps.
Nothing here raises to the caller: `recv` returns a Message or None, `send` returns True/False.
"""
from __future__ import annotations

import errno
import select
import socket
import struct
import threading
import time
from typing import Callable

import can

SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
CANFD_MTU = 72
CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG = 0x80000000, 0x40000000, 0x20000000
_FRAME_HEADER = struct.Struct("=IBB2x")
_TIMESPEC = struct.Struct("@ll")


def _ancillary_size() -> int:
    try:
        return socket.CMSG_SPACE(_TIMESPEC.size) + socket.CMSG_SPACE(4)
    except AttributeError:  # non-Linux platform: no socketcan anyway
        return 0


class BusIO:
    """A self-healing CAN bus handle (see module docstring)."""

    def __init__(self, interface: str = "socketcan", channel: str = "vcan0", *, rcvbuf_bytes: int = 4 << 20,
                 backoff_initial: float = 0.05, backoff_max: float = 1.0, bus_kwargs: dict | None = None,
                 bus_factory: Callable[..., can.BusABC] | None = None, clock=time.monotonic, sleep=time.sleep,
                 log: Callable[[str, str], None] | None = None):
        self.interface = interface
        self.channel = channel
        self.rcvbuf_bytes = int(rcvbuf_bytes)
        self.backoff_initial = backoff_initial
        self.backoff_max = backoff_max
        self.bus_kwargs = dict(bus_kwargs or {})
        self.bus_factory = bus_factory or can.Bus
        self.clock = clock
        self.sleep = sleep
        self.log = log or (lambda key, text: None)
        self._lock = threading.Lock()
        self._bus: can.BusABC | None = None
        self._sock: socket.socket | None = None  # raw socketcan socket when we read it ourselves
        self._backoff = backoff_initial
        self._next_open = 0.0
        self._drops_base = 0  # drops of sockets closed before
        self._drops_now = 0  # cumulative drops of the current socket (SO_RXQ_OVFL)
        self.open_count = 0
        self.open_failures = 0
        self.receive_errors = 0
        self.send_failures = 0
        self.rcvbuf_obtained = 0
        self.last_error = ""
        self._anc = _ancillary_size()
        # A send that found the interface gone (set by the tx thread, acted on by recv): the
        # kernel reports ENETDOWN once per socket, to whichever call comes first, so when a send
        # consumes it the receive side never sees it and would not reopen.
        self._send_link_error = ""

    # ---------------------------------------------------------------- state
    @property
    def connected(self) -> bool:
        return self._bus is not None

    @property
    def kernel_drops(self) -> int:
        return self._drops_base + self._drops_now

    @property
    def reopen_count(self) -> int:
        return max(0, self.open_count - 1)

    def info(self) -> dict:
        return {"interface": self.interface, "channel": self.channel, "connected": self.connected,
                "reopen_count": self.reopen_count, "open_failures": self.open_failures,
                "receive_errors": self.receive_errors, "kernel_drops": self.kernel_drops,
                "send_failures": self.send_failures, "rcvbuf_bytes": self.rcvbuf_obtained,
                "last_error": self.last_error}

    # ---------------------------------------------------------------- open / close
    def open(self) -> bool:
        """Try to open now; on failure schedule the next attempt with backoff. Returns success."""
        try:
            bus = self.bus_factory(interface=self.interface, channel=self.channel, **self.bus_kwargs)
        except Exception as exc:  # python-can raises CanError/OSError/ValueError depending on backend
            self.open_failures += 1
            self._failed(f"cannot open {self.interface}:{self.channel}: {exc}", "open")
            return False
        sock = None
        bus_socket = getattr(bus, "socket", None)  # SocketcanBus has one; BusABC does not declare it
        if self.interface == "socketcan" and isinstance(bus_socket, socket.socket):
            sock = bus_socket
            self._size_buffer(sock)
            try:
                sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
            except OSError as exc:
                self.log("rxq_ovfl", f"SO_RXQ_OVFL unavailable, kernel drops not counted: {exc}")
        with self._lock:
            self._bus, self._sock = bus, sock
            self._drops_now = 0
        self.open_count += 1
        if self.open_count > 1:
            self.log("reopen", f"reopened {self.interface}:{self.channel} (open #{self.open_count})")
        return True

    def _size_buffer(self, sock: socket.socket) -> None:
        for opt in (SO_RCVBUFFORCE, socket.SO_RCVBUF):
            try:
                sock.setsockopt(socket.SOL_SOCKET, opt, self.rcvbuf_bytes)
                break
            except OSError:
                continue
        self.rcvbuf_obtained = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        if self.rcvbuf_obtained < self.rcvbuf_bytes:
            self.log("rcvbuf", f"socket receive buffer {self.rcvbuf_obtained} B < requested {self.rcvbuf_bytes} B "
                               f"(raise net.core.rmem_max or run with CAP_NET_ADMIN)")

    def close(self) -> None:
        with self._lock:
            bus, self._bus, self._sock = self._bus, None, None
            self._drops_base += self._drops_now
            self._drops_now = 0
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:
                pass

    def _failed(self, text: str, key: str) -> None:
        self.last_error = text
        self.log(key, text + f"; retrying in {self._backoff:.2f} s")
        self._next_open = self.clock() + self._backoff
        self._backoff = min(self._backoff * 2.0, self.backoff_max)

    # ---------------------------------------------------------------- receive
    def recv(self, timeout: float = 0.05) -> can.Message | None:
        """One frame (error frames included) or None after `timeout`; never raises."""
        if self._bus is None:
            wait = self._next_open - self.clock()
            if wait > 0:
                self.sleep(min(wait, timeout))
                return None
            if not self.open():
                return None
        bus, sock = self._bus, self._sock
        if bus is None:
            return None
        if self._send_link_error:
            text, self._send_link_error = self._send_link_error, ""
            self.receive_errors += 1
            self.close()
            self._failed(text, "recv")
            return None
        try:
            msg = self._recv_socketcan(sock, timeout) if sock is not None else bus.recv(timeout)
        except Exception as exc:  # CanOperationError (ENETDOWN, ENODEV, ...), OSError, bad frames
            self.receive_errors += 1
            self.close()
            self._failed(f"receive on {self.interface}:{self.channel} failed: {exc}", "recv")
            return None
        if msg is not None:
            self._backoff = self.backoff_initial
        return msg

    def _recv_socketcan(self, sock: socket.socket, timeout: float) -> can.Message | None:
        ready, _, _ = select.select([sock], [], [], timeout)
        if not ready:
            return None
        try:  # non-blocking: select may have woken for an error another thread consumed
            cf, ancdata, _flags, _addr = sock.recvmsg(CANFD_MTU, self._anc, socket.MSG_DONTWAIT)
        except BlockingIOError:
            return None
        timestamp = None
        for level, kind, data in ancdata:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                sec, nsec = _TIMESPEC.unpack_from(data)
                timestamp = sec + nsec * 1e-9
            elif level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL and len(data) >= 4:
                self._drops_now = struct.unpack_from("=I", data)[0]
        can_id, length, _fd_flags = _FRAME_HEADER.unpack_from(cf)
        is_ext = bool(can_id & CAN_EFF_FLAG)
        return can.Message(
            timestamp=time.time() if timestamp is None else timestamp,
            arbitration_id=can_id & (0x1FFFFFFF if is_ext or can_id & CAN_ERR_FLAG else 0x7FF),
            is_extended_id=is_ext, is_remote_frame=bool(can_id & CAN_RTR_FLAG),
            is_error_frame=bool(can_id & CAN_ERR_FLAG), is_fd=len(cf) == CANFD_MTU,
            dlc=length, data=cf[8:8 + length], channel=self.channel, check=False)

    # ---------------------------------------------------------------- send
    def send(self, frame_id: int, data: bytes) -> bool:
        """Send a standard-ID data frame; False (counted) when the bus is down or the send fails."""
        bus = self._bus
        if bus is None:
            self.send_failures += 1
            return False
        try:
            bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False), timeout=0.001)
            return True
        except Exception as exc:
            self.send_failures += 1
            code = getattr(exc, "error_code", None)
            why = errno.errorcode.get(code, str(code)) if isinstance(code, int) else ""
            self.log("send", f"send 0x{frame_id:X} failed {why}: {exc}")
            if code in (errno.ENETDOWN, errno.ENODEV, errno.ENXIO):
                self._send_link_error = f"send on {self.interface}:{self.channel} failed: {exc}"
            return False
