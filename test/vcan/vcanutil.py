"""Small helpers for tests over a REAL SocketCAN vcan interface (the `vcan` group).

Kernel facts these helpers rely on (checked by test_vcan_bus.py on Linux 6.1):
* `SO_RCVBUF` stores twice the requested size, capped at 2 * net.core.rmem_max;
  `SO_RCVBUFFORCE` (CAP_NET_ADMIN, e.g. root in the VM) ignores the cap.
* A CAN_RAW socket whose receive queue is full drops the frame and counts it in the socket's
  `sk_drops`. That counter is readable at any time with `SO_MEMINFO` (`socket_drops`), and it is
  attached as `SO_RXQ_OVFL` ancillary data to every frame queued AFTER a drop: a reader using
  SO_RXQ_OVFL learns about drops only with the next frame that arrives, never while the bus is
  silent. The interface counters (`link_stats`, `ip -s link`) do NOT see socket drops.
* `ip link set <if> down`: a bound socket gets ENETDOWN once (on the next receive; select()
  reports it readable), sends fail with ENETDOWN while down; after `up` the SAME socket works
  again. Deleting the interface: the socket gets ENODEV and is unbound for good (sends: ENXIO);
  only a new socket bound to the re-created interface receives again.
"""
from __future__ import annotations

import contextlib
import os
import pathlib
import shutil
import socket
import struct
import subprocess
import time
from dataclasses import dataclass
from typing import Callable, Iterator

CHANNEL = os.environ.get("HEXO_VCAN_CHANNEL", "vcan0")
ARPHRD_CAN = 280  # /sys/class/net/<if>/type of a CAN interface
IFF_UP = 0x1
SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40)
SO_RCVBUFFORCE = getattr(socket, "SO_RCVBUFFORCE", 33)
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)
SO_MEMINFO = 55  # linux/sock_diag: u32[SK_MEMINFO_VARS]; index 8 = SK_MEMINFO_DROPS
SK_MEMINFO_DROPS = 8
CAN_EFF_FLAG, CAN_RTR_FLAG, CAN_ERR_FLAG = 0x80000000, 0x40000000, 0x20000000
CAN_FRAME = struct.Struct("=IB3x8s")  # struct can_frame: can_id, len, pad/res, data[8]
_TIMESPEC = struct.Struct("@ll")


class VcanUnavailable(RuntimeError):
    """No usable SocketCAN interface; the message says why (used as the skip reason)."""


@dataclass(frozen=True)
class RawFrame:
    """One frame read with `recv_frame`: id without flags, payload, kernel timestamp (s, wall
    clock) and the socket's cumulative drop count when the kernel attached it (else None)."""
    can_id: int
    data: bytes
    timestamp: float | None
    drops: int | None
    is_extended: bool = False
    is_error: bool = False


# ---------------------------------------------------------------- environment
def in_vm() -> bool:
    """True inside the virtme-ng VM of tools/vcan_vm.sh."""
    return os.environ.get("HEXO_IN_VM") == "1"


def calibration_seconds() -> float:
    """Time of a fixed pure-Python loop; guest/host ratio = the VM's Python slowdown."""
    start = time.perf_counter()
    acc = 0
    for i in range(300_000):
        acc += i * i % 7
    return time.perf_counter() - start


def timeout_scale() -> float:
    """Factor to stretch waiting times by: the VM's measured Python slowdown (>= 1, 1 natively).

    Use it for how long to WAIT for something (never for a pass/fail threshold on speed)."""
    try:
        return max(1.0, float(os.environ.get("HEXO_VCAN_SLOWDOWN", "1")))
    except ValueError:
        return 1.0


def artifacts_dir() -> pathlib.Path:
    """Where process logs of this session go (results/vcan/artifacts in the VM, kept after it)."""
    path = pathlib.Path(os.environ.get("HEXO_VCAN_ARTIFACTS", "/tmp/hexo-vcan-artifacts"))
    path.mkdir(parents=True, exist_ok=True)
    return path


def is_root() -> bool:
    return os.geteuid() == 0


def wait_until(predicate: Callable[[], bool], timeout: float, interval: float = 0.02) -> bool:
    """Poll `predicate` until true or `timeout` (already scaled by the caller) elapses."""
    deadline = time.monotonic() + timeout
    while True:
        if predicate():
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(interval)


# ---------------------------------------------------------------- the link
def _sys(channel: str, name: str) -> str:
    return (pathlib.Path("/sys/class/net") / channel / name).read_text().strip()


def link_exists(channel: str = CHANNEL) -> bool:
    return (pathlib.Path("/sys/class/net") / channel).exists()


def link_is_up(channel: str = CHANNEL) -> bool:
    return bool(int(_sys(channel, "flags"), 16) & IFF_UP)


def link_stats(channel: str = CHANNEL) -> dict[str, int]:
    """The interface counters that `ip -s link show` prints (rx/tx packets, dropped, errors)."""
    base = pathlib.Path("/sys/class/net") / channel / "statistics"
    return {p.name: int(p.read_text()) for p in base.iterdir()}


def ip(*args: str) -> None:
    """Run `ip ARGS...`, raising with ip's own message on failure."""
    tool = shutil.which("ip") or "/usr/sbin/ip"
    res = subprocess.run([tool, *args], capture_output=True, text=True, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"`ip {' '.join(args)}` failed ({res.returncode}): {res.stderr.strip()}")


def set_link(up: bool, channel: str = CHANNEL) -> None:
    """`ip link set CHANNEL up|down` (needs root/CAP_NET_ADMIN)."""
    ip("link", "set", channel, "up" if up else "down")


def create_vcan(channel: str = CHANNEL) -> None:
    """`ip link add dev CHANNEL type vcan` + up (loads the vcan module first when possible)."""
    modprobe = shutil.which("modprobe") or "/usr/sbin/modprobe"
    subprocess.run([modprobe, "vcan"], capture_output=True, check=False)
    if not link_exists(channel):
        ip("link", "add", "dev", channel, "type", "vcan")
    ip("link", "set", channel, "txqueuelen", "1000")
    set_link(True, channel)


def delete_link(channel: str = CHANNEL) -> None:
    ip("link", "del", "dev", channel)


@contextlib.contextmanager
def link_down(channel: str = CHANNEL) -> Iterator[None]:
    """Take the link down for the block; always brings it back up."""
    set_link(False, channel)
    try:
        yield
    finally:
        set_link(True, channel)


def socketcan_problem(channel: str = CHANNEL) -> str | None:
    """Why `channel` is not a usable SocketCAN interface, or None when it is."""
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no socket.AF_CAN (not Linux)"
    try:
        sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return f"this kernel has no SocketCAN (AF_CAN socket: {exc}); run tools/vcan_vm.sh"
    with sock:
        if not link_exists(channel):
            return f"no interface {channel} (sudo modprobe vcan && sudo ip link add dev {channel} type vcan)"
        if int(_sys(channel, "type")) != ARPHRD_CAN:
            return f"{channel} is not a CAN interface"
        try:
            sock.bind((channel,))
        except OSError as exc:
            return f"cannot bind a CAN_RAW socket to {channel}: {exc}"
    return None


def ensure_vcan(channel: str = CHANNEL) -> str:
    """Make `channel` exist and be up (creating it when we are root); raise VcanUnavailable."""
    problem = socketcan_problem(channel)
    if problem and "no interface" in problem and is_root():
        try:
            create_vcan(channel)
        except RuntimeError as exc:
            raise VcanUnavailable(f"{problem}; creating it failed: {exc}") from exc
        problem = socketcan_problem(channel)
    if problem:
        raise VcanUnavailable(problem)
    if not link_is_up(channel):
        if not is_root():
            raise VcanUnavailable(f"{channel} is down (sudo ip link set {channel} up)")
        set_link(True, channel)
    return channel


# ---------------------------------------------------------------- raw sockets
def open_raw(channel: str = CHANNEL, *, rcvbuf: int | None = None, rxq_ovfl: bool = True,
             timestamps: bool = True, recv_own: bool = False) -> socket.socket:
    """A CAN_RAW socket bound to `channel` with kernel timestamps and the drop counter enabled."""
    sock = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    try:
        if rcvbuf is not None:
            set_rcvbuf(sock, rcvbuf)
        if rxq_ovfl:
            sock.setsockopt(socket.SOL_SOCKET, SO_RXQ_OVFL, 1)
        if timestamps:
            sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        if recv_own:
            sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_RECV_OWN_MSGS, 1)
        sock.bind((channel,))
    except OSError:
        sock.close()
        raise
    return sock


def set_rcvbuf(sock: socket.socket, nbytes: int, force: bool = True) -> int:
    """Ask for an `nbytes` receive buffer (SO_RCVBUFFORCE when allowed, else SO_RCVBUF, which
    rmem_max caps) and return what the kernel reports (about 2 x the accepted request)."""
    if force:
        try:
            sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, nbytes)
            return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        except PermissionError:
            pass
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, nbytes)
    return sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)


def rmem_max() -> int:
    return int(pathlib.Path("/proc/sys/net/core/rmem_max").read_text())


def socket_drops(sock: socket.socket) -> int:
    """The kernel's count of frames this socket dropped (full receive queue), via SO_MEMINFO.

    Works on any socket, including python-can's `bus.socket`, without touching its recvmsg."""
    raw = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * 9)
    return struct.unpack_from("=9I", raw)[SK_MEMINFO_DROPS]


def send_frame(sock: socket.socket, can_id: int, data: bytes = b"", extended: bool = False) -> None:
    if len(data) > 8:
        raise ValueError(f"classic CAN carries at most 8 bytes, got {len(data)}")
    flags = CAN_EFF_FLAG if extended else 0
    sock.send(CAN_FRAME.pack(can_id | flags, len(data), data.ljust(8, b"\0")))


def recv_frame(sock: socket.socket, timeout: float) -> RawFrame | None:
    """One frame, or None after `timeout` s. Raises OSError (ENETDOWN, ENODEV...) like the kernel."""
    sock.settimeout(timeout)
    try:
        cf, anc, _flags, _addr = sock.recvmsg(CAN_FRAME.size, socket.CMSG_SPACE(_TIMESPEC.size)
                                              + socket.CMSG_SPACE(4))
    except TimeoutError:  # socket.timeout is TimeoutError on Python >= 3.10
        return None
    timestamp = drops = None
    for level, kind, payload in anc:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
            sec, nsec = _TIMESPEC.unpack_from(payload)
            timestamp = sec + nsec * 1e-9
        elif level == socket.SOL_SOCKET and kind == SO_RXQ_OVFL:
            drops = struct.unpack_from("=I", payload)[0]
    can_id, length, data = CAN_FRAME.unpack(cf)
    ext = bool(can_id & CAN_EFF_FLAG)
    return RawFrame(can_id=can_id & (0x1FFFFFFF if ext else 0x7FF), data=data[:length],
                    timestamp=timestamp, drops=drops, is_extended=ext,
                    is_error=bool(can_id & CAN_ERR_FLAG))


def drain(sock: socket.socket, idle: float = 0.2) -> list[RawFrame]:
    """Read every queued frame until nothing arrives for `idle` s."""
    frames = []
    while (frame := recv_frame(sock, idle)) is not None:
        frames.append(frame)
    return frames


def wait_for_frame(sock: socket.socket, predicate: Callable[[RawFrame], bool],
                   timeout: float) -> RawFrame | None:
    """The first frame satisfying `predicate` within `timeout` s (others are discarded), or None."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        frame = recv_frame(sock, left)
        if frame is not None and predicate(frame):
            return frame
    return None


def collect(sock: socket.socket, duration: float) -> list[RawFrame]:
    """Every frame received during `duration` s (e.g. to measure per-ID rates of a running sim)."""
    frames = []
    deadline = time.monotonic() + duration
    while (left := deadline - time.monotonic()) > 0:
        frame = recv_frame(sock, left)
        if frame is not None:
            frames.append(frame)
    return frames
