"""`ros2 run hexo_motion bag_player BAG`: replay a rosbag2 MCAP bag on its topics, original timing.

Plays bags from our recorder and from real ``ros2 bag record -s mcap``: every message is
published (as its recorded CDR bytes, no re-serialization) when ``(log_time - start) / rate`` has
elapsed on the wall clock since playback began; ``--start-offset`` skips the first seconds,
``--loop`` repeats. ``/clock`` (rosgraph_msgs/Clock) carries the bag time at ``--clock-rate`` Hz
so nodes run with ``use_sim_time:=true`` follow the replay at any rate.

Each topic is offered with the QoS its recorded publishers offered (``offered_qos_profiles``,
rosbag2's adapt_offer_to_recorded_offers rule). A topic whose message type is not installed is
skipped with a warning. A truncated or corrupt file is played up to the last readable message,
then the player reports the file and byte offset where it broke and exits with status 2;
an unreadable bag (missing, not MCAP) exits with status 1 before publishing anything.

Command topics are NOT played unless ``--include-command-topics`` is given: /hexo/reference,
/hexo/promp_weights, /hexo/command_sent and any topic whose type is hexo_msgs/msg/JointReference,
ProMPWeights or JointCommand (what moves a joint, or what was sent to the drives). The player says
which topics it left out and why. Naming such a topic in ``--topics`` without the flag is refused
(exit 1). Played anyway, they do not move anything: receivers check their signatures
(hexo_common/signing.py) and reject a recorded command by its old timestamp (stale_signature, or
replayed if the original was seen).
"""
from __future__ import annotations

import argparse
import re
import signal
import sys
import threading
import time

import rclpy
from rclpy.utilities import remove_ros_args
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from hexo_common import qos as graph_qos
from hexo_common.timeconv import ns_to_stamp
from hexo_common.topics import COMMAND_SENT, PROMP_WEIGHTS, REFERENCE

from ..bag import qos as bag_qos
from ..bag.reader import BagReadError, BagReader, message_class

EXIT_OK, EXIT_UNREADABLE, EXIT_BROKEN = 0, 1, 2

#: Topics that command the exoskeleton (or record what was commanded): not played by default.
COMMAND_TOPICS = frozenset({REFERENCE, PROMP_WEIGHTS, COMMAND_SENT})
#: Message types that command the exoskeleton, on whatever topic: not played by default.
COMMAND_TYPES = frozenset({"hexo_msgs/msg/JointReference", "hexo_msgs/msg/ProMPWeights",
                           "hexo_msgs/msg/JointCommand"})
REPLAY_NOTE = ("receivers reject them anyway: a recorded command carries its old signature timestamp "
               "(stale_signature, or replayed)")


class TopicSelectionError(ValueError):
    """The requested topic selection is refused (message says why and what to do)."""


def is_command_topic(name: str, type_name: str) -> bool:
    """True for a topic that commands the joints (by name or by message type)."""
    return name in COMMAND_TOPICS or type_name in COMMAND_TYPES


def select_topics(topics: dict, args) -> tuple[list, dict]:
    """(topics to play, {topic left out: why}) for ``topics`` = {name: type_name} and the CLI ``args``.

    --topics/--regex choose (default: all), --exclude removes; then command topics are removed
    unless args.include_command_topics. Raises TopicSelectionError when --topics names a command
    topic without --include-command-topics (the user asked for something that will not happen).
    """
    wanted = set(args.topics)
    regex = re.compile(args.regex) if args.regex else None
    exclude = re.compile(args.exclude) if args.exclude else None
    include_commands = getattr(args, "include_command_topics", False)
    if not include_commands:
        named = sorted(t for t in wanted if is_command_topic(t, topics.get(t, "")))
        if named:
            raise TopicSelectionError(
                f"--topics names command topic(s) {named}: command topics are not played unless you pass "
                f"--include-command-topics (and {REPLAY_NOTE})")
    chosen, left_out = [], {}
    for name in sorted(topics):
        if wanted or regex:
            if name not in wanted and not (regex and regex.fullmatch(name)):
                continue
        if exclude and exclude.fullmatch(name):
            continue
        if not include_commands and is_command_topic(name, topics[name]):
            left_out[name] = (f"command topic ({topics[name] or 'no type'}): not played without "
                              f"--include-command-topics")
            continue
        chosen.append(name)
    return chosen, left_out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="bag_player", description=__doc__.split("\n\n")[0])
    p.add_argument("bag", help="bag folder (metadata.yaml + *.mcap) or a single .mcap file")
    p.add_argument("-r", "--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    p.add_argument("-l", "--loop", action="store_true", help="repeat until interrupted")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="SECONDS",
                   help="start this many seconds after the first message of the played topics")
    p.add_argument("--topics", nargs="+", default=[], metavar="TOPIC", help="play only these topics")
    p.add_argument("-e", "--regex", default="", help="play only topics fully matching this regex")
    p.add_argument("-x", "--exclude", default="", help="skip topics fully matching this regex")
    p.add_argument("--include-command-topics", action="store_true",
                   help="also play command topics (/hexo/reference, /hexo/promp_weights, /hexo/command_sent, "
                        "and any JointReference/ProMPWeights/JointCommand topic); left out by default. "
                        "Receivers reject recorded commands anyway by their old signature timestamp")
    p.add_argument("--clock-rate", type=float, default=100.0, metavar="HZ",
                   help="/clock publication rate in wall Hz (0 disables; default 100)")
    p.add_argument("--delay", type=float, default=0.0, metavar="SECONDS",
                   help="wait after creating publishers (lets subscribers match)")
    p.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="SECONDS",
                   help="before playing, wait up to this long until every played topic has a "
                        "matched subscriber (then play anyway, with a warning)")
    p.add_argument("--qos-depth", type=int, default=100,
                   help="minimum keep_last depth offered (default 100: rosbag2 uses 10, which lets "
                        "a reliable publisher overwrite samples a slow subscriber has not taken "
                        "yet when replaying 500 Hz topics faster than real time)")
    p.add_argument("--node-name", default="hexo_bag_player")
    return p


class BagPlayer(Node):
    """Publishers for the selected topics of one bag, and the timed playback loop."""

    def __init__(self, reader: BagReader, args):
        super().__init__(args.node_name)
        self.reader = reader
        self.args = args
        self.stop = threading.Event()
        self.publishers_by_topic = {}
        self.published: dict[str, int] = {}
        self.skipped_types: dict[str, str] = {}
        all_topics = reader.topics()
        chosen, self.left_out = select_topics({n: i.type_name for n, i in all_topics.items()}, args)
        log = self.get_logger()
        for name in chosen:
            info = all_topics[name]
            cls = message_class(info.type_name) if info.type_name else None
            if cls is None:
                self.skipped_types[name] = info.type_name or "<no schema>"
                log.warning(f"skipping {name}: message type {info.type_name or '<none>'} is not "
                            "installed here (its messages are not played)")
                continue
            qos = bag_qos.publisher_qos_for_recorded(info.offered_qos_profiles, depth=args.qos_depth)
            self.publishers_by_topic[name] = self.create_publisher(cls, name, qos)
            self.published[name] = 0
        self.clock_pub = None
        if args.clock_rate > 0:
            from rosgraph_msgs.msg import Clock

            self._clock_msg = Clock()
            self.clock_pub = self.create_publisher(
                Clock, "/clock", graph_qos.CLOCK)

    def wait_for_subscribers(self, timeout: float) -> bool:
        """True once every played topic has a matched subscription (False at the timeout)."""
        deadline = time.monotonic() + timeout
        while not self.stop.is_set():
            if all(p.get_subscription_count() > 0 for p in self.publishers_by_topic.values()):
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return False

    def publish_clock(self, bag_time_ns: int):
        msg = self._clock_msg
        msg.clock = ns_to_stamp(bag_time_ns)
        self.clock_pub.publish(msg)

    def _sleep_until(self, wall_target: float, wall_start: float, bag_start: int, state: dict, bag_target: int):
        """Sleep to ``wall_target`` (monotonic s), publishing /clock on its period meanwhile; the
        clock never passes ``bag_target`` (ns), the bag time of the message waited for (an
        overslept wake-up would otherwise put /clock ahead of the data)."""
        rate = self.args.rate
        while not self.stop.is_set():
            now = time.monotonic()
            if self.clock_pub is not None and now >= state["next_clock"]:
                self.publish_clock(min(bag_target, bag_start + int((now - wall_start) * rate * 1e9)))
                state["next_clock"] = now + 1.0 / self.args.clock_rate
            remaining = wall_target - now
            if remaining <= 0:
                return
            wait = remaining
            if self.clock_pub is not None:
                wait = min(wait, max(state["next_clock"] - now, 0.0))
            time.sleep(min(wait, 0.05))

    def play_once(self) -> tuple[int, float]:
        """One pass over the bag; returns (messages published, wall seconds)."""
        args = self.args
        rate = args.rate
        topics = list(self.publishers_by_topic)
        if not topics:
            return 0, 0.0
        bag_start = None
        wall_start = 0.0
        state = {"next_clock": 0.0}
        count = 0
        for message in self.reader.messages(topics=topics):
            if self.stop.is_set():
                break
            if bag_start is None:
                first = message.log_time
                bag_start = first + int(round(args.start_offset * 1e9))
                if self.clock_pub is not None:
                    # Sim-time nodes learn the start time one clock period before the first data.
                    self.publish_clock(bag_start)
                    time.sleep(1.0 / args.clock_rate)
                wall_start = time.monotonic()
            if message.log_time < bag_start:
                continue
            target = wall_start + (message.log_time - bag_start) / 1e9 / rate
            self._sleep_until(target, wall_start, bag_start, state, message.log_time)
            if self.stop.is_set():
                break
            self.publishers_by_topic[message.topic].publish(message.data)
            self.published[message.topic] += 1
            count += 1
        return count, time.monotonic() - wall_start if bag_start is not None else 0.0


def main(argv=None) -> int:
    # `ros2 run`/launch append `--ros-args ...` (remaps, node name, parameters): rclpy takes those,
    # argparse the rest.
    full = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(remove_ros_args(["prog", *full])[1:])
    if args.rate <= 0:
        print(f"[bag_player] ERROR: --rate must be > 0, got {args.rate}", file=sys.stderr)
        return EXIT_UNREADABLE
    try:
        reader = BagReader(args.bag)
        topics = reader.topics()
    except BagReadError as exc:
        print(f"[bag_player] ERROR: cannot read bag: {exc}", file=sys.stderr, flush=True)
        return EXIT_UNREADABLE
    if not topics:
        why = reader.scan_errors[0] if reader.scan_errors else "no topic in the bag"
        print(f"[bag_player] ERROR: cannot read bag {args.bag}: no readable topic: {why}",
              file=sys.stderr, flush=True)
        return EXIT_UNREADABLE
    try:
        re.compile(args.regex or "")
        re.compile(args.exclude or "")
        chosen, left_out = select_topics({n: i.type_name for n, i in topics.items()}, args)
    except (TopicSelectionError, re.error) as exc:
        print(f"[bag_player] ERROR: {exc}", file=sys.stderr, flush=True)
        return EXIT_UNREADABLE
    if left_out:
        print("[bag_player] left out: " + "; ".join(f"{t}: {why}" for t, why in left_out.items()),
              file=sys.stderr, flush=True)
    if args.include_command_topics:
        commands = [t for t in chosen if is_command_topic(t, topics[t].type_name)]
        if commands:
            print(f"[bag_player] NOTE: playing command topics {commands}: {REPLAY_NOTE}", file=sys.stderr, flush=True)
    rclpy.init(args=[sys.argv[0], *full], signal_handler_options=SignalHandlerOptions.NO)
    player = BagPlayer(reader, args)
    previous = {s: signal.signal(s, lambda *_: player.stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    code = EXIT_OK
    try:
        if args.delay > 0:
            time.sleep(args.delay)
        if args.wait_for_subscribers > 0 and not player.wait_for_subscribers(args.wait_for_subscribers):
            lonely = [t for t, p in player.publishers_by_topic.items() if p.get_subscription_count() == 0]
            print(f"[bag_player] WARNING: no subscriber after {args.wait_for_subscribers:g} s on "
                  f"{lonely}; playing anyway", file=sys.stderr, flush=True)
        print(f"[bag_player] playing {args.bag} at rate {args.rate}: "
              f"{', '.join(player.publishers_by_topic) or 'no playable topic'}", flush=True)
        while True:
            try:
                count, wall = player.play_once()
            except BagReadError as exc:
                print(f"[bag_player] ERROR: bag broken: {exc}. Played the readable part: "
                      f"{player.published}", file=sys.stderr, flush=True)
                code = EXIT_BROKEN
                break
            print(f"[bag_player] pass done: {count} messages in {wall:.3f} s wall", flush=True)
            if not args.loop or player.stop.is_set() or count == 0:
                break
        if player.skipped_types:
            print(f"[bag_player] WARNING: skipped topics with unknown types: {player.skipped_types}",
                  file=sys.stderr, flush=True)
        print(f"[bag_player] published per topic: {player.published}", flush=True)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        # Reliable subscribers must get the last messages too: destroying the publishers right
        # after the final publish() can drop what DDS has not delivered yet.
        from rclpy.duration import Duration
        for pub in player.publishers_by_topic.values():
            pub.wait_for_all_acked(Duration(seconds=2.0))
        player.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
