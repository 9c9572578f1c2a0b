"""Intra-process delivery for nodes composed into one process: what rclcpp calls
``use_intra_process_comms``, which rclpy does not have.

Every node stays its own rclpy Node with its own publishers and subscriptions, and the topic
contract is unchanged on the wire: each publish still goes out through the middleware for
subscribers outside the process (the recorder, a user's tools; one that matches mid-run gets
the topic from at most REFRESH = 64 publishes on: whether there is one is asked of the
middleware every REFRESH publishes, ~3 us a look). Between the nodes of the
process, a per-step topic (reliable, volatile) is delivered by calling the subscriber's
callback with the published message, in publish order, instead of through Fast DDS (serialize,
loop back through the transport, wake the executor, take, deserialize: ~20-50 us per delivery
in one process, measured in issue 8). The local DDS subscriptions are then removed, so nothing
is delivered twice, and a publish with no subscriber outside the process skips the
middleware altogether. A recorder composed into the process (recorder_node) takes the
per-step topics by call too, serialised (``umm_bringup.cdr.serialize``, ~4 us, against ~50 us for a
publish to another process over UDP, measured here); /diagnostics stays on the middleware. What
a chain publishes to the middleware and hands to the recorder goes out in publish order once
the chain has run, after the command: the serialisation, sending and recording of the chain's
messages are off the state-to-command path (a bag's receive times then show when they were
recorded, not when they were made). Latched topics (the reference) and best-effort ones
(/clock) stay on DDS. A per-step topic published outside the process (the simulator or a real
drive stack in its own process, the rest composed) is taken once, by one subscription of the
host node, and handed to every local subscriber by call (``_fan_out``).

Delivery runs the callbacks on the publishing thread, depth first (what a callback publishes is
delivered before the remaining subscribers of the message that triggered it): in real time the
simulator's loop thread publishes a state and the whole chain (idp -> P -> observer -> D^ ->
controller -> command) runs before it returns, so P and D^ carry the state's own stamp. A
chain longer than ``max_chain`` deliveries (a lockstep run is one long chain) yields to the
executor through a timer, so the nodes'
timers (diagnostics, timeouts) still run. Messages are passed by reference: a callback must
not keep the message object (umm's nodes convert it to arrays at once), and a publisher must
not change a message after publishing it (umm's nodes build a new one per publish).
"""
from __future__ import annotations

import threading
from collections import deque

from rclpy.qos import DurabilityPolicy, ReliabilityPolicy


#: publishes between two looks for subscribers outside the process (IntraProcess._wrap)
REFRESH = 64


def _per_step(qos) -> bool:
    return qos.reliability == ReliabilityPolicy.RELIABLE and qos.durability == DurabilityPolicy.VOLATILE


class IntraProcess:
    """Wires the per-step topics between ``nodes`` (call :meth:`wire` once they are built);
    ``host`` is a node of the same executor for the resume timer. A managed node configured
    again (cleanup, configure) is wired again at once (its new publishers and subscriptions):
    the local subscribers of a topic are remembered by their callbacks, which outlive their
    subscriptions, and a node that is not configured gets nothing."""

    def __init__(self, nodes, host, max_chain: int = 32):
        self.nodes = list(nodes)
        self.queue = deque()
        self.outbox_sends = deque()   # (middleware publish, message) of a chain, sent once it has run
        self.outbox = deque()      # (recorder hand-off, message) of a chain, after those sends
        self._owner = None       # thread running a drain
        self.max_chain = int(max_chain)
        self._lock = threading.Lock()
        self._host = host
        self._fans = {}          # (topic, type, QoS) published outside -> {"subscription", "callbacks"}
        self._resume = host.create_timer(1e-6, self._on_resume)
        self._resume.cancel()
        self.links = {}          # topic -> number of local subscribers fed by call
        self.delivered = 0
        self._local = {}         # topic -> [(node, msg_type, callback, raw)] of the local subscribers
        for node in self.nodes:  # managed nodes: wired again after each configure
            hooks = getattr(node, "configured_hooks", None)
            if hooks is not None:
                hooks.append(self.wire)

    def wire(self) -> dict:
        subs = [(node, s) for node in self.nodes for s in list(node.subscriptions)
                if _per_step(s.qos_profile) and (not s.raw or hasattr(node, "take_by_call"))]
        for node in self.nodes:
            for pub in list(node.publishers):
                if not _per_step(pub.qos_profile) or getattr(pub, "_umm_wired", False):
                    continue
                known = self._local.setdefault(pub.topic_name, [])
                for n, s in subs:
                    if s.topic_name != pub.topic_name or s.msg_type is not pub.msg_type:
                        continue
                    if any(k[0] is n and k[2] == s.callback for k in known):
                        continue            # the same node's callback again (it was configured again)
                    if s.raw and not n.take_by_call(s.topic_name, pub.qos_profile):
                        continue
                    known.append((n, s.msg_type, s.callback, s.raw))
                local = [k for k in known if k[1] is pub.msg_type]
                self._wrap(pub, tuple((n, cb) for n, _t, cb, raw in local if not raw),
                           tuple(cb for n, _t, cb, raw in local if raw))
                if local:
                    self.links[pub.topic_name] = len(local)
        for n, s in subs:                   # delivered by call from now on: nothing twice
            known = self._local.get(s.topic_name, ())
            if any(k[0] is n and k[2] == s.callback for k in known) and s in list(n.subscriptions):
                n.destroy_subscription(s)
        self._fan_out(subs)
        return dict(self.links)

    def _fan_out(self, subs) -> None:
        """A per-step topic published outside the process (a drive stack in its own process or
        on its own host) with several local subscribers of the same type and QoS: one
        subscription on the host node takes each message once and hands it to every one of them
        by call, depth first like a local publish (P and D^ of a state are delivered before the
        rest of the state's subscribers run), instead of each node taking it from the
        middleware in a wake-up of its own. Raw subscribers (the recorder) keep their own."""
        groups = {}
        for n, s in subs:
            if s not in list(n.subscriptions) or s.raw or s.topic_name in self._local:
                continue                    # (destroyed above: delivered by call from a local publisher)
            q = s.qos_profile
            key = (s.topic_name, s.msg_type, q.history, q.depth, q.reliability, q.durability)
            groups.setdefault(key, []).append((n, s))
        for key, members in groups.items():
            topic, msg_type = key[0], key[1]
            fan = self._fans.get(key)
            if fan is None and len(members) < 2:
                continue                    # one subscriber: its own subscription is the same thing
            if fan is None:
                fan = self._fans[key] = {"callbacks": []}
                cbs = fan["callbacks"]

                def deliver(msg, _cbs=cbs):
                    self.queue.extendleft((cb, msg) for node, cb in reversed(_cbs)
                                          if getattr(node, "configured", True))
                    self.drain()
                fan["subscription"] = self._host.create_subscription(msg_type, topic, deliver,
                                                                     members[0][1].qos_profile)
            for n, s in members:
                if not any(k[0] is n and k[1] == s.callback for k in fan["callbacks"]):
                    fan["callbacks"].append((n, s.callback))
                n.destroy_subscription(s)
            self.links[topic] = sum(len(f["callbacks"]) for k, f in self._fans.items() if k[0] == topic)

    def _wrap(self, pub, callbacks, recorders=()) -> None:
        dds_publish = pub.publish
        later = tuple(_serialised(cb) for cb in recorders)

        outside = [0, 0]                    # [publishes until the next look, subscribers outside]

        def publish(msg, _dds=dds_publish, _cbs=callbacks, _count=pub.get_subscription_count, _later=later):
            # subscribers outside this process (tools, a recorder elsewhere): asked of the
            # middleware every REFRESH publishes (~3 us a call), so one that joins mid-run gets
            # the topic within REFRESH messages
            if outside[0] <= 0:
                outside[0], outside[1] = REFRESH, _count()
            outside[0] -= 1
            send = _dds if outside[1] else None
            if send is not None or _later:
                if not _cbs and self._owner != threading.get_ident():
                    if send is not None:    # not within a chain: at once
                        send(msg)
                    for out in _later:
                        out(msg)
                else:                       # after the chain: off the state-to-command path, the
                    if send is not None:    # middleware's sends (a command to drives apart) first
                        self.outbox_sends.append((send, msg))
                    self.outbox.extend((out, msg) for out in _later)
            if _cbs:
                # depth first: what a callback publishes is delivered before the rest of the message
                # that triggered it, so the controller sees the P and D^ of a state before the state
                self.queue.extendleft((cb, msg) for node, cb in reversed(_cbs)
                                      if getattr(node, "configured", True))
                self.drain()

        pub.publish = publish
        pub._umm_wired = True

    def drain(self) -> None:
        """Run queued deliveries, then the chain's publishes to the middleware; re-entrant calls
        (a callback that publishes) return at once and the outer loop picks their deliveries up."""
        while self.queue or self.outbox_sends or self.outbox:
            if not self._lock.acquire(blocking=False):
                return                      # another drain (this thread's outer loop, or the other thread) runs
            self._owner = threading.get_ident()
            n = 0
            try:
                while self.queue and n < self.max_chain:
                    cb, msg = self.queue.popleft()
                    cb(msg)
                    n += 1
                while self.outbox_sends:
                    dds, msg = self.outbox_sends.popleft()
                    dds(msg)
                while self.outbox and not self.outbox_sends:
                    out, msg = self.outbox.popleft()
                    out(msg)
            finally:
                self.delivered += n
                self._owner = None
                self._lock.release()
            if self.queue and n >= self.max_chain:
                self._resume.reset()        # let the executor run timers, then continue
                return

    def _on_resume(self) -> None:
        self._resume.cancel()
        self.drain()


def _serialised(callback):
    """A raw subscription's callback (CDR bytes) fed with a message object (the fast encoders of
    umm_bringup.cdr for the per-step types, ~4 us a message against ~10 us through rclpy)."""
    from .cdr import serialize

    return lambda msg: callback(serialize(msg))


def write_parameters(specs, path: str) -> str:
    """One ROS 2 parameter file holding every node's section (its own file plus the run's
    overrides), for a composed process: ``{node: {ros__parameters: {...}}}``."""
    import yaml

    from umm_common.config import ros_parameters

    data = {}
    for spec in specs:
        values = dict(ros_parameters(spec.params_file, spec.name).data)
        values.update(spec.overrides)
        data[spec.name] = {"ros__parameters": values}
    with open(path, "w", encoding="utf-8") as f:
        yaml.safe_dump(data, f, sort_keys=False)
    return path


def main(args=None) -> int:
    """``composed_nodes --nodes idp_node,observer_node,... --ros-args --params-file FILE ...``:
    the listed nodes of the registry, each its own rclpy Node, in this one process and one
    executor, the per-step topics between them delivered intra-process (``--no-intra-process``:
    through the middleware). Each node reads its own section of the parameter file (one file
    holds them all, as a component container's launch file passes them). Managed nodes with
    ``autostart: false`` are configured here, before the wiring, and left inactive for the
    launcher to activate. Exit code: the
    simulator's, when it is one of the nodes; 2 for a bad parameter, nothing started."""
    import sys

    from umm_common.runtime import EXIT_CONFIG, run_nodes

    from .registry import NODES, node_class

    argv = list(sys.argv if args is None else args)
    ours, ros = argv[1:], []
    if "--ros-args" in ours:
        k = ours.index("--ros-args")
        ours, ros = ours[:k], ours[k:]
    intra = "--no-intra-process" not in ours
    names = []
    if "--nodes" in ours and ours.index("--nodes") + 1 < len(ours):
        names = [n for n in ours[ours.index("--nodes") + 1].split(",") if n]
    unknown = [n for n in names if n not in NODES]
    if not names or unknown:
        print(f"[ERROR] composed_nodes: --nodes must list nodes of {', '.join(NODES)}"
              + (f" (unknown: {', '.join(unknown)})" if unknown else ""), file=sys.stderr, flush=True)
        return EXIT_CONFIG

    def wire(nodes):
        # managed nodes started with autostart false (the launcher's way): the container
        # configures them (their entities must exist to be wired); the launcher activates them
        for node in nodes:
            if getattr(node, "configured", True) is False:
                node.trigger_configure()
                if node.config_error is not None:
                    raise node.config_error
        if intra:
            IntraProcess(nodes, host=nodes[-1]).wire()

    return run_nodes([node_class(n) for n in names], [argv[0]] + ros, after_build=wire)


if __name__ == "__main__":
    raise SystemExit(main())
