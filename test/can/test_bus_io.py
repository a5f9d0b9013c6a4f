"""BusIO survives open failures and receive errors: reopen with exponential backoff, never raises."""
import can
import pytest

from hexo_can_bridge.bus_io import BusIO


class FlakyBus:
    """A fake python-can bus: yields queued frames, then raises like a vanished interface."""

    def __init__(self, frames, fail_after):
        self.frames = list(frames)
        self.fail_after = fail_after
        self.sent = []
        self.closed = False

    def recv(self, timeout=None):
        if self.fail_after == 0:
            raise can.CanOperationError("Failed to receive: Network is down", 100)
        self.fail_after -= 1
        return self.frames.pop(0) if self.frames else None

    def send(self, msg, timeout=None):
        if self.fail_after == 0:
            raise can.CanOperationError("Failed to transmit: No buffer space available", 105)
        self.sent.append(msg)

    def shutdown(self):
        self.closed = True


class Factory:
    """Open fails `failures` times, then hands out the given buses in turn."""

    def __init__(self, failures, buses):
        self.failures, self.buses, self.calls = failures, list(buses), []

    def __call__(self, interface, channel, **kw):
        self.calls.append(clock.t)
        if self.failures:
            self.failures -= 1
            raise OSError(19, "No such device")
        return self.buses.pop(0)


class Clock:
    t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, dt):
        self.t += dt


clock = Clock()


@pytest.fixture(autouse=True)
def _reset_clock():
    clock.t = 0.0


def _frame(i):
    return can.Message(arbitration_id=0x110, data=bytes([i, 0, 0, 0, 0]), is_extended_id=False)


def test_open_retries_with_exponential_backoff_then_reads():
    bus = FlakyBus([_frame(1)], fail_after=10_000)
    factory = Factory(4, [bus])
    io = BusIO("fake", "x", backoff_initial=0.05, backoff_max=0.3, bus_factory=factory, clock=clock, sleep=clock.sleep)
    got = []
    for _ in range(200):
        m = io.recv(timeout=0.01)
        if m is not None:
            got.append(m)
    assert [m.data[0] for m in got] == [1]
    gaps = [b - a for a, b in zip(factory.calls, factory.calls[1:])]
    assert gaps == pytest.approx([0.05, 0.1, 0.2, 0.3], abs=0.011)  # doubling, capped at backoff_max
    assert io.open_failures == 4 and io.connected and io.reopen_count == 0


def test_receive_error_closes_and_reopens_and_backoff_resets_after_a_frame():
    first = FlakyBus([_frame(1), _frame(2)], fail_after=2)
    second = FlakyBus([_frame(3)], fail_after=10_000)
    factory = Factory(0, [first, second])
    logs = []
    io = BusIO("fake", "x", backoff_initial=0.05, bus_factory=factory, clock=clock, sleep=clock.sleep,
               log=lambda key, text: logs.append(key))
    got = []
    for _ in range(30):
        m = io.recv(timeout=0.01)
        if m is not None:
            got.append(m.data[0])
    assert got == [1, 2, 3]
    assert first.closed and io.receive_errors == 1 and io.reopen_count == 1
    assert "recv" in logs and "reopen" in logs
    assert io._backoff == 0.05  # a received frame proves recovery


def test_send_failures_are_counted_not_raised():
    bus = FlakyBus([], fail_after=0)
    io = BusIO("fake", "x", bus_factory=Factory(0, [bus]), clock=clock, sleep=clock.sleep)
    assert not io.send(0x100, b"\x00")  # not open yet
    assert io.open()
    assert not io.send(0x100, b"\x00")  # backend raises
    assert io.send_failures == 2
    info = io.info()
    assert info["send_failures"] == 2 and info["connected"]


def test_virtual_bus_round_trip(channel):
    peer = can.Bus(interface="virtual", channel=channel)
    io = BusIO("virtual", channel)
    assert io.open()
    assert io.send(0x100, b"\x01\x02")
    m = peer.recv(0.5)
    assert (m.arbitration_id, bytes(m.data), m.is_extended_id) == (0x100, b"\x01\x02", False)
    peer.send(_frame(9))
    assert io.recv(0.5).data[0] == 9
    io.close()
    assert not io.connected
    peer.shutdown()


def test_socketcan_frame_parsing_from_raw_bytes():
    """Our own recvmsg path (used for SO_RXQ_OVFL) parses struct can_frame like the kernel lays it out."""
    import socket
    import struct

    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    io = BusIO("socketcan", "vcan0")
    a.send(struct.pack("=IBB2x8s", 0x110, 5, 0, b"\x01\x02\x03\x04\x05\x00\x00\x00"))
    m = io._recv_socketcan(b, 0.5)
    assert (m.arbitration_id, bytes(m.data), m.is_extended_id, m.is_error_frame) == (0x110, b"\x01\x02\x03\x04\x05", False, False)
    a.send(struct.pack("=IBB2x8s", 0x20000040, 8, 0, bytes(8)))  # error frame, bus-off class
    m = io._recv_socketcan(b, 0.5)
    assert m.is_error_frame and m.arbitration_id == 0x40
    a.send(struct.pack("=IBB2x8s", 0x80000000 | 0x1ABCDE, 2, 0, b"\xaa\xbb" + bytes(6)))
    m = io._recv_socketcan(b, 0.5)
    assert m.is_extended_id and m.arbitration_id == 0x1ABCDE and bytes(m.data) == b"\xaa\xbb"
    assert io._recv_socketcan(b, 0.01) is None  # timeout
    a.close()
    b.close()
