"""ROS 2 bags in and out: record a simulated run, replay any robot's bag through the loop.

- :mod:`bvm.bags.messages`: the message types (``audio_common_msgs`` registered) and conversions;
- :class:`BagWriter` (``.mcap`` file or rosbag2 folder), :class:`SimRecorder` (``bvm run --record``);
- :func:`read_bag` with a :class:`TopicsConfig` (``topics/*.toml``): stamp-sorted, checked streams;
- :mod:`bvm.bags.sources`: replay sources implementing the loop's protocols; :func:`replay_bag`
  (``bvm replay``).
"""

from bvm.bags.reader import BagStreams, read_bag
from bvm.bags.record import SimRecorder
from bvm.bags.replay import ReplayConfig, ReplayResult, replay_bag
from bvm.bags.topics import TopicsConfig, default_topics_path, load_topics
from bvm.bags.writer import BagWriter

__all__ = ["BagStreams", "read_bag", "SimRecorder", "ReplayConfig", "ReplayResult", "replay_bag", "TopicsConfig",
           "default_topics_path", "load_topics", "BagWriter"]
