"""The raw bus that the bridge and simulator tests build on, over a REAL vcan0.

What is established here (and relied on by hexo_can_bridge.bus_io):
* python-can's socketcan Bus sends and receives on vcan0 with kernel (SO_TIMESTAMPNS) timestamps;
* every frame of config/hexo.dbc survives encode -> vcan -> decode exactly;
* the errors a socket sees when the link goes down/up or the interface is deleted/re-created;
* receive buffer sizing (SO_RCVBUF / SO_RCVBUFFORCE) and the kernel's drop counter
  (SO_MEMINFO, SO_RXQ_OVFL), which proves drops are counted when a slow reader overflows.
"""
from __future__ import annotations

import errno
import pathlib
import socket
import time

import numpy as np
import pytest

import vcanutil

DBC = pathlib.Path(__file__).resolve().parents[2] / "config" / "hexo.dbc"


def _wait() -> float:
    """How long to wait for a frame that must arrive (stretched in the slow VM)."""
    return 2.0 * vcanutil.timeout_scale()


# ---------------------------------------------------------------- python-can send / receive
def test_python_can_round_trip_with_kernel_timestamps(can_bus):
    import can

    tx, rx = can_bus(), can_bus()
    rng = np.random.default_rng(7)
    sent = []
    t_before = time.time()
    for i in range(40):
        extended = bool(i % 5 == 4)
        arb = int(rng.integers(0, 0x1FFFFFFF if extended else 0x7FF))
        data = bytes(rng.integers(0, 256, size=int(rng.integers(0, 9)), dtype=np.uint8))
        msg = can.Message(arbitration_id=arb, data=data, is_extended_id=extended)
        tx.send(msg)
        sent.append(msg)
    got = []
    while len(got) < len(sent):
        msg = rx.recv(_wait())
        assert msg is not None, f"only {len(got)} of {len(sent)} frames arrived"
        got.append(msg)
    t_after = time.time()
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == \
           [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in sent]
    stamps = [m.timestamp for m in got]
    # Kernel receive timestamps: wall clock, in order, between the first send and the last read.
    assert stamps == sorted(stamps)
    assert t_before <= stamps[0] and stamps[-1] <= t_after
    assert not any(m.is_error_frame for m in got)
    # Every frame on a vcan is locally originated: the kernel flags it MSG_DONTROUTE, which
    # python-can reports as is_rx=False. A reader must not filter on is_rx.
    assert not any(m.is_rx for m in got)
    # The sender does not hear itself (receive_own_messages defaults to False).
    assert tx.recv(0.05) is None


def test_every_dbc_frame_round_trips_exactly(can_bus):
    """Each DBC message with random raw values per signal: what arrives decodes to the physical
    values computed by hand from the raw integers (phys = raw * scale + offset)."""
    import can
    import cantools

    db = cantools.database.load_file(str(DBC))
    assert db.messages, f"{DBC} defines no frames"
    tx, rx = can_bus(), can_bus()
    rng = np.random.default_rng(11)
    expected = {}
    for message in db.messages:
        assert not message.is_multiplexed(), f"{message.name}: multiplexed frames need their own case here"
        values = {}
        for sig in message.signals:
            if sig.is_float:  # IEEE float signal: any value in range survives bit-exactly as float32/64
                lo = sig.minimum if sig.minimum is not None else -1e3
                hi = sig.maximum if sig.maximum is not None else 1e3
                values[sig.name] = float(np.float32(rng.uniform(lo, hi)))
                continue
            lo_raw = -(1 << (sig.length - 1)) if sig.is_signed else 0
            hi_raw = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
            # Respect the documented physical range so cantools' range check passes.
            if sig.minimum is not None:
                lo_raw = max(lo_raw, int(np.ceil((sig.minimum - sig.offset) / sig.scale - 1e-9)))
            if sig.maximum is not None:
                hi_raw = min(hi_raw, int(np.floor((sig.maximum - sig.offset) / sig.scale + 1e-9)))
            raw = int(rng.integers(lo_raw, hi_raw + 1))
            values[sig.name] = raw * sig.scale + sig.offset
        data = message.encode(values, scaling=True, strict=True)
        assert len(data) == message.length
        expected[message.frame_id] = (message, values)
        tx.send(can.Message(arbitration_id=message.frame_id, data=data,
                            is_extended_id=message.is_extended_frame))
    seen = set()
    while len(seen) < len(expected):
        msg = rx.recv(_wait())
        assert msg is not None, f"missing frames: {sorted(set(expected) - seen)}"
        message, values = expected[msg.arbitration_id]
        assert msg.dlc == message.length
        decoded = message.decode(bytes(msg.data), decode_choices=False, scaling=True)
        for name, value in values.items():
            sig = message.get_signal_by_name(name)
            tol = abs(value) * 1e-6 if sig.is_float else abs(sig.scale) * 1e-6
            assert decoded[name] == pytest.approx(value, abs=tol), name
        seen.add(msg.arbitration_id)


# ---------------------------------------------------------------- link down / up, delete / re-create
def test_link_down_then_up_same_socket_recovers(can_bus, needs_root, vcan):
    """Documents what python-can raises when vcan0 goes down, and that after `up` the SAME
    socket works again (no reopen needed for down/up, unlike delete/re-create below)."""
    import can

    tx, rx = can_bus(), can_bus()
    tx.send(can.Message(arbitration_id=0x10, data=b"\x01", is_extended_id=False))
    assert rx.recv(_wait()) is not None
    vcanutil.set_link(False, vcan)
    try:
        with pytest.raises(can.CanOperationError) as sent_down:
            tx.send(can.Message(arbitration_id=0x10, data=b"\x02", is_extended_id=False))
        assert sent_down.value.error_code == errno.ENETDOWN
        # The pending socket error makes select() report the socket readable; recvmsg returns it.
        with pytest.raises(can.CanOperationError) as recv_down:
            rx.recv(_wait())
        assert recv_down.value.error_code == errno.ENETDOWN
        # Reported once: while still down, the next receive just times out.
        assert rx.recv(0.1) is None
    finally:
        vcanutil.set_link(True, vcan)
    tx.send(can.Message(arbitration_id=0x11, data=b"\x03", is_extended_id=False))
    msg = rx.recv(_wait())
    assert msg is not None and msg.arbitration_id == 0x11 and bytes(msg.data) == b"\x03"


def test_link_deleted_and_recreated_needs_a_new_socket(can_bus, needs_root, vcan):
    import can

    rx = can_bus()
    vcanutil.delete_link(vcan)
    try:
        with pytest.raises(can.CanOperationError) as gone:
            rx.recv(_wait())
        assert gone.value.error_code == errno.ENODEV
        with pytest.raises(can.CanOperationError) as send_gone:
            rx.send(can.Message(arbitration_id=0x12, data=b"", is_extended_id=False))
        assert send_gone.value.error_code == errno.ENXIO  # the socket is unbound now
    finally:
        vcanutil.create_vcan(vcan)
    fresh_tx, fresh_rx = can_bus(), can_bus()
    fresh_tx.send(can.Message(arbitration_id=0x13, data=b"\x04", is_extended_id=False))
    assert fresh_rx.recv(_wait()).arbitration_id == 0x13
    assert rx.recv(0.2) is None  # the old socket stays deaf: only a reopen recovers


def test_opening_a_down_interface_succeeds_and_first_read_fails(can_bus, needs_root, vcan):
    """Binding to a down interface works, and the first receive raises ENETDOWN (the kernel
    flags the socket at bind time). So a reopen loop must not take 'open succeeded' for
    'recovered'. After `up` the same socket receives."""
    import can

    vcanutil.set_link(False, vcan)
    try:
        rx = can_bus()
        with pytest.raises(can.CanOperationError) as first:
            rx.recv(_wait())
        assert first.value.error_code == errno.ENETDOWN
        assert rx.recv(0.1) is None
    finally:
        vcanutil.set_link(True, vcan)
    tx = can_bus()
    tx.send(can.Message(arbitration_id=0x14, data=b"\x05", is_extended_id=False))
    msg = rx.recv(_wait())
    assert msg is not None and msg.arbitration_id == 0x14


# ---------------------------------------------------------------- buffer sizing and drops
def test_rcvbuf_is_doubled_and_capped_by_rmem_max(raw_socket):
    """socket(7): the kernel doubles the SO_RCVBUF request and caps it at rmem_max (x2)."""
    sock = raw_socket(rxq_ovfl=False)
    cap = vcanutil.rmem_max()
    small = 64 * 1024
    big = cap * 4
    assert vcanutil.set_rcvbuf(sock, small, force=False) == 2 * min(small, cap)
    assert vcanutil.set_rcvbuf(sock, big, force=False) == 2 * cap
    if vcanutil.is_root():  # SO_RCVBUFFORCE ignores rmem_max
        assert vcanutil.set_rcvbuf(sock, big, force=True) == 2 * big


def test_overflowing_reader_drops_are_counted_exactly(raw_socket):
    """A reader that does not read while N frames arrive into a small buffer: it receives R < N,
    and the kernel reports exactly N - R drops, both through SO_MEMINFO at once and through
    SO_RXQ_OVFL on the next frame that arrives (frames queued before the drop carry none)."""
    tx = raw_socket(rxq_ovfl=False)
    slow = raw_socket(rcvbuf=4096)  # the kernel rounds it up to its minimum
    n = 400
    before = vcanutil.link_stats()
    for i in range(n):
        vcanutil.send_frame(tx, 0x200 + (i % 16), i.to_bytes(2, "little"))
    frames = vcanutil.drain(slow)
    r = len(frames)
    assert 0 < r < n, f"buffer of {slow.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)} B kept {r}/{n}"
    # The frames kept are the first ones, in order (the queue was full for the later ones).
    assert [int.from_bytes(f.data, "little") for f in frames] == list(range(r))
    assert all(f.drops is None for f in frames)  # queued before any drop: no SO_RXQ_OVFL yet
    assert vcanutil.socket_drops(slow) == n - r
    vcanutil.send_frame(tx, 0x210, b"\xff")
    late = vcanutil.wait_for_frame(slow, lambda f: f.can_id == 0x210, _wait())
    assert late is not None and late.drops == n - r
    # The interface saw every frame; its counters (`ip -s link`) know nothing of socket drops.
    after = vcanutil.link_stats()
    assert after["tx_packets"] - before["tx_packets"] >= n + 1
    assert after["rx_dropped"] == before["rx_dropped"]


def test_big_buffer_loses_nothing(raw_socket):
    """The same burst into a buffer sized for it: nothing dropped (what the bridge asks for)."""
    tx = raw_socket(rxq_ovfl=False)
    reader = raw_socket(rcvbuf=4 << 20)
    n = 400
    for i in range(n):
        vcanutil.send_frame(tx, 0x300, i.to_bytes(2, "little"))
    frames = vcanutil.collect(reader, 0.5 * vcanutil.timeout_scale())
    assert [int.from_bytes(f.data, "little") for f in frames] == list(range(n))
    assert vcanutil.socket_drops(reader) == 0


def test_meminfo_reads_drops_of_a_python_can_bus(can_bus, raw_socket):
    """SO_MEMINFO works on python-can's own socket (bus.socket), without changing its recvmsg."""
    import can

    rx = can_bus()
    vcanutil.set_rcvbuf(rx.socket, 4096)
    tx = raw_socket(rxq_ovfl=False)
    n = 300
    for i in range(n):
        vcanutil.send_frame(tx, 0x220, i.to_bytes(2, "little"))
    got = 0
    while rx.recv(0.2) is not None:
        got += 1
    assert 0 < got < n
    assert vcanutil.socket_drops(rx.socket) == n - got
    assert isinstance(rx, can.BusABC)
