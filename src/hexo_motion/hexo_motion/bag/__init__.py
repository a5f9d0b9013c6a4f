"""rosbag2-compatible MCAP bags: schema text, writer, reader (see each module's docstring).

``Rosbag2McapWriter`` writes bags that ``ros2 bag info/play``, ``rosbags`` and ``mcap_ros2`` read
as their own; ``BagReader`` reads ours and those recorded by ``ros2 bag record``. Importing this
package does not import rclpy; only typed (de)serialization does.
"""
from .cdr import serialize  # noqa: F401
from .reader import BagMessage, BagReadError, BagReader, TopicInfo  # noqa: F401
from .schema import MessageDefinition, message_definition, type_description_hash  # noqa: F401
from .writer import Rosbag2McapWriter  # noqa: F401
