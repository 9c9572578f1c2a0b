"""What the launcher sees of a run: the ROS graph (is every contract edge there?), the sim time
(/clock) for the progress line, and the recorder's own status on /diagnostics (is it idle,
has it lost anything?). docs/launcher.md, steps 3-5."""
from __future__ import annotations

import sys
import time

from .plan import GRAPH

#: the task name of the recorder's status on /diagnostics ("recorder_node: recording")
RECORDER_TASK = "recording"


class GraphWatcher:
    """An rclpy node of the launcher in the run's domain: graph queries, /clock progress and the
    recorder's status (``recorder_status(after)``)."""

    def __init__(self, domain_id: int, recorder: str = "recorder_node", graph: dict | None = None):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.context import Context
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock

        from .bag import cdr_stamp

        self.context = Context()
        rclpy.init(args=[], context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("umm_launcher", context=self.context,
                                      enable_rosout=False, start_parameter_services=False)
        self.sim_time_ns = None
        self.graph = GRAPH if graph is None else graph
        self._cdr_stamp = cdr_stamp
        self._recorder_name = f"{recorder}: {RECORDER_TASK}"
        self._recorder = []          # (monotonic receive time, {key: value}, level, message), newest last

        def on_clock(data):
            self.sim_time_ns = self._cdr_stamp(data, 0)

        def on_diagnostics(msg):
            for st in msg.status:
                if st.name == self._recorder_name:
                    self._recorder.append((time.monotonic(), {kv.key: kv.value for kv in st.values},
                                           st.level, st.message))
                    del self._recorder[:-20]

        self.node.create_subscription(Clock, "/clock", on_clock,
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, 50)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_some(self) -> None:
        for _ in range(5):
            self.executor.spin_once(timeout_sec=0)

    def recorder_status(self, after: float | None = None):
        """The newest status of the recorder received after monotonic time ``after``, as
        (values, level, message), or None."""
        for t, values, level, message in reversed(self._recorder):
            if after is None or t > after:
                return values, level, message
            break
        return None

    def wait_recorder_idle(self, after: float, limit: float, alive=lambda: True, grace: float = 0.2) -> bool:
        """Wait (at most ``limit`` s) until the recorder's latest status says it is idle (no
        message arrived for its ``idle_time``: every node has published what it had to, and the
        recorder took it) and ``grace`` s have passed since ``after`` (sim_node's end), time
        for a "busy again" status to arrive. The recorder publishes its status at once on
        every idle/busy change, so its latest status is its state. True when it is idle."""
        t_end = time.monotonic() + limit
        while time.monotonic() < t_end and alive():
            self.spin_some()
            st = self.recorder_status()
            if st is not None and st[0].get("idle") == "true" and time.monotonic() - after >= grace:
                return True
            time.sleep(0.02)
        return False

    # -- lifecycle (umm_common.lifecycle): the standard services of a managed node ----------
    def _call(self, node: str, service: str, srv_type, request, timeout: float):
        key = (node, service)
        clients = self.__dict__.setdefault("_clients", {})
        if key not in clients:
            clients[key] = self.node.create_client(srv_type, f"/{node}/{service}")
        client = clients[key]
        t_end = time.monotonic() + timeout
        while not client.service_is_ready():
            if time.monotonic() > t_end:
                return None
            self.spin_some()
            time.sleep(0.02)
        future = client.call_async(request)
        while not future.done():
            if time.monotonic() > t_end:
                return None
            self.executor.spin_once(timeout_sec=0.05)
        return future.result()

    def lifecycle_state(self, node: str, timeout: float = 5.0) -> str | None:
        """The label of ``node``'s lifecycle state ("unconfigured", "inactive", "active", ...),
        None when its get_state service did not answer within ``timeout``."""
        from lifecycle_msgs.srv import GetState
        res = self._call(node, "get_state", GetState, GetState.Request(), timeout)
        return None if res is None else res.current_state.label

    def change_state(self, node: str, transition: str, timeout: float = 30.0) -> bool | None:
        """Trigger ``transition`` ("configure", "activate", "deactivate", "cleanup", "shutdown")
        on ``node``; True/False as the node answered, None when it did not answer in time."""
        from lifecycle_msgs.msg import Transition
        from lifecycle_msgs.srv import ChangeState
        ids = {"configure": Transition.TRANSITION_CONFIGURE, "activate": Transition.TRANSITION_ACTIVATE,
               "deactivate": Transition.TRANSITION_DEACTIVATE, "cleanup": Transition.TRANSITION_CLEANUP,
               "shutdown": Transition.TRANSITION_UNCONFIGURED_SHUTDOWN}
        req = ChangeState.Request()
        req.transition.id = ids[transition]
        res = self._call(node, "change_state", ChangeState, req, timeout)
        return None if res is None else bool(res.success)

    def snapshot(self) -> dict:
        """{topic: {"publishers": [node...], "subscribers": [node...]}} for the contract's topics."""
        out = {}
        for topic in self.graph:
            pubs = sorted(i.node_name for i in self.node.get_publishers_info_by_topic(topic))
            subs = sorted(i.node_name for i in self.node.get_subscriptions_info_by_topic(topic)
                          if i.node_name != "umm_launcher")
            out[topic] = {"publishers": pubs, "subscribers": subs}
        return out

    def missing(self, nodes: set, snapshot: dict | None = None, aliases: dict | None = None) -> list:
        """Contract edges among ``nodes`` not yet in the graph, as readable strings (only edges
        between started nodes count: a run without recorder has no recorder edges).
        ``aliases`` {(topic, node): host}: the host's subscription of the topic counts for the
        node's (a composed process takes a topic published outside once, for its nodes:
        umm_bringup.composition)."""
        snap = snapshot or self.snapshot()
        aliases = aliases or {}
        gaps = []
        for topic, (pub, subs) in self.graph.items():
            if pub in nodes and pub not in snap[topic]["publishers"]:
                gaps.append(f"{pub} publishes {topic}")
            for s in subs:
                if s in nodes and s not in snap[topic]["subscribers"] and \
                        aliases.get((topic, s)) not in snap[topic]["subscribers"]:
                    gaps.append(f"{s} subscribes {topic}")
        return gaps

    def close(self) -> None:
        import rclpy
        try:
            self.executor.shutdown()
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)


class Progress:
    """'[run] sim 1.20 / 4.20 s  29%  wall 3.1 s  0.39x real time', once a second (\\r on a tty)."""

    def __init__(self, run_name, duration, enabled=True, log=print):
        self.run_name, self.duration, self.enabled, self.log = run_name, duration, enabled, log
        self.tty = enabled and sys.stdout.isatty()
        self._last = 0.0
        self._open = False

    def line(self, text: str) -> None:
        if not self.enabled:
            return
        if self._open:
            sys.stdout.write("\n")
            self._open = False
        self.log(f"[{self.run_name}] {text}")

    def warn(self, text: str) -> None:
        """A WARNING line, shown also with progress off (on stderr then)."""
        if self.enabled:
            self.line("WARNING: " + text)
        else:
            print(f"[{self.run_name}] WARNING: {text}", file=sys.stderr, flush=True)

    def update(self, sim_ns, wall, force=False) -> None:
        if not self.enabled or sim_ns is None:
            return
        now = time.monotonic()
        if not force and now - self._last < (0.25 if self.tty else 1.0):
            return
        self._last = now
        t = sim_ns * 1e-9
        text = (f"[{self.run_name}] sim {t:5.2f} / {self.duration:.2f} s {100 * t / self.duration:4.0f}%  "
                f"wall {wall:5.1f} s  {t / max(wall, 1e-9):.2f}x real time")
        if self.tty:
            sys.stdout.write("\r" + text)
            sys.stdout.flush()
            self._open = True
        else:
            self.log(text)

    def done(self) -> None:
        if self._open:
            sys.stdout.write("\n")
            sys.stdout.flush()
            self._open = False
