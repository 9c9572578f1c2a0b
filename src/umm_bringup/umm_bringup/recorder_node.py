"""recorder_node: every topic of a run into a rosbag2 MCAP bag (umm_bringup.bag). Design: docs/recording.md.

Subscriptions are ``raw=True`` (the CDR bytes are written as they came, never re-serialised),
one per topic, with a QoS that matches the publisher (transient local for latched topics,
best effort for /clock, reliable otherwise) and a deep reader queue so a burst is not lost.
``log_time`` is the receive time on the node clock (sim time with ``use_sim_time``),
``publish_time`` the source stamp: the message's own header stamp (or Clock value) when its
first field is a Header or a Time, else the receive time. (The EventsExecutor, needed to keep up
with ~10k messages/s, delivers no message info, hence no DDS source timestamp.) SIGINT/SIGTERM: the queues are drained,
then the bag is finished (summary, metadata.yaml).

Parameters (config/nodes/recorder_node.yaml):
    bag             bag directory (bags/<run>); relative: against UMM_ROOT or cwd
    topics          ["/name:pkg/msg/Type" (subscribed at once) or "/name" (type from the graph)]
    record_all      also record every other topic that appears in the graph (like ``ros2 bag record -a``)
    transient_local_topics, best_effort_topics   QoS of the recorder's subscriptions
    queue_depth     reader history depth (keep last)
    copy_files      files copied into <bag>/inputs/ at start (the scenario and parameter files)
    discovery_period  wall seconds between graph scans
"""
from __future__ import annotations

import importlib
import os
import shutil
import signal
import sys
import time

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from umm_common.config import ConfigError, Section, resolve_path
from umm_common.runtime import EXIT_CONFIG, init_rclpy, make_executor, shutdown_rclpy

from .bag import INFINITE, BagWriter, cdr_stamp, qos_profile, starts_with_stamp

NODE_NAME = "recorder_node"
HIDDEN = ("/parameter_events", "/rosout")
INFINITE_NS = 9223372036854775807
DEFAULTS = {
    "bag": "",
    "topics": [""],
    "record_all": False,
    "transient_local_topics": ["/reference_trajectory", "/reference_path"],
    "best_effort_topics": ["/clock"],
    "queue_depth": 1000,
    "copy_files": [""],
    "discovery_period": 0.1,
    "use_sim_time": True,
}


def validate_parameters(params, file: str = NODE_NAME) -> dict:
    """Check recorder_node parameters (a Section from ``ros_parameters`` or a plain dict);
    returns the values with defaults. ConfigError names file and field."""
    s = params if isinstance(params, Section) else Section(dict(params), file, f"{NODE_NAME}.ros__parameters")
    out = {
        "bag": s.str("bag", DEFAULTS["bag"]),
        "topics": _names(s, "topics"),
        "record_all": s.bool("record_all", False),
        "transient_local_topics": _names(s, "transient_local_topics"),
        "best_effort_topics": _names(s, "best_effort_topics"),
        "queue_depth": s.int("queue_depth", DEFAULTS["queue_depth"], min=1),
        "copy_files": _names(s, "copy_files"),
        "discovery_period": s.float("discovery_period", DEFAULTS["discovery_period"], min=0.0, strict=True),
        "use_sim_time": s.bool("use_sim_time", True),
    }
    for entry in out["topics"]:
        name, _, type_name = entry.partition(":")
        if not name.startswith("/"):
            raise s.error("topics", f"entry {entry!r}: topic names must be absolute ('/name' or '/name:pkg/msg/Type')")
        if type_name and type_name.count("/") != 2:
            raise s.error("topics", f"entry {entry!r}: type must be pkg/msg/Type")
    for f in out["copy_files"]:
        if not os.path.isfile(resolve_path(f)):
            raise s.error("copy_files", f"file not found: {resolve_path(f)}")
    s.done()
    return out


def _names(s: Section, key: str) -> list:
    raw = s.raw(key, DEFAULTS[key])
    if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
        raise s.error(key, f"must be a list of strings, got {raw!r}")
    return [x for x in raw if x]   # [""] is how an empty string array is written in a params file


def get_message(type_name: str):
    """The Python class of 'pkg/msg/Type' (what rosidl_runtime_py.utilities.get_message does)."""
    pkg, sub, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{sub}"), name)


def offered_qos(info) -> dict:
    """A publisher's QoS from the graph (TopicEndpointInfo.qos_profile) as rosbag2 writes it."""
    q = info.qos_profile
    return qos_profile(
        history=q.history.name.lower(), depth=q.depth, reliability=q.reliability.name.lower(),
        durability=q.durability.name.lower(), deadline=_duration(q.deadline),
        lifespan=_duration(q.lifespan), liveliness=q.liveliness.name.lower(),
        liveliness_lease_duration=_duration(q.liveliness_lease_duration),
        avoid_ros_namespace_conventions=q.avoid_ros_namespace_conventions)


def _duration(d) -> dict:
    ns = int(d.nanoseconds)
    if ns >= INFINITE_NS:
        return dict(INFINITE)
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


class RecorderNode(Node):
    """Records the run's topics into ``bag``. ``counts()`` gives the messages written per topic."""

    def __init__(self, **kwargs):
        kwargs.setdefault("automatically_declare_parameters_from_overrides", False)
        super().__init__(kwargs.pop("node_name", NODE_NAME), **kwargs)
        for key, default in DEFAULTS.items():
            if key != "use_sim_time" and not self.has_parameter(key):
                self.declare_parameter(key, default)
        values = {k: self.get_parameter(k).value for k in DEFAULTS if k != "use_sim_time"}
        values["use_sim_time"] = self.get_parameter("use_sim_time").value
        self.params = validate_parameters(values)
        bag_dir = self.params["bag"] or os.path.join("bags", time.strftime("run_%Y%m%d_%H%M%S"))
        self.bag = BagWriter(resolve_path(bag_dir))
        self._copy_inputs()
        self._subs: dict = {}
        self._types: dict = {}
        self._stamped: dict = {}
        self._first_error: dict = {}
        self.dropped = 0
        self._wanted = {}
        for entry in self.params["topics"]:
            name, _, type_name = entry.partition(":")
            self._wanted[name] = type_name or None
        for name, type_name in self._wanted.items():
            if type_name:
                self._subscribe(name, type_name)
        self._timer = self.create_timer(self.params["discovery_period"], self._discover,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"recording to {self.bag.directory} "
                               f"({len(self._wanted)} topics{', and every other' if self.params['record_all'] else ''})")

    # -- subscriptions -------------------------------------------------------
    def _qos(self, topic: str) -> QoSProfile:
        q = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=self.params["queue_depth"])
        if topic in self.params["best_effort_topics"]:
            q.reliability = ReliabilityPolicy.BEST_EFFORT
        if topic in self.params["transient_local_topics"]:
            q.durability = DurabilityPolicy.TRANSIENT_LOCAL
        return q

    def _subscribe(self, topic: str, type_name: str) -> None:
        msg_type = get_message(type_name)
        self._types[topic] = type_name
        self._subs[topic] = self.create_subscription(
            msg_type, topic, lambda data, t=topic: self._on_message(t, data),
            self._qos(topic), raw=True)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in HIDDEN:
                continue
            if topic not in self._wanted and not self.params["record_all"]:
                continue
            if len(types) != 1:
                self._warn_once(topic, f"{topic}: {len(types)} types in the graph ({types}); not recorded")
                continue
            self._subscribe(topic, types[0])

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._first_error:
            self._first_error[key] = text
            self.get_logger().warn(text)

    # -- recording -------------------------------------------------------------
    def _on_message(self, topic: str, data: bytes) -> None:
        now = self.get_clock().now().nanoseconds
        if not self.bag.has_topic(topic):
            pubs = [offered_qos(i) for i in self.get_publishers_info_by_topic(topic)]
            self.bag.add_topic(topic, self._types[topic], pubs)
            self._stamped[topic] = starts_with_stamp(self._types[topic])
        publish_time = now
        if self._stamped[topic]:
            publish_time = cdr_stamp(data, now)
        self.bag.write(topic, data, log_time=now, publish_time=publish_time)

    def counts(self) -> dict:
        return self.bag.counts()

    def _copy_inputs(self) -> None:
        files = self.params["copy_files"]
        if not files:
            return
        dest = os.path.join(self.bag.directory, "inputs")
        os.makedirs(dest, exist_ok=True)
        for f in files:
            src = resolve_path(f)
            shutil.copy2(src, os.path.join(dest, os.path.basename(src)))

    def finish(self) -> None:
        """Register the wanted topics that never carried a message (so the bag lists them),
        then finish the bag. Idempotent."""
        if self.bag.closed:
            return
        for topic, type_name in self._types.items():
            if not self.bag.has_topic(topic):
                try:
                    pubs = [offered_qos(i) for i in self.get_publishers_info_by_topic(topic)]
                except Exception:   # context already shut down
                    pubs = []
                self.bag.add_topic(topic, type_name, pubs)
        self.bag.close()
        total = sum(self.bag.counts().values())
        self.get_logger().info(f"bag closed: {self.bag.directory}: {total} messages: "
                               + ", ".join(f"{k} {v}" for k, v in self.bag.counts().items()))

    def destroy_node(self):
        self.finish()
        return super().destroy_node()


def drain(executor, node: RecorderNode, idle: float = 0.3, limit: float = 10.0) -> None:
    """Spin until no message arrived for ``idle`` wall seconds (at most ``limit``): what is
    still queued when the stop signal comes is written, not lost."""
    t_end = time.monotonic() + limit
    last = sum(node.counts().values())
    t_last = time.monotonic()
    while time.monotonic() < t_end and time.monotonic() - t_last < idle:
        executor.spin_once(timeout_sec=0.05)
        n = sum(node.counts().values())
        if n != last:
            last, t_last = n, time.monotonic()


def main(args=None) -> int:
    """Record until SIGINT/SIGTERM, drain the queues, finish the bag. Exit 0, or
    parameter error 2 (printed as '<file>: <field>: <what>')."""
    stop = {"flag": False}

    def on_signal(signum, frame):
        stop["flag"] = True

    if not init_rclpy(args, signal_handler_options=SignalHandlerOptions.NO):
        return EXIT_CONFIG
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    node = None
    try:
        try:
            node = RecorderNode()
        except ConfigError as exc:
            print(f"[ERROR] {exc}", file=sys.stderr, flush=True)
            return EXIT_CONFIG
        executor = make_executor()
        executor.add_node(node)
        while not stop["flag"] and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        drain(executor, node)
        node.finish()
        executor.remove_node(node)
        executor.shutdown()
        return 0
    finally:
        if node is not None:
            node.finish()
            node.destroy_node()
        shutdown_rclpy()


if __name__ == "__main__":
    sys.exit(main())
