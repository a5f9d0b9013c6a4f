"""Bags as other rosbag2 writers lay them out: libmcap defaults (no chunk CRC, no compression,
only ``serialized_metadata``, empty QoS and hash, as in a bag from rosbag2_storage_mcap 0.26),
and the ``fastwrite`` preset (no chunking: messages directly in the data section)."""
import pytest

from support.bags import ros_or_skip


def _foreign(path, chunked):
    from mcap.writer import CompressionType, Writer
    from rclpy.serialization import serialize_message
    from std_msgs.msg import String

    from hexo_motion.bag.schema import message_definition

    d = message_definition("std_msgs/msg/String")
    sent = []
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.NONE, enable_crcs=False, use_chunking=chunked,
                   chunk_size=512)
        w.start(profile="ros2", library="libmcap 1.3.1")
        w.add_metadata("rosbag2", {"serialized_metadata": "version: 9\nstorage_identifier: mcap"})
        sid = w.register_schema(d.type_name, d.encoding, d.text.encode())
        cid = w.register_channel("/lowstate", "cdr", sid,
                                 {"offered_qos_profiles": "[]", "topic_type_hash": ""})
        for i in range(40):
            data = serialize_message(String(data=f"parcel {i}"))
            w.add_message(cid, 10**9 + i * 2_000_000, data, 10**9 + i * 2_000_000)
            sent.append(f"parcel {i}")
        w.finish()
    return sent


@pytest.mark.parametrize("chunked", [True, False])
def test_reader_reads_libmcap_style_and_unchunked_bags(tmp_path, chunked):
    ros_or_skip()
    from hexo_motion.bag import BagReader

    path = tmp_path / "foreign.mcap"
    sent = _foreign(path, chunked)
    reader = BagReader(path)
    info = reader.topics()["/lowstate"]
    assert (info.type_name, info.offered_qos_profiles, info.type_hash, info.message_count) == (
        "std_msgs/msg/String", [], "", 40)
    got = [reader.deserialize(m).data for m in reader.messages()]
    assert got == sent


def test_unchunked_bag_cut_mid_message_keeps_the_messages_before(tmp_path):
    ros_or_skip()
    from hexo_motion.bag import BagReadError, BagReader

    path = tmp_path / "fast.mcap"
    _foreign(path, chunked=False)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    got = []
    with pytest.raises(BagReadError) as info:
        for m in BagReader(cut).messages():
            got.append(m)
    assert info.value.kind == "truncated" and 0 < len(got) < 40
    assert info.value.offset > 0 and info.value.messages_read == len(got)
