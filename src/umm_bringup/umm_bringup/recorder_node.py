"""recorder_node: every topic of a run into a rosbag2 MCAP bag (umm_bringup.bag). Design: docs/recording.md.

Subscriptions are ``raw=True`` (the CDR bytes are written as they came, never re-serialised),
one per topic, with a QoS that matches the publisher (transient local for latched topics,
best effort for /clock, reliable otherwise) and a deep reader queue (``queue_depth``, 10000)
so a burst waits in the reader's history instead of being overwritten.
``log_time`` is the receive time on the node clock (sim time with ``use_sim_time``),
``publish_time`` the source stamp: the message's own header stamp (or Clock value) when its
first field is a Header or a Time, else the receive time. (The EventsExecutor, needed to keep up
with ~10k messages/s, delivers no message info, hence no DDS source timestamp.)

Lost messages are counted per topic, from two sources: the middleware's "message lost" status
(every subscription, polled: see :func:`message_lost_event`; rmw_fastrtps reports the samples a
reliable writer dropped from its history before this reader had them, and the gaps a
best-effort reader saw), and, for the
stamped per-step topics (``step_topics``) when ``step_period`` > 0, gaps in the stamp sequence
(a stamp more than one period after the previous one). The larger of the two counts of a topic
is its loss. It is on /diagnostics (status ``recorder_node: recording``, WARN when anything is
lost), in the bag's metadata.yaml (``custom_data``: ``umm.lost_messages``,
``umm.lost_by_topic``) and printed as the last line when the bag is closed.

The same status says whether the recorder is idle: no message (other than /diagnostics) for
``idle_time`` wall seconds; it is published every ``diagnostics_period`` and at once when the
recorder becomes idle or busy again, so its latest status is its state. The launcher waits for
"idle" before stopping the nodes.
SIGINT/SIGTERM: the queues are drained (until idle), then the bag is finished (summary,
metadata.yaml).

Parameters: the table PARAMETERS (config/nodes/recorder_node.yaml, docs/recording.md).
"""
from __future__ import annotations

import importlib
import json
import os
import shutil
import signal
import sys
import threading
import time
from types import SimpleNamespace

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from umm_common import diagnostics, topics as contract
from umm_common.config import ConfigError, as_section, resolve_path
from umm_common.parameters import Param, ParameterTable
from umm_common.runtime import EXIT_CONFIG, declare_parameters, init_rclpy, make_executor, parameters_label, \
    shutdown_rclpy
from umm_common.timing import freeze_startup_heap, realtime_scheduling, warm_caller_lookup

from .bag import INFINITE, BagError, BagWriter, cdr_stamp, qos_profile, starts_with_stamp

NODE_NAME = "recorder_node"
HIDDEN = ("/parameter_events", "/rosout")
INFINITE_NS = 9223372036854775807
#: the task of the recorder's status on /diagnostics ("recorder_node: recording")
STATUS_TASK = "recording"
#: wall s between polls of the subscriptions' "message lost" status
LOST_POLL_PERIOD = 0.2

PARAMETERS = ParameterTable(
    NODE_NAME,
    Param("bag", "bag directory ('' = bags/run_<date>_<time>; relative: against $UMM_ROOT or the current "
                 "directory); must not hold a bag already", "", kind="str"),
    Param("topics", "'/name:pkg/msg/Type' (subscribed at once) or '/name' (type from the graph)", [],
          kind="strings"),
    Param("record_all", "also record every other topic of the graph (ros2 bag record -a)", False),
    Param("transient_local_topics", "topics subscribed transient local (latched)",
          ["/reference_trajectory", "/reference_path"], kind="strings"),
    Param("best_effort_topics", "topics subscribed best effort", ["/clock"], kind="strings"),
    Param("queue_depth", "reader history per topic (keep last): a burst waits here", 10000, min=1),
    Param("copy_files", "files copied into <bag>/inputs/ at start", [], kind="strings"),
    Param("discovery_period", "wall s between graph scans (untyped topics, record_all)", 0.1, min=0.0, above=True),
    Param("step_period", "s between the stamps of the step_topics (lockstep: the control period; "
                         "the launcher sets it); a larger gap counts the missing messages as lost; 0 = no check",
          0.0, min=0.0),
    Param("step_topics", "stamped topics with one message per step_period (checked for stamp gaps)",
          ["/joint_states", "/drive_states", "/idp/torques", "/observer/disturbance",
           "/observer/diagnosis", "/observer/residual"], kind="strings"),
    Param("idle_time", "wall s without a message after which the recorder is idle (status on /diagnostics; "
                       "the drain on SIGINT/SIGTERM ends then)", 0.3, min=0.0, above=True),
    Param("drain_limit", "wall s at most for the drain on SIGINT/SIGTERM", 10.0, min=0.0),
    Param("diagnostics_period", "wall s between /diagnostics reports", 1.0, min=0.0, above=True),
    Param("realtime_priority", "0: normal scheduling; 1-99: the recorder's process on SCHED_FIFO at that "
                               "priority (--realtime: 40, below the control nodes' 50, above everything "
                               "else, so a busy machine does not starve the bag)", 0, min=0, max=99),
)


def validate_parameters(params, file: str = NODE_NAME) -> dict:
    """Check recorder_node parameters (a Section from ``ros_parameters`` or a plain dict);
    returns the values with defaults. ConfigError names file and field."""
    s = as_section(params, file)
    if not s.path:
        s.path = f"{NODE_NAME}.ros__parameters"
    out = PARAMETERS.validate(s)
    for key in ("topics", "transient_local_topics", "best_effort_topics", "step_topics"):
        for entry in out[key]:
            name, _, type_name = entry.partition(":")
            if not name.startswith("/"):
                raise s.error(key, f"entry {entry!r}: topic names must be absolute ('/name' or '/name:pkg/msg/Type')")
            if key != "topics" and type_name:
                raise s.error(key, f"entry {entry!r}: a topic name, without type")
            if type_name and type_name.count("/") != 2:
                raise s.error(key, f"entry {entry!r}: type must be pkg/msg/Type")
    names = [e.partition(":")[0] for e in out["topics"]]
    if len(set(names)) != len(names):
        raise s.error("topics", f"a topic is listed twice: {names}")
    if not out["topics"] and not out["record_all"]:
        raise s.error("topics", "is empty and record_all is false: nothing would be recorded "
                                "(list '/name:pkg/msg/Type' entries, or set record_all: true)")
    for f in out["copy_files"]:
        if not os.path.isfile(resolve_path(f)):
            raise s.error("copy_files", f"file not found: {resolve_path(f)}")
    if out["bag"]:
        problem = _unwritable(resolve_path(out["bag"]))
        if problem:
            raise s.error("bag", problem)
    return out


def _unwritable(path: str) -> str | None:
    """Why a bag directory cannot be created or written at ``path`` (None when it can)."""
    if os.path.exists(path) and not os.path.isdir(path):
        return f"{path} exists and is not a directory"
    probe = path
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    if not os.path.isdir(probe):
        return f"cannot create {path}: {probe} is not a directory"
    if not os.access(probe, os.W_OK | os.X_OK):
        return f"cannot create {path}: {probe} is not writable"
    return None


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


def message_lost_event(subscription):
    """The rmw MESSAGE_LOST event of a subscription, to be polled with ``take_event()``; None
    when the middleware has none.

    Polled from a timer instead of registered with ``event_callbacks=SubscriptionEventCallbacks(
    message_lost=...)``: with the EventsExecutor that registration arms rmw_fastrtps' listener
    callback, whose ``on_sample_lost`` (DataReader mutex, then the event mutex) and
    ``take_event`` (event mutex, then the DataReader mutex) deadlock under real loss (AB-BA,
    ros2/rmw_fastrtps#890; seen here: the recorder hung in take_event after a burst). Polled, the
    listener is never armed for it and ``take_event`` reads the DataReader's own sample-lost
    status: the same counts, no deadlock."""
    try:
        from rclpy.event_handler import QoSSubscriptionEventType
        from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
        with subscription.handle:
            return _rclpy.EventHandle(subscription.handle, QoSSubscriptionEventType.RCL_SUBSCRIPTION_MESSAGE_LOST)
    except Exception:    # UnsupportedEventTypeError (an rmw without it), or an older rclpy
        return None


class LossCounter:
    """Lost messages per topic from rmw "message lost" events and from gaps in the stamps of
    per-step topics; a topic's loss is the larger of its two counts (both may see the same
    messages). No rclpy."""

    def __init__(self, step_period: float = 0.0, step_topics=()):
        self.period_ns = int(round(step_period * 1e9))
        self.step_topics = set(step_topics) if self.period_ns > 0 else set()
        self.events: dict = {}
        self.gaps: dict = {}
        self._last: dict = {}

    def event(self, topic: str, count: int) -> None:
        if count > 0:
            self.events[topic] = self.events.get(topic, 0) + int(count)

    def stamp(self, topic: str, stamp_ns: int) -> int:
        """A message of ``topic`` with this stamp arrived; returns how many it shows lost."""
        if topic not in self.step_topics:
            return 0
        last = self._last.get(topic)
        missing = 0
        if last is not None and stamp_ns > last:
            missing = int(round((stamp_ns - last) / self.period_ns)) - 1
            if missing > 0:
                self.gaps[topic] = self.gaps.get(topic, 0) + missing
            else:
                missing = 0
        if last is None or stamp_ns != last:
            self._last[topic] = stamp_ns      # (a stamp going back: a new run, start again from it)
        return missing

    def by_topic(self) -> dict:
        out = {}
        for t in sorted(set(self.events) | set(self.gaps)):
            n = max(self.events.get(t, 0), self.gaps.get(t, 0))
            if n:
                out[t] = n
        return out

    def total(self) -> int:
        return sum(self.by_topic().values())

    def describe(self) -> str:
        lost = self.by_topic()
        if not lost:
            return "nothing lost"
        return f"{sum(lost.values())} messages lost: " + ", ".join(
            f"{t} {n} (message-lost events {self.events.get(t, 0)}, stamp gaps {self.gaps.get(t, 0)})"
            for t, n in lost.items())

    def custom_data(self) -> dict:
        """The bag's metadata.yaml ``custom_data`` entries (rosbag2: strings only)."""
        detection = "rmw message-lost events on every topic"
        if self.step_topics:
            detection += (f"; stamp gaps of {self.period_ns * 1e-9:g} s on "
                          + ", ".join(sorted(self.step_topics)))
        return {"umm.lost_messages": str(self.total()),
                "umm.lost_by_topic": json.dumps(self.by_topic()),
                "umm.lost_events": json.dumps(dict(sorted(self.events.items()))),
                "umm.lost_stamp_gaps": json.dumps(dict(sorted(self.gaps.items()))),
                "umm.loss_detection": detection}


class RecorderNode(Node):
    """Records the run's topics into ``bag``. ``counts()`` gives the messages written per topic,
    ``lost`` the loss counter."""

    def __init__(self, **kwargs):
        super().__init__(kwargs.pop("node_name", NODE_NAME), **kwargs)
        self.params = p = declare_parameters(self, PARAMETERS, validate_parameters)
        label = parameters_label(self)
        bag_dir = p["bag"] or os.path.join("bags", time.strftime("run_%Y%m%d_%H%M%S"))
        try:
            self.bag = BagWriter(resolve_path(bag_dir))
        except (OSError, BagError) as exc:
            raise ConfigError(label, f"{self.get_name()}.ros__parameters.bag", f"cannot write the bag: {exc}") from None
        try:
            self._copy_inputs()
        except OSError as exc:
            raise ConfigError(label, f"{self.get_name()}.ros__parameters.copy_files", f"cannot copy: {exc}") from None
        self._sim_time = bool(self.get_parameter("use_sim_time").value)
        # the bag and the loss counters are written from two threads in a composed real-time run
        # (the topics taken by call on the simulator's loop thread, /diagnostics and the timers on
        # the executor's): one at a time (BagWriter is not thread-safe)
        self._lock = threading.RLock()
        self._subs: dict = {}
        self._types: dict = {}
        self._stamped: dict = {}
        self._first_error: dict = {}
        self._lost_events: dict = {}            # topic -> rmw MESSAGE_LOST event handle (polled)
        self.lost = LossCounter(p["step_period"], p["step_topics"])
        self.last_activity = time.monotonic()   # wall time of the last message (not /diagnostics)
        self.idle = True
        self._stepping = False                  # a per-step topic's message recorded: the run has begun
        self._step_topics = frozenset(p["step_topics"])
        self._wanted = {}
        for entry in p["topics"]:
            name, _, type_name = entry.partition(":")
            self._wanted[name] = type_name or None
        for name, type_name in self._wanted.items():
            if type_name:
                self._subscribe(name, type_name)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.diag_pub = self.create_publisher(DiagnosticArray, contract.DIAGNOSTICS, 10)
        self._timer = self.create_timer(p["discovery_period"], self._discover, clock=wall)
        self._idle_timer = self.create_timer(min(0.05, p["idle_time"] / 3), self._check_idle, clock=wall)
        self._diag_timer = self.create_timer(p["diagnostics_period"], self.report, clock=wall)
        self._lost_timer = self.create_timer(LOST_POLL_PERIOD, self.poll_lost, clock=wall)
        self.get_logger().info(f"recording to {self.bag.directory} "
                               f"({len(self._wanted)} topics{', and every other' if p['record_all'] else ''})")

    # -- composed: topics taken by call ---------------------------------------
    def take_by_call(self, topic: str, qos=None) -> bool:
        """In a composed process (umm_bringup.composition) the nodes of the process hand this
        recorder the messages of a per-step ``topic`` by call, serialised, once their chain has
        run, instead of through the middleware: True means its subscription may go (the loss of
        that topic is then counted from its stamp gaps only; nothing is lost between calls).
        ``qos``: the local publisher's QoSProfile; the topic goes into the bag now, not at its
        first message (the message definition read from disk, on the control path, measured
        ~1 ms a topic). /diagnostics stays on the middleware: nodes outside the process
        publish it too."""
        if topic in (contract.DIAGNOSTICS,) + HIDDEN or topic not in self._subs:
            return False
        if not self.bag.has_topic(topic):
            self._add_topic(topic, [offered_qos(SimpleNamespace(qos_profile=qos))] if qos is not None else [])
        handle = self._lost_events.pop(topic, None)
        if handle is not None:
            try:
                handle.destroy_when_not_in_use()
            except Exception:   # already gone with the subscription
                pass
        return True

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
        self._subs[topic] = sub = self.create_subscription(
            msg_type, topic, lambda data, t=topic: self._on_message(t, data),
            self._qos(topic), raw=True)
        self._lost_events[topic] = message_lost_event(sub)

    def _discover(self) -> None:
        """The graph, every ``discovery_period`` until the run has begun: the wanted topics not
        typed in ``topics`` (or every topic, ``record_all``) subscribed once they appear, and
        each subscribed topic put into the bag once its publishers are known
        (:meth:`_add_known_topics`)."""
        subscribed = not self.params["record_all"] and all(t in self._subs for t in self._wanted)
        if not subscribed:
            self._subscribe_new()
        if not self._stepping:
            self._add_known_topics()
        if subscribed and (self._stepping or all(self.bag.has_topic(t) for t in self._subs)):
            # no graph scans any more (each takes the executor's thread ~0.2 ms, the GIL a 1 kHz
            # composed loop needs)
            self._timer.cancel()

    def _subscribe_new(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self._subs or topic in HIDDEN:
                continue
            if topic not in self._wanted and not self.params["record_all"]:
                continue
            if len(types) != 1:
                self._warn_once(topic, f"{topic}: {len(types)} types in the graph ({types}); not recorded")
                continue
            self._subscribe(topic, types[0])

    def _add_known_topics(self) -> None:
        """Each subscribed topic into the bag as soon as its publishers are in the graph, before
        its first message: putting a topic in the bag reads its message definition from disk
        (~1 ms a topic), which at the first message held the executor (composed with the
        simulator apart, three such topics at the start held the container ~3 ms, and the
        run's first state was overwritten in its nodes' keep-last-1 input). Not once the run
        has begun (a message of a ``step_topics`` topic recorded; a topic not in by then goes in
        at its first message, as before: a topic never published, /clock in real time, must not
        cost a graph query a tick the whole run). The graph
        queries run outside the bag's lock (a composed real-time simulator's thread hands
        messages in under it)."""
        for topic in list(self._subs):
            if self.bag.has_topic(topic):
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if infos:
                with self._lock:
                    if not self.bag.has_topic(topic):
                        self._add_topic(topic, [offered_qos(i) for i in infos])

    def _warn_once(self, key: str, text: str) -> None:
        if key not in self._first_error:
            self._first_error[key] = text
            self.get_logger().warn(text)

    # -- recording -------------------------------------------------------------
    def _on_message(self, topic: str, data: bytes) -> None:
        with self._lock:
            # receive time on the node clock: the system clock (time.time_ns, what ROS time is
            # without /clock; the clock object costs ~7 us a call, per message) or sim time
            now = self.get_clock().now().nanoseconds if self._sim_time else time.time_ns()
            if not self.bag.has_topic(topic):
                self._add_topic(topic, [offered_qos(i) for i in self.get_publishers_info_by_topic(topic)])
            publish_time = now
            if self._stamped[topic]:
                publish_time = cdr_stamp(data, now)
                if self.lost.stamp(topic, publish_time):
                    self._warn_once(f"gap:{topic}", f"{topic}: gap in the stamps (messages lost; counted)")
            self.bag.write(topic, data, log_time=now, publish_time=publish_time)
            if topic != contract.DIAGNOSTICS:       # (our own status must not keep us busy)
                if not self._stepping and topic in self._step_topics:
                    self._stepping = True
                self.last_activity = time.monotonic()
                if self.idle:
                    self.idle = False
                    self.report()                   # busy again: said at once, as idle is

    def _add_topic(self, topic: str, offered: list) -> None:
        """Put ``topic`` into the bag with its publishers' QoS (``offered``)."""
        self.bag.add_topic(topic, self._types[topic], offered)
        self._stamped[topic] = starts_with_stamp(self._types[topic])

    def _on_lost(self, topic: str, info) -> None:
        """rmw "message lost" status of a subscription: ``total_count_change`` more lost."""
        n = int(getattr(info, "total_count_change", 0) or 0)
        self.lost.event(topic, n)
        if n:
            self._warn_once(f"lost:{topic}", f"{topic}: the middleware reports lost messages (counted)")

    def poll_lost(self) -> None:
        """Take the "message lost" status of every subscription (timer, and at close)."""
        with self._lock:
            for topic, handle in self._lost_events.items():
                if handle is None:
                    continue
                try:
                    with handle:
                        info = handle.take_event()
                except Exception:   # destroyed / context shutting down
                    continue
                if info is not None:
                    self._on_lost(topic, info)

    def counts(self) -> dict:
        return self.bag.counts()

    # -- status ----------------------------------------------------------------
    def status(self):
        lost = self.lost.by_topic()
        idle_for = time.monotonic() - self.last_activity
        values = {"messages": sum(self.counts().values()), "lost": sum(lost.values()),
                  "idle": "true" if self.idle else "false", "idle_for_s": round(idle_for, 3),
                  "topics": len(self._types)}
        values.update({f"lost {t}": n for t, n in lost.items()})
        level = diagnostics.WARN if lost else diagnostics.OK
        message = (f"{values['messages']} messages, {self.lost.describe()}"
                   + (", idle" if self.idle else ""))
        return diagnostics.diagnostic_status(diagnostics.status_prefix(self), STATUS_TASK, level, message,
                                             "umm_bringup", values)

    def report(self) -> None:
        """Publish the status on /diagnostics (periodic, and when the recorder becomes idle)."""
        with self._lock:
            if self.bag.closed:
                return
            try:
                self.diag_pub.publish(diagnostics.diagnostic_array(self.get_clock().now().nanoseconds, [self.status()]))
            except Exception:   # context shutting down
                pass

    def _check_idle(self) -> None:
        if not self.idle and time.monotonic() - self.last_activity >= self.params["idle_time"]:
            self.idle = True
            self.report()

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
        then finish the bag, with the loss counts in its metadata; prints the loss line.
        Idempotent."""
        with self._lock:
            if self.bag.closed:
                return
            self.poll_lost()
            for topic, type_name in self._types.items():
                if not self.bag.has_topic(topic):
                    try:
                        pubs = [offered_qos(i) for i in self.get_publishers_info_by_topic(topic)]
                    except Exception:   # context already shut down
                        pubs = []
                    self.bag.add_topic(topic, type_name, pubs)
            self.bag.close(custom_data=self.lost.custom_data())
            for handle in self._lost_events.values():
                if handle is not None:
                    try:
                        handle.destroy_when_not_in_use()
                    except Exception:
                        pass
            self._lost_events = {}
            total = sum(self.bag.counts().values())
            self.get_logger().info(f"bag closed: {self.bag.directory}: {total} messages: "
                                   + ", ".join(f"{k} {v}" for k, v in self.bag.counts().items()))
            line = f"{self.get_name()}: {self.lost.describe()}"
            if self.lost.total():
                line = f"{self.get_name()}: WARNING: {self.lost.describe()}"
                self.get_logger().warn(self.lost.describe())
            print(line, flush=True)

    def destroy_node(self):
        self.finish()
        return super().destroy_node()


def drain(executor, node: RecorderNode, idle: float | None = None, limit: float | None = None) -> None:
    """Spin until no message arrived for ``idle`` wall seconds (default the node's idle_time;
    at most ``limit``, default drain_limit): what is still queued when the stop signal comes is
    written, not lost."""
    idle = node.params["idle_time"] if idle is None else idle
    limit = node.params["drain_limit"] if limit is None else limit
    t0 = time.monotonic()
    t_end = t0 + limit
    while True:
        now = time.monotonic()
        if now >= t_end or now - max(node.last_activity, t0) >= idle:
            return
        executor.spin_once(timeout_sec=0.05)


def main(args=None) -> int:
    """Record until SIGINT/SIGTERM, drain the queues, finish the bag. Exit 0, or
    parameter error 2 (printed as '[ERROR] <file>: <field>: <what>')."""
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
        if node.params["realtime_priority"] > 0:
            warm_caller_lookup()       # its first log line while recording: not 150 ms
            freeze_startup_heap()      # a real-time run: no collector pass over the start-up heap
        with realtime_scheduling(node.params["realtime_priority"], report=node.get_logger().warn):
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
