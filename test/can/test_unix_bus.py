"""hexo_can_bridge.unix_bus: the `hexo_unix` python-can interface (CAN between processes)."""
from __future__ import annotations

import subprocess
import sys
import textwrap
import time

import can
import pytest

from hexo_can_bridge import unix_bus
from hexo_can_bridge.unix_bus import FRAME, UnixSocketBus


@pytest.fixture
def buses(tmp_path):
    made = []

    def make(channel="c", **kw):
        bus = can.Bus(interface="hexo_unix", channel=channel, directory=str(tmp_path), **kw)
        made.append(bus)
        return bus

    yield make
    for bus in made:
        bus.shutdown()


def frame(arb=0x123, data=b"\x01\x02\x03", **kw) -> can.Message:
    return can.Message(arbitration_id=arb, data=data, is_extended_id=kw.pop("is_extended_id", False), **kw)


def test_python_can_finds_the_interface_by_name(buses):
    assert isinstance(buses(), UnixSocketBus)


def test_a_frame_reaches_the_other_bus_with_every_field(buses):
    a, b = buses(), buses()
    sent = [frame(), frame(0x1ABCDEF0, b"\xff" * 8, is_extended_id=True), frame(0x7FF, b""),
            can.Message(arbitration_id=0x10, is_remote_frame=True, dlc=4, is_extended_id=False)]
    for m in sent:
        a.send(m)
    got = [b.recv(1.0) for _ in sent]
    for m, r in zip(sent, got):
        assert r is not None
        assert (r.arbitration_id, r.is_extended_id, r.is_remote_frame, r.dlc, bytes(r.data)) == \
            (m.arbitration_id, m.is_extended_id, m.is_remote_frame, m.dlc, bytes(m.data))
        assert r.channel == "c" and r.is_rx
    assert b.recv(0.05) is None
    assert a.recv(0.05) is None                  # a sender does not hear itself by default


def test_every_other_bus_of_the_channel_hears_a_frame_and_no_other_channel_does(buses):
    a, b, c, other = buses(), buses(), buses(), buses("other")
    b.send(frame(0x42))
    assert a.recv(1.0).arbitration_id == 0x42
    assert c.recv(1.0).arbitration_id == 0x42
    assert b.recv(0.05) is None
    assert other.recv(0.05) is None


def test_receive_own_messages(buses):
    a = buses(receive_own_messages=True)
    a.send(frame(0x55))
    assert a.recv(0.5).arbitration_id == 0x55


def test_the_senders_flag_decides_the_timestamp(buses):
    keep, stamp_now, rx = buses(preserve_timestamps=True), buses(), buses()
    keep.send(frame(timestamp=12.25))
    assert rx.recv(1.0).timestamp == 12.25
    before = time.time()
    stamp_now.send(frame(timestamp=12.25))
    r = rx.recv(1.0)
    assert before <= r.timestamp <= time.time()
    # (the preserving sender's own copy to `stamp_now` is in its queue too)
    assert stamp_now.recv(1.0).timestamp == 12.25


def test_frames_keep_their_order_in_a_burst(buses):
    a, b = buses(), buses()
    for i in range(2000):
        a.send(frame(i % 0x800, i.to_bytes(2, "little")))
    got = [b.recv(1.0) for _ in range(2000)]
    assert [int.from_bytes(m.data, "little") for m in got] == list(range(2000))


def test_software_filters_apply(buses):
    a = buses()
    b = buses(can_filters=[{"can_id": 0x100, "can_mask": 0x7F0, "extended": False}])
    for arb in (0x100, 0x205, 0x10F):
        a.send(frame(arb))
    assert [b.recv(1.0).arbitration_id, b.recv(1.0).arbitration_id] == [0x100, 0x10F]
    assert b.recv(0.05) is None


def test_a_bus_in_another_process_receives_and_answers(tmp_path):
    code = textwrap.dedent(f"""
        import can
        bus = can.Bus(interface="hexo_unix", channel="x", directory={str(tmp_path)!r})
        print("ready", flush=True)
        m = bus.recv(10.0)
        bus.send(can.Message(arbitration_id=m.arbitration_id + 1, data=bytes(m.data)[::-1], is_extended_id=False))
        bus.shutdown()
    """)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "ready"
        bus = can.Bus(interface="hexo_unix", channel="x", directory=str(tmp_path))
        try:
            bus.send(frame(0x200, b"\x01\x02\x03"))
            reply = bus.recv(10.0)
        finally:
            bus.shutdown()
        assert reply is not None and reply.arbitration_id == 0x201 and bytes(reply.data) == b"\x03\x02\x01"
        assert child.wait(10) == 0
    finally:
        child.kill()


def test_a_peer_that_went_away_is_dropped_and_sending_goes_on(buses):
    a, b = buses(), buses()
    assert a.peer_count == 1
    b.shutdown()
    a.send(frame())                          # nobody listens: not an error on a bus
    a.recv(0.05)
    assert a.peer_count == 0
    assert not list((b.path.parent).glob(b.path.name))   # its socket file is gone


def test_a_stale_socket_file_is_removed_when_joining(tmp_path, buses):
    folder = tmp_path / "c"
    folder.mkdir()
    import socket
    dead = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    dead.bind(str(folder / "1-0.sock"))
    dead.close()                             # bound, never listening: like a crashed process's
    a = buses()
    assert a.peer_count == 0
    assert not (folder / "1-0.sock").exists()


def test_a_full_peer_loses_the_frame_loudly_and_the_others_still_get_it(buses):
    slow = buses()
    sender = buses(sndbuf_bytes=64 << 10)    # a small queue toward each peer
    fast = buses()
    sender.send(frame(0))                    # connections set up in both directions
    assert fast.recv(1.0) is not None and slow.recv(1.0) is not None
    lost = None
    for i in range(100000):
        try:
            sender.send(frame(i % 0x800))
        except can.CanOperationError as err:
            lost = (i, str(err))
            break
        assert fast.recv(1.0) is not None    # `fast` keeps reading, `slow` does not
    assert lost is not None and "1 of 2 peer(s)" in lost[1]
    assert fast.recv(1.0) is not None        # the frame `slow` lost still reached `fast`


@pytest.mark.parametrize("bad", ["", "a/b", ".hidden"])
def test_a_channel_must_be_a_plain_name(tmp_path, bad):
    with pytest.raises(ValueError, match="plain name"):
        UnixSocketBus(channel=bad, directory=str(tmp_path))


def test_can_fd_and_long_frames_are_refused(buses):
    a = buses()
    with pytest.raises(ValueError, match="classic CAN"):
        a.send(can.Message(arbitration_id=1, data=bytes(12), is_fd=True, is_extended_id=False))
    with pytest.raises(ValueError, match="at most 8 data bytes, got 9"):
        a.send(can.Message(arbitration_id=1, data=bytes(9), is_extended_id=False))
    assert FRAME.size == 22


def test_the_default_directory_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv(unix_bus.DIR_ENV, str(tmp_path / "here"))
    assert unix_bus.default_directory() == tmp_path / "here"
    monkeypatch.delenv(unix_bus.DIR_ENV)
    assert unix_bus.default_directory().name.startswith("hexo-unix-can-")
