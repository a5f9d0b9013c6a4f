"""`ros2 run hexo_motion recorder`: record the graph's topics to a rosbag2 MCAP bag.

Like ``ros2 bag record -s mcap``: all topics by default (hidden ones only on request), or a list
(``--topics``) and/or a regular expression (``--regex``), minus ``--exclude`` (regex) and
``--exclude-topics``. Topics are discovered every ``--polling-interval`` ms, so nodes started
later are recorded from their first discovered message.

Subscriptions are generic (``raw=True``: the CDR bytes go to the bag without deserializing);
their QoS is chosen from the publishers' offered QoS the way rosbag2 does (reliable only if every
publisher is reliable, transient_local only if every one is), and the offered profiles are stored
as ``offered_qos_profiles`` so the player can offer them again. The DDS callback only appends to
a queue; a writer thread serializes chunks and compresses, so a slow chunk does not stall intake
(the subscription queue depth, ``--qos-depth``, absorbs the rest).

SIGINT and SIGTERM both stop discovery, drain what DDS already delivered, write the final
rosbag2 metadata record, the MCAP summary and ``metadata.yaml``, and exit 0.

No topic or message stops the recording: messages are never deserialized; a topic that cannot be
recorded is skipped, logged and counted by reason (``skipped.several_types``,
``skipped.type_not_installed``, ``skipped.add_topic_failed``, ``skipped.subscribe_failed``); an
exception that escapes a callback anyway is counted as ``bug`` and recording goes on. Only a
failing bag write (disk full) ends the recording (exit 1). `/diagnostics` (name
"hexo_motion: recorder", every second on the steady clock): messages received and written, queue
length, topics recorded, skips per reason, clock jumps, bugs.

Time: with ``--use-sim-time`` messages are stamped with the /clock time (as rosbag2 does). A
backward jump of that clock (a simulator reset, a player looping) is logged and counted
(``clock_jumps``): recording goes on, the later messages carry the earlier log times, so a
reader ordering by log time sees both runs interleaved; the warning names the instant.
"""
from __future__ import annotations

import argparse
import collections
import datetime
import re
import signal
import sys
import threading
import time

import rclpy
from rclpy.utilities import remove_ros_args
from rclpy.clock import Clock, ClockType
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from hexo_common import qos as graph_qos
from hexo_common.topics import DIAGNOSTICS

from ..bag import qos as bag_qos
from ..bag.reader import message_class
from ..bag.writer import DEFAULT_CHUNK_SIZE, Rosbag2McapWriter
from .input_guard import InputGuard, on_backward_jump
from .ros_util import diagnostic


_BURST = 256  # messages taken per callback at most, so one busy topic cannot starve the others


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="recorder", description=__doc__.split("\n\n")[0])
    p.add_argument("-o", "--output", help="bag folder to create (default rosbag2_<date-time>)")
    p.add_argument("-a", "--all", action="store_true", help="record all topics (default when no "
                   "--topics/--regex is given)")
    p.add_argument("--topics", nargs="+", default=[], metavar="TOPIC", help="topics to record")
    p.add_argument("-e", "--regex", default="", help="also record topics fully matching this regex")
    p.add_argument("-x", "--exclude", default="", help="skip topics fully matching this regex")
    p.add_argument("--exclude-topics", nargs="+", default=[], metavar="TOPIC")
    p.add_argument("--include-hidden-topics", action="store_true")
    p.add_argument("-p", "--polling-interval", type=int, default=100, metavar="MS",
                   help="topic discovery period in ms (default 100)")
    p.add_argument("-b", "--max-bag-size", type=int, default=0, metavar="BYTES",
                   help="split when a file reaches this size (0 = never)")
    p.add_argument("-d", "--max-bag-duration", type=float, default=0.0, metavar="SECONDS",
                   help="split when a file spans more than this (0 = never)")
    p.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd",
                   help="MCAP chunk compression (default zstd)")
    p.add_argument("--chunk-size", type=int, default=DEFAULT_CHUNK_SIZE, metavar="BYTES")
    p.add_argument("--qos-depth", type=int, default=1000,
                   help="keep_last depth of the recording subscriptions (default 1000)")
    p.add_argument("--use-sim-time", action="store_true", help="stamp messages with /clock time")
    p.add_argument("--node-name", default="hexo_recorder")
    return p


def _hidden(topic: str) -> bool:
    return any(part.startswith("_") for part in topic.split("/"))


def type_hash_string(endpoint) -> str:
    """'RIHS01_<hex>' from a TopicEndpointInfo, '' when the RMW gave none."""
    th = getattr(endpoint, "topic_type_hash", None)
    if th is None or getattr(th, "version", -1) <= 0:
        return ""
    return f"RIHS{th.version:02d}_{bytes(th.value).hex()}"


class TopicSelector:
    """rosbag2's include/exclude rule: (list or regex, or all) and not (exclude list or regex)."""

    def __init__(self, topics=(), regex="", exclude="", exclude_topics=(), include_hidden=False,
                 own_topics=()):
        self.topics = set(topics)
        self.regex = re.compile(regex) if regex else None
        self.exclude = re.compile(exclude) if exclude else None
        self.exclude_topics = set(exclude_topics)
        self.include_hidden = include_hidden
        self.all = not self.topics and self.regex is None

    def __call__(self, topic: str) -> bool:
        if topic in self.exclude_topics or (self.exclude and self.exclude.fullmatch(topic)):
            return False
        if topic in self.topics:
            return True
        if self.regex is not None and self.regex.fullmatch(topic):
            return True
        return self.all and (self.include_hidden or not _hidden(topic))


class RecorderNode(Node):
    """Discovers topics, subscribes raw, hands bytes to a writer thread."""

    def __init__(self, writer: Rosbag2McapWriter, selector: TopicSelector, *, polling_ms=100,
                 qos_depth=1000, node_name="hexo_recorder", use_sim_time=False):
        super().__init__(node_name)
        if use_sim_time:
            self.set_parameters([Parameter("use_sim_time", value=True)])
        self.writer = writer
        self.selector = selector
        # rosbag2 stamps with the node clock; without sim time that is the system clock, read
        # directly (time.time_ns) because rclpy's Clock.now() costs several microseconds.
        self._now_ns = (lambda clock=self.get_clock(): clock.now().nanoseconds) if use_sim_time \
            else time.time_ns
        self.qos_depth = qos_depth
        self.queue: collections.deque = collections.deque()
        self.received = 0
        self.subscribed: dict[str, object] = {}
        self.skipped: set[str] = set()
        self.write_error: BaseException | None = None
        self.guard = InputGuard(self)              # skips per reason, bugs; throttled log
        self.clock_jumps = 0
        self.last_jump = ""
        self._stop_writer = threading.Event()
        self._thread = threading.Thread(target=self._drain_loop, name="bag-writer", daemon=True)
        self._thread.start()
        self.pub_diag = self.create_publisher(DiagnosticArray, DIAGNOSTICS, graph_qos.RELIABLE)
        self.guard.wrap(self.discover)()
        # Discovery runs on the steady clock: with use_sim_time a ROS-clock timer would not fire
        # until /clock flows, so topics published before that would be missed.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(max(polling_ms, 10) / 1000.0, self.guard.wrap(self.discover), clock=steady)
        self.create_timer(1.0, self.guard.wrap(self.on_diagnostics), clock=steady)
        self._jump_handle = on_backward_jump(self, self.guard.wrap(self.on_clock_jump, "on_clock_jump"))

    def on_clock_jump(self, why: str) -> None:
        """The stamping clock went back: say so, count it, keep recording (see the module doc)."""
        self.clock_jumps += 1
        self.last_jump = f"{why} at log time {self._now_ns() * 1e-9:.3f} s"
        self.get_logger().warning(f"{self.last_jump}: recording goes on; later messages carry earlier log "
                                  f"times", throttle_duration_sec=1.0)

    def skip(self, topic: str, reason: str, detail: str) -> None:
        self.skipped.add(topic)
        self.guard.reject(reason, f"not recording {topic}: {detail}")

    def on_diagnostics(self) -> None:
        skipped = {f"skipped.{k}": v for k, v in sorted(self.guard.rejected.items()) if k != "bug"}
        values = {"received": self.received + len(self.queue), "written": self.received, "queued": len(self.queue),
                  "topics": len(self.subscribed), **skipped, "bug": self.guard.rejected.get("bug", 0),
                  "clock_jumps": self.clock_jumps, "last_clock_jump": self.last_jump,
                  "write_error": repr(self.write_error) if self.write_error else ""}
        level = DiagnosticStatus.ERROR if self.write_error else (
            DiagnosticStatus.WARN if (self.guard.total or self.clock_jumps) else DiagnosticStatus.OK)
        self.pub_diag.publish(diagnostic(self, "hexo_motion: recorder", level,
                                         self.guard.last or self.last_jump or "ok", values))

    # -- discovery --------------------------------------------------------------------------------

    def discover(self):
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subscribed or topic in self.skipped or not self.selector(topic):
                continue
            if len(types) != 1:
                self.skip(topic, "several_types", f"it has several types {types}")
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # no publisher yet (a subscriber-only topic): look again next poll
            try:
                self._subscribe(topic, types[0], publishers)
            except Exception as exc:  # e.g. a QoS rclpy refuses: skip this topic, keep the rest
                self.skip(topic, "subscribe_failed", f"{type(exc).__name__}: {exc}")

    def _subscribe(self, topic, type_name, publishers):
        cls = message_class(type_name)
        if cls is None:
            self.skip(topic, "type_not_installed", f"type {type_name} is not installed here")
            return
        offers = [bag_qos.dict_from_rclpy(p.qos_profile) for p in publishers]
        hashes = {type_hash_string(p) for p in publishers} - {""}
        try:
            self.writer.add_topic(topic, type_name, offered_qos=offers, exact_cdr=True,
                                  type_hash=hashes.pop() if len(hashes) == 1 else None)
        except Exception as exc:  # e.g. definition not found: say so, keep recording the rest
            self.skip(topic, "add_topic_failed", str(exc))
            return
        qos = bag_qos.subscription_qos_for_offers(offers, depth=self.qos_depth)
        now_ns = self._now_ns
        queue = self.queue
        holder = []

        def on_message(data, info, topic=topic):
            queue.append((topic, data, now_ns(), info.get("source_timestamp", 0),
                          info.get("publication_sequence_number", 0)))
            # Take what DDS already holds for this topic right here: one executor wake-up per
            # burst instead of per message (the executor's wait-set rebuild dominates the cost).
            handle = holder[0].handle
            for _ in range(_BURST):
                try:
                    with handle:
                        taken = handle.take_message(cls, True)
                except Exception:  # handle destroyed at shutdown
                    return
                if taken is None:
                    return
                data, info = taken
                queue.append((topic, data, now_ns(), info.get("source_timestamp", 0),
                              info.get("publication_sequence_number", 0)))

        sub = self.create_subscription(cls, topic, self.guard.wrap(on_message, f"on_message {topic}"), qos, raw=True)
        holder.append(sub)
        self.subscribed[topic] = sub
        self.get_logger().info(f"recording {topic} [{type_name}] "
                               f"({qos.reliability.name.lower()}, {qos.durability.name.lower()})")

    # -- writing ----------------------------------------------------------------------------------

    def _drain_loop(self):
        queue, writer = self.queue, self.writer
        while True:
            try:
                topic, data, log_time, pub_time, seq = queue.popleft()
            except IndexError:
                if self._stop_writer.is_set():
                    return
                time.sleep(0.002)
                continue
            try:
                writer.write(topic, data, log_time, pub_time or log_time, seq)
                self.received += 1
            except BaseException as exc:  # disk full etc.: remember and stop writing
                self.write_error = exc
                return

    def stop_subscriptions(self):
        for sub in self.subscribed.values():
            self.destroy_subscription(sub)

    def finish_writing(self, timeout: float = 30.0):
        self._stop_writer.set()
        self._thread.join(timeout)


def default_bag_name() -> str:
    return datetime.datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def main(argv=None) -> int:
    # `ros2 run`/launch append `--ros-args ...` (remaps, node name, parameters): rclpy takes those,
    # argparse the rest.
    full = sys.argv[1:] if argv is None else list(argv)
    args = build_parser().parse_args(remove_ros_args(["prog", *full])[1:])
    output = args.output or default_bag_name()
    try:
        selector = TopicSelector(args.topics, args.regex, args.exclude, args.exclude_topics,
                                 args.include_hidden_topics)
        writer = Rosbag2McapWriter(output, compression=args.compression, chunk_size=args.chunk_size,
                                   max_bag_size=args.max_bag_size,
                                   max_bag_duration=args.max_bag_duration)
    except (OSError, ValueError, re.error) as exc:
        print(f"[recorder] ERROR: {exc}", file=sys.stderr, flush=True)
        return 1
    rclpy.init(args=[sys.argv[0], *full], signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    signals = []

    def on_signal(signum, _frame):
        signals.append(signal.Signals(signum).name)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    node = RecorderNode(writer, selector, polling_ms=args.polling_interval, qos_depth=args.qos_depth,
                        node_name=args.node_name, use_sim_time=args.use_sim_time)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    log = node.get_logger()
    log.info(f"recording to {output} (compression {args.compression}); SIGINT/SIGTERM to stop")
    print(f"[recorder] ready: writing {output}", flush=True)
    code = 0
    try:
        while not stop.is_set() and node.write_error is None:
            executor.spin_once(timeout_sec=0.05)
        # Drain what DDS already delivered: take until the queues stay empty for a moment.
        deadline = time.monotonic() + 2.0
        idle_since = time.monotonic()
        while time.monotonic() < deadline and time.monotonic() - idle_since < 0.2:
            before = len(node.queue) + node.received
            executor.spin_once(timeout_sec=0.02)
            if len(node.queue) + node.received != before:
                idle_since = time.monotonic()
    finally:
        node.stop_subscriptions()
        node.finish_writing()
        if node.write_error is not None:
            print(f"[recorder] ERROR writing the bag: {node.write_error}", file=sys.stderr, flush=True)
            code = 1
        writer.close()
        counts = writer.topic_message_counts()
        print(f"[recorder] {'/'.join(signals) or 'stopped'}: bag {output} closed, "
              f"{writer.message_count} messages in {len(writer.files)} file(s): {counts}", flush=True)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return code


if __name__ == "__main__":
    sys.exit(main())
