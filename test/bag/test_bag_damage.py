"""Truncated and corrupt files: every complete chunk before the damage is read, then a clear error.

The expected message counts and chunk offsets come from the intact file through the ``mcap``
package's own stream reader (chunk records and their contents), not from our reader.
"""
import pytest

from support.bags import ros_or_skip


@pytest.fixture(scope="module")
def intact(tmp_path_factory):
    ros_or_skip()
    from sensor_msgs.msg import JointState

    from hexo_motion.bag import Rosbag2McapWriter

    bag = tmp_path_factory.mktemp("dmg") / "walk"
    with Rosbag2McapWriter(bag, chunk_size=2048) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        for i in range(300):
            m = JointState()
            m.name = ["left_hip", "left_knee"]
            m.position = [i * 0.01, -i * 0.01]
            w.write_message("/joint_states", m, 10**9 + i * 2_000_000)
    path = bag / "walk_0.mcap"
    chunks = []  # (start offset, end offset, messages inside)
    from mcap.records import Chunk, Footer
    from mcap.stream_reader import StreamReader, breakup_chunk

    with open(path, "rb") as f:
        stream = StreamReader(f, emit_chunks=True)
        offset = 8
        footer_at = None
        for record in stream.records:
            end = stream._stream.count
            if isinstance(record, Chunk):
                n = sum(type(r).__name__ == "Message" for r in breakup_chunk(record))
                chunks.append((offset, end, n))
            if isinstance(record, Footer):
                footer_at = offset
            offset = end
    assert len(chunks) >= 4 and sum(n for *_, n in chunks) == 300
    return path, chunks, footer_at


def _read_all(path):
    from hexo_motion.bag import BagReader

    got = []
    with pytest.raises(Exception) as info:
        for m in BagReader(path).messages():
            got.append(m)
    return got, info.value


@pytest.mark.parametrize("k, into", [(2, 10), (3, 0), (1, 1)])
def test_truncated_file_yields_complete_chunks_then_reports_the_offset(intact, tmp_path, k, into):
    from hexo_motion.bag import BagReadError

    path, chunks, _ = intact
    start = chunks[k][0]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[:start + into])
    got, err = _read_all(cut)
    assert isinstance(err, BagReadError) and err.kind == "truncated"
    assert err.offset == start
    assert len(got) == err.messages_read == sum(n for *_, n in chunks[:k])
    assert [m.log_time for m in got] == [10**9 + i * 2_000_000 for i in range(len(got))]
    assert str(start) in str(err) and "cut.mcap" in str(err)


def test_file_cut_before_its_footer_still_gives_every_message(intact, tmp_path):
    path, chunks, footer_at = intact
    cut = tmp_path / "nofooter.mcap"
    cut.write_bytes(path.read_bytes()[:footer_at])
    got, err = _read_all(cut)
    assert err.kind == "truncated" and err.offset == footer_at
    assert len(got) == 300


def test_corrupt_chunk_is_reported_as_corrupt_at_its_offset(intact, tmp_path):
    path, chunks, _ = intact
    data = bytearray(path.read_bytes())
    start, end, _ = chunks[2]
    for i in range(start + 60, end - 20, 7):  # scramble the compressed payload
        data[i] ^= 0x5A
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    got, err = _read_all(bad)
    assert err.kind == "corrupt" and err.offset == start
    assert len(got) == sum(n for *_, n in chunks[:2])


def test_not_an_mcap_file_and_missing_bag_are_clear_errors(tmp_path):
    from hexo_motion.bag import BagReadError, BagReader

    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not a bag at all, just text" * 10)
    with pytest.raises(BagReadError, match="not_mcap .*MCAP magic"):
        list(BagReader(junk).messages())
    with pytest.raises(BagReadError, match="not_found"):
        BagReader(tmp_path / "nope")
    (tmp_path / "emptydir").mkdir()
    with pytest.raises(BagReadError, match="no .mcap file"):
        BagReader(tmp_path / "emptydir")


def test_topics_of_a_truncated_file_come_from_a_scan(intact, tmp_path):
    from hexo_motion.bag import BagReader

    path, chunks, _ = intact
    cut = tmp_path / "cut2.mcap"
    cut.write_bytes(path.read_bytes()[:chunks[2][0] + 5])
    topics = BagReader(cut).topics()
    assert list(topics) == ["/joint_states"]
    assert topics["/joint_states"].type_name == "sensor_msgs/msg/JointState"
    assert topics["/joint_states"].message_count is None  # no statistics in a cut file


def test_bag_of_a_killed_writer_reads_up_to_the_last_flushed_chunk(tmp_path):
    """No close(): no metadata.yaml, no summary, a partial last chunk -- what SIGKILL leaves."""
    ros_or_skip()
    from sensor_msgs.msg import JointState

    from hexo_motion.bag import BagReadError, BagReader, Rosbag2McapWriter

    bag = tmp_path / "killed"
    w = Rosbag2McapWriter(bag, chunk_size=1024, max_bag_size=4096, fsync=False)
    w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
    for i in range(500):
        w.write_message("/joint_states", JointState(name=["j"], position=[float(i)]), 10**9 + i * 10**6)
    w._open.stream.flush()  # the OS has what the process wrote; the writer is never closed
    assert not (bag / "metadata.yaml").exists() and len(w.files) > 1
    reader = BagReader(bag)
    assert reader.files == w.files  # found by name order without metadata.yaml
    got = []
    with pytest.raises(BagReadError) as info:
        for m in reader.messages():
            got.append(reader.deserialize(m).position[0])
    assert info.value.kind == "truncated" and info.value.path == w.files[-1]
    assert got == [float(i) for i in range(len(got))] and len(got) > 300
