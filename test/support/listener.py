"""The tests' one ROS listener: an rclpy node in a context of its own, spun in a daemon thread,
keeping (arrival time, message) per subscribed topic.

    listener = Listener({"/hexo/reference": (JointReference, RELIABLE),
                         "/hexo/gait_phase": (GaitPhase, SENSOR_DATA)}, env=domain_env)
    try:
        pub = listener.publisher(ProMPWeights, "/hexo/promp_weights")
        listener.wait_for(lambda: listener.count("/hexo/reference") >= 10, timeout=5)
        refs = [m for _, m in listener.get("/hexo/reference")]
        recent = listener.since("/hexo/reference", t0)
    finally:
        listener.close()

`topics` maps a topic to (message class, QoS): the QoS is anything rclpy's create_subscription
takes (a depth, a QoSProfile), RELIABLE (depth 100: reliable, volatile) or SENSOR_DATA
(rclpy.qos.qos_profile_sensor_data: best effort). Arrival times are `clock()` at the callback:
time.monotonic by default, time.time where a test compares them with wall-clock stamps (a
browser's Date.now()). rclpy is imported when a Listener is made, so importing this module costs
nothing in a test file that skips without ROS.

For a test node that also publishes or calls services (test/vcan), a subclass passes start=False,
creates its publishers and clients on `self.node`, then calls `start()` (spinning begins only
then, as if it had all been created before the executor), runs its own loops with
`background(target)` (`while self.running: ...`; close() stops and joins them before it destroys
the node), and calls a service with `call(client, request, timeout)`. raw={topic, ...} keeps a
topic's messages serialized (bytes; rclpy.serialization.deserialize_message when needed).
"""
from __future__ import annotations

import collections
import math
import os
import threading
import time

RELIABLE = 100                 # rclpy's int QoS: reliable, volatile, keep the last 100
SENSOR_DATA = "sensor_data"    # rclpy.qos.qos_profile_sensor_data (best effort, keep the last 5)


class Listener:
    """Subscribes to `topics` ({topic: (message class, QoS)}) as node `name`.

    env: the graph's environment; its ROS_DOMAIN_ID becomes this process's before rclpy starts
    (without it, the process's own ROS_DOMAIN_ID). keep: {topic: n} keeps only the last n messages
    of a busy topic whose history the test does not need (e.g. /clock). raw: topics subscribed with
    raw=True (serialized messages kept). start=False: spin only once `start()` is called."""

    close_timeout = 2.0   # s close() waits for each thread (the spin thread, then background ones)

    def __init__(self, topics: dict, *, name: str = "test_listener", env: dict | None = None,
                 clock=time.monotonic, keep: dict | None = None, raw=(), start: bool = True):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.qos import qos_profile_sensor_data

        if env is not None:
            os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
        self._rclpy = rclpy
        self._clock = clock
        self.lock = threading.Lock()
        self.data = {topic: collections.deque(maxlen=(keep or {}).get(topic)) for topic in topics}
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        for topic, (cls, qos) in topics.items():
            qos = qos_profile_sensor_data if isinstance(qos, str) and qos == SENSOR_DATA else qos
            self.node.create_subscription(cls, topic, lambda m, topic=topic: self._keep(topic, m), qos,
                                          raw=topic in raw)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._running = True
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._background: list[threading.Thread] = []
        if start:
            self.start()

    def start(self):
        """Start spinning (done by the constructor unless start=False)."""
        self._thread.start()

    @property
    def running(self) -> bool:
        """True until close(): the condition of a `background` loop."""
        return self._running and self.context.ok()

    def background(self, target, name: str | None = None) -> threading.Thread:
        """Run `target` in a daemon thread now; close() waits for it (`while self.running`)."""
        thread = threading.Thread(target=target, name=name, daemon=True)
        self._background.append(thread)
        thread.start()
        return thread

    def _keep(self, topic, msg):
        now = self._clock()
        with self.lock:
            self.data[topic].append((now, msg))

    def _spin(self):
        while self._running and self.context.ok():
            self.executor.spin_once(timeout_sec=0.05)

    # -- what arrived -------------------------------------------------------------------------
    def get(self, topic: str) -> list:
        """Every (arrival, message) of `topic` so far (a copy)."""
        with self.lock:
            return list(self.data[topic])

    def since(self, topic: str, t: float) -> list:
        """The (arrival, message) of `topic` that arrived at `t` or later."""
        with self.lock:
            return [(a, m) for a, m in self.data[topic] if a >= t]

    def count_since(self, topic: str, t: float = -math.inf) -> int:
        with self.lock:
            return sum(1 for a, _ in self.data[topic] if a >= t)

    def count(self, topic: str | None = None) -> int:
        """Messages of `topic` so far, or of every topic when None."""
        with self.lock:
            return len(self.data[topic]) if topic is not None else sum(len(d) for d in self.data.values())

    def latest(self, topic: str):
        """The last (arrival, message) of `topic`, or None."""
        with self.lock:
            return self.data[topic][-1] if self.data[topic] else None

    def snapshot(self) -> dict:
        """{topic: [(arrival, message)]} of every topic."""
        with self.lock:
            return {topic: list(d) for topic, d in self.data.items()}

    def wait_for(self, predicate, timeout: float = 10.0, interval: float = 0.05) -> bool:
        """Poll `predicate` until it is true or `timeout` s passed; its last value, as a bool."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(interval)
        return bool(predicate())

    # -- talking to the graph -----------------------------------------------------------------
    def publisher(self, cls, topic: str, qos=10):
        return self.node.create_publisher(cls, topic, qos)

    def call(self, client, request, timeout: float):
        """The response of service `client` to `request`, or None when the service is not there
        within `timeout` s or does not answer within `timeout` s more."""
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        fut = client.call_async(request)
        if not self.wait_for(fut.done, timeout, 0.05):
            return None
        return fut.result()

    def close(self):
        if not self._running:
            return
        self._running = False
        for thread in [self._thread, *self._background]:
            if thread.is_alive():
                thread.join(self.close_timeout)
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.shutdown(context=self.context)
