"""rosbag2-compatible MCAP bags: schema text, writer, reader (see each module's docstring).

``Rosbag2McapWriter`` writes bags that ``ros2 bag info/play``, ``rosbags`` and ``mcap_ros2`` read
as their own; ``BagReader`` reads ours and those recorded by ``ros2 bag record``. Importing this
package does not import rclpy; only typed (de)serialization does.

    with Rosbag2McapWriter("out/walk1", compression="zstd", max_bag_size=0) as bag:
        bag.add_topic("/hexo/joint_states", "sensor_msgs/msg/JointState", offered_qos=[qos_dict()])
        bag.write_message("/hexo/joint_states", msg, log_time_ns)      # rclpy message
        bag.write("/hexo/joint_states", cdr_bytes, log_time_ns)        # serialized bytes

    reader = BagReader("out/walk1")            # folder or one .mcap
    reader.topics()                            # {name: TopicInfo(type_name, offered_qos_profiles, ...)}
    for m, msg in reader.typed_messages(["/hexo/joint_states"]):   # msg None for unknown types
        ...                                    # BagReadError (kind/path/offset) where a file breaks
"""
from .cdr import serialize  # noqa: F401
from .qos import qos_dict  # noqa: F401
from .reader import BagMessage, BagReadError, BagReader, TopicInfo  # noqa: F401
from .schema import MessageDefinition, message_definition, type_description_hash  # noqa: F401
from .writer import Rosbag2McapWriter  # noqa: F401
