"""The bytes rosbag2 readers depend on: schema layout, rosbag2 metadata, QoS text, split, compression.

Expected texts are written out by hand from rosbag2's sources (LocalMessageDefinitionSource,
rosbag2_storage qos.cpp / metadata_io) and a bag recorded by rosbag2_storage_mcap 0.26 on Jazzy;
values are cross-checked with rosbags' and mcap's own parsers.
"""
import pathlib

import pytest

from support.bags import ros_or_skip

SEP = "=" * 80


def share_text(type_name):
    from ament_index_python.packages import get_package_share_directory

    pkg, name = type_name.split("/")
    return (pathlib.Path(get_package_share_directory(pkg)) / "msg" / f"{name}.msg").read_text()


@pytest.mark.parametrize("root, deps", [
    ("sensor_msgs/Imu", ["geometry_msgs/Quaternion", "geometry_msgs/Vector3", "std_msgs/Header",
                         "builtin_interfaces/Time"]),
    ("hexo_msgs/ProMPWeights", ["hexo_msgs/Signature", "std_msgs/Header", "builtin_interfaces/Time"]),
    # Depth first, sorted per file, each type once (Quaternion is reached twice, Vector3 once).
    ("nav_msgs/Odometry", ["geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose",
                           "geometry_msgs/Point", "geometry_msgs/Quaternion",
                           "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist",
                           "geometry_msgs/Vector3", "std_msgs/Header", "builtin_interfaces/Time"]),
])
def test_schema_text_is_the_80_equals_dependency_layout(root, deps):
    ros_or_skip()
    from hexo_motion.bag.schema import message_definition

    expected = share_text(root) + "".join(f"\n{SEP}\nMSG: {d}\n{share_text(d)}" for d in deps)
    pkg, name = root.split("/")
    definition = message_definition(f"{pkg}/msg/{name}")
    assert definition.encoding == "ros2msg"
    assert definition.type_name == f"{pkg}/msg/{name}"
    assert definition.text == expected


def test_schema_of_an_uninstalled_type_is_unknown_and_empty():
    from hexo_motion.bag.schema import message_definition

    d = message_definition("no_such_pkg_xyz/msg/Nothing")
    assert (d.encoding, d.text) == ("unknown", "")
    with pytest.raises(ValueError, match="invalid ROS type name"):
        message_definition("not a type")


QOS_TEXT = """- history: keep_last
  depth: 7
  reliability: best_effort
  durability: transient_local
  deadline:
    sec: 9223372036854775807
    nsec: 999999999
  lifespan:
    sec: 1
    nsec: 500000000
  liveliness: automatic
  liveliness_lease_duration:
    sec: 9223372036854775807
    nsec: 999999999
  avoid_ros_namespace_conventions: false"""

EMPTY_METADATA = """version: 9
storage_identifier: mcap
duration:
  nanoseconds: 0
starting_time:
  nanoseconds_since_epoch: 9223372036854775807
message_count: 0
topics_with_message_count:
  []
compression_format: ""
compression_mode: ""
relative_file_paths:
  - fmt_0.mcap
files:
  - path: fmt_0.mcap
    starting_time:
      nanoseconds_since_epoch: 9223372036854775807
    duration:
      nanoseconds: 0
    message_count: 0
custom_data: ~
ros_distro: jazzy"""

FINAL_METADATA = """version: 9
storage_identifier: mcap
duration:
  nanoseconds: 250000000
starting_time:
  nanoseconds_since_epoch: 1000000000
message_count: 2
topics_with_message_count:
  - topic_metadata:
      name: /status
      type: std_msgs/msg/String
      serialization_format: cdr
      offered_qos_profiles:
        - history: keep_last
          depth: 7
          reliability: best_effort
          durability: transient_local
          deadline:
            sec: 9223372036854775807
            nsec: 999999999
          lifespan:
            sec: 1
            nsec: 500000000
          liveliness: automatic
          liveliness_lease_duration:
            sec: 9223372036854775807
            nsec: 999999999
          avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_abc
    message_count: 2
compression_format: ""
compression_mode: ""
relative_file_paths:
  - fmt_0.mcap
files:
  - path: fmt_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1000000000
    duration:
      nanoseconds: 250000000
    message_count: 2
custom_data: ~
ros_distro: jazzy"""


@pytest.fixture()
def small_bag(tmp_path):
    ros_or_skip()
    from std_msgs.msg import String

    from hexo_motion.bag import Rosbag2McapWriter
    from hexo_motion.bag.qos import INFINITE, qos_dict

    profile = qos_dict(depth=7, reliability="best_effort", durability="transient_local",
                       lifespan=(1, 500_000_000))
    bag = tmp_path / "fmt"
    with Rosbag2McapWriter(bag, ros_distro="jazzy") as w:
        w.add_topic("/status", "std_msgs/msg/String", offered_qos=[profile], type_hash="RIHS01_abc")
        w.write_message("/status", String(data="a"), 1_000_000_000)
        w.write_message("/status", String(data="b"), 1_250_000_000, 1_240_000_000)
    assert INFINITE == (2**63 - 1, 999_999_999)
    return bag


def test_mcap_header_channel_and_rosbag2_metadata_records(small_bag):
    from mcap.reader import make_reader

    with open(small_bag / "fmt_0.mcap", "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        (channel,) = summary.channels.values()
        assert channel.message_encoding == "cdr"
        assert channel.metadata == {"offered_qos_profiles": QOS_TEXT, "topic_type_hash": "RIHS01_abc"}
        assert summary.schemas[channel.schema_id].name == "std_msgs/msg/String"
        assert summary.schemas[channel.schema_id].encoding == "ros2msg"
        records = list(reader.iter_metadata())
    assert [r.name for r in records] == ["rosbag2", "rosbag2"]
    assert records[0].metadata == {"serialized_metadata": EMPTY_METADATA, "ROS_DISTRO": "jazzy"}
    assert records[1].metadata == {"serialized_metadata": FINAL_METADATA, "ROS_DISTRO": "jazzy"}


def test_metadata_yaml_is_rosbag2_bagfile_information(small_bag):
    text = (small_bag / "metadata.yaml").read_text()
    body = "\n".join("  " + line for line in FINAL_METADATA.splitlines())
    assert text == "rosbag2_bagfile_information:\n" + body


def test_rosbags_parses_our_qos_and_metadata_as_rosbag2(small_bag):
    from rosbags.rosbag2 import Reader
    from rosbags.interfaces import QosDurability, QosHistory, QosReliability

    with Reader(small_bag) as reader:
        assert reader.message_count == 2
        assert reader.duration == 250_000_001  # rosbags reports end - start + 1
        (conn,) = reader.connections
        (qos,) = conn.ext.offered_qos_profiles
        assert (qos.history, qos.depth) == (QosHistory.KEEP_LAST, 7)
        assert qos.reliability == QosReliability.BEST_EFFORT
        assert qos.durability == QosDurability.TRANSIENT_LOCAL
        assert (qos.lifespan.sec, qos.lifespan.nsec) == (1, 500_000_000)
        assert conn.digest == "RIHS01_abc"


def test_qos_text_round_trips_and_reads_rosbag2_v8_integers():
    from hexo_motion.bag.qos import parse_offered_qos, serialize_offered_qos

    (p,) = parse_offered_qos(QOS_TEXT)
    assert serialize_offered_qos([p]) == QOS_TEXT
    v8 = ("- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n  deadline:\n    sec: 2147483647\n"
          "    nsec: 4294967295\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n"
          "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
          "  avoid_ros_namespace_conventions: false")
    (q,) = parse_offered_qos(v8)
    assert (q["history"], q["reliability"], q["durability"], q["liveliness"]) == (
        "keep_last", "best_effort", "transient_local", "automatic")
    # Foxy-era "infinite" encodings become RMW_DURATION_INFINITE, as rosbag2 does.
    assert q["deadline"] == {"sec": 2**63 - 1, "nsec": 999_999_999}
    assert q["liveliness_lease_duration"] == {"sec": 2**63 - 1, "nsec": 999_999_999}
    assert parse_offered_qos("[]") == [] and parse_offered_qos("") == []


def _write_series(bag, n, step_ns, **kw):
    from sensor_msgs.msg import JointState

    from hexo_motion.bag import Rosbag2McapWriter

    sent = []
    with Rosbag2McapWriter(bag, **kw) as w:
        w.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        for i in range(n):
            m = JointState()
            m.name = ["left_hip", "left_knee", "right_hip", "right_knee"]
            m.position = [i * 0.001, -i * 0.002, 0.5, float(i)]
            t = 5_000_000_000 + i * step_ns
            w.write_message("/joint_states", m, t)
            sent.append((t, list(m.position)))
    return sent


def test_split_by_size_gives_several_standalone_files_that_together_are_complete(tmp_path):
    ros_or_skip()
    import yaml
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag = tmp_path / "big"
    sent = _write_series(bag, 400, 2_000_000, chunk_size=1024, max_bag_size=4096)
    files = sorted(bag.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    assert len(files) >= 3
    assert [f.name for f in files] == [f"big_{i}.mcap" for i in range(len(files))]
    got = []
    for f in files:
        with open(f, "rb") as stream:  # each file alone, with its own summary and schemas
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            assert reader.get_summary().statistics.message_count > 0
            got += [(m.log_time, list(d.position)) for _, _, m, d in reader.iter_decoded_messages()]
    assert got == sent
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["relative_file_paths"] == [f.name for f in files]
    assert sum(f["message_count"] for f in info["files"]) == info["message_count"] == 400


def test_split_by_duration_follows_rosbag2s_rule(tmp_path):
    ros_or_skip()
    from hexo_motion.bag import BagReader

    bag = tmp_path / "dur"
    # 100 messages 10 ms apart, split when a message is > 100 ms after the file's first one:
    # 11 messages (0..100 ms) per file -> 9 full files and 1 with the last message.
    _write_series(bag, 100, 10_000_000, max_bag_duration=0.1)
    reader = BagReader(bag)
    counts = []
    for f in reader.files:
        counts.append(sum(1 for _ in BagReader(f).messages()))
    assert counts == [11] * 9 + [1]


@pytest.mark.parametrize("compression, tag", [("zstd", "zstd"), ("lz4", "lz4"), ("none", "")])
def test_compression_options(tmp_path, compression, tag):
    ros_or_skip()
    from mcap.reader import make_reader

    from hexo_motion.bag import BagReader

    bag = tmp_path / compression
    sent = _write_series(bag, 300, 2_000_000, compression=compression, chunk_size=4096)
    with open(bag / f"{compression}_0.mcap", "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 1 and {c.compression for c in chunks} == {tag}
    if tag:
        assert sum(c.compressed_size for c in chunks) < sum(c.uncompressed_size for c in chunks)
    reader = BagReader(bag)
    got = [(m.log_time, list(reader.deserialize(m).position)) for m in reader.messages()]
    assert got == sent


def test_writer_refuses_bad_options_and_existing_output(tmp_path):
    from hexo_motion.bag import Rosbag2McapWriter

    with pytest.raises(ValueError, match="compression"):
        Rosbag2McapWriter(tmp_path / "a", compression="gzip")
    with pytest.raises(ValueError, match="minimum split size"):
        Rosbag2McapWriter(tmp_path / "b", max_bag_size=100)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "x").write_text("x")
    with pytest.raises(FileExistsError, match="already exists"):
        Rosbag2McapWriter(tmp_path / "c")
