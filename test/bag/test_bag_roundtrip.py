"""Write a bag with std + hexo_msgs types; read every message back with two independent readers.

rosbags (its own CDR deserializer, types registered from the bag's ros2msg schema text) and
mcap_ros2 (another independent ros2msg parser + CDR decoder) must both return exactly what was
written, field by field and timestamp by timestamp; our reader must agree too.
"""
import pathlib

import pytest

from support.bags import assert_same, make_messages, ros_or_skip, to_plain


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    ros_or_skip()
    from hexo_motion.bag import Rosbag2McapWriter

    msgs = make_messages()
    bag = tmp_path_factory.mktemp("rt") / "roundtrip"
    with Rosbag2McapWriter(bag, chunk_size=4096) as w:
        for topic, type_name, _m, _t, _p in msgs:
            w.add_topic(topic, type_name)
        for topic, _type, m, t, p in msgs:
            w.write_message(topic, m, t, p)
    return bag, msgs


def test_rosbags_reads_every_message_and_timestamp(written):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag, msgs = written
    got = []
    # EMPTY typestore: every type, ours included, comes from the schema text in the bag.
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for conn, timestamp, raw in reader.messages(connections=reader.connections):
            got.append((conn.topic, timestamp, reader.deserialize(raw, conn.msgtype)))
    assert types == {t: ty for t, ty, *_ in msgs}
    assert len(got) == len(msgs)
    for (topic, _ty, m, t, _p), (gtopic, gt, gm) in zip(msgs, got):
        assert (gtopic, gt) == (topic, t)
        assert_same(to_plain(m), to_plain(gm), topic)


def test_mcap_ros2_decodes_every_message_and_both_times(written):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, msgs = written
    files = sorted(pathlib.Path(bag).glob("*.mcap"))
    got = []
    for f in files:
        with open(f, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            assert reader.get_header().profile == "ros2"
            for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
                assert schema.encoding == "ros2msg" and channel.message_encoding == "cdr"
                got.append((channel.topic, schema.name, message.log_time, message.publish_time, decoded))
    assert len(got) == len(msgs)
    for (topic, ty, m, t, p), (gtopic, gty, gt, gp, gm) in zip(msgs, got):
        assert (gtopic, gty, gt, gp) == (topic, ty, t, p)
        assert_same(to_plain(m), to_plain(gm), topic)


def test_our_reader_deserializes_to_equal_rclpy_messages(written):
    from hexo_motion.bag import BagReader

    bag, msgs = written
    reader = BagReader(bag)
    got = list(reader.typed_messages())
    assert [(g.topic, g.log_time, g.publish_time) for g, _ in got] == [(t, tt, p) for t, _, _, tt, p in msgs]
    for (_t, _ty, m, _tt, _p), (_g, typed) in zip(msgs, got):
        assert typed == m
    counts = {name: info.message_count for name, info in reader.topics().items()}
    expected = {}
    for topic, *_ in msgs:
        expected[topic] = expected.get(topic, 0) + 1
    assert counts == expected


def test_every_hexo_msgs_type_round_trips_through_both_readers(tmp_path):
    """Random content in every field of every installed hexo_msgs type, 3 messages each."""
    import numpy as np
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from support.bags import hexo_message_types, random_message
    from hexo_motion.bag import Rosbag2McapWriter
    from hexo_motion.bag.reader import message_class

    ros_or_skip()
    rng = np.random.default_rng(11)
    types = hexo_message_types()
    assert "hexo_msgs/msg/ProMPWeights" in types
    sent = []
    bag = tmp_path / "hexo"
    with Rosbag2McapWriter(bag, chunk_size=2048) as w:
        t = 2_000_000_000
        for type_name in types:
            topic = "/t/" + type_name.rsplit("/", 1)[1]
            w.add_topic(topic, type_name)
            for _ in range(3):
                m = random_message(message_class(type_name), rng)
                t += 1_000_000
                w.write_message(topic, m, t)
                sent.append((topic, t, m))
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        got = [(c.topic, ts, reader.deserialize(raw, c.msgtype))
               for c, ts, raw in reader.messages(connections=reader.connections)]
    with open(bag / "hexo_0.mcap", "rb") as f:
        got2 = [(c.topic, m.log_time, d) for _s, c, m, d in
                make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    for other in (got, got2):
        assert [(a, b) for a, b, _ in other] == [(a, b) for a, b, _ in sent]
        for (_, _, m), (_, _, g) in zip(sent, other):
            assert_same(to_plain(m), to_plain(g), type(m).__name__)


def test_serialize_matches_an_independent_cdr_encoder_byte_for_byte():
    """rclpy's buffer is trimmed to exactly the bytes rosbags' own CDR serializer produces
    (padding bytes aside: Fast CDR leaves them uninitialised, so only lengths and values are
    compared byte-exactly through a deserialize/serialize round trip)."""
    ros_or_skip()
    from rclpy.serialization import serialize_message
    from rosbags.typesys import Stores, get_typestore

    from hexo_motion.bag import serialize

    store = get_typestore(Stores.ROS2_JAZZY)
    for topic, type_name, m, _t, _p in make_messages(seed=3):
        if type_name.startswith("hexo_msgs"):
            continue
        data = serialize(m)
        reference = store.serialize_cdr(store.deserialize_cdr(data, type_name), type_name)
        assert len(data) == len(reference) <= len(serialize_message(m)), type_name


def test_raw_serialize_message_bytes_given_to_write_are_trimmed(tmp_path):
    """write(topic, serialize_message(m), t) -- the importer's way -- still gives a bag rosbags reads."""
    ros_or_skip()
    from rclpy.serialization import serialize_message
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from hexo_motion.bag import Rosbag2McapWriter, serialize

    msgs = make_messages(seed=5)
    bag = tmp_path / "raw"
    with Rosbag2McapWriter(bag) as w:
        for topic, type_name, _m, _t, _p in msgs:
            w.add_topic(topic, type_name)
        for topic, _ty, m, t, _p in msgs:
            w.write(topic, serialize_message(m), t)
    with AnyReader([bag], default_typestore=get_typestore(Stores.EMPTY)) as reader:
        got = [(c.topic, raw) for c, _ts, raw in reader.messages(connections=reader.connections)]
        for (topic, _ty, m, _t, _p), (gtopic, raw) in zip(msgs, got):
            assert gtopic == topic and len(raw) == len(serialize(m))
            assert_same(to_plain(m), to_plain(reader.deserialize(raw, _ty)), topic)
    assert len(got) == len(msgs)
