"""A message fuzzer per node, in-process (issue 12): random and adversarial messages on every
topic a node subscribes (stamps in the past, in the future, duplicated, out of order, zero;
wrong sizes and names; non-finite and absurd values; bursts), interleaved with valid ones.
Asserted for each node: it stays alive (an exception in a callback would come out of the
spin), it counts what it drops, it never publishes a non-finite value, and after the storm
the first valid message gets its normal answer. Seeded, bounded counts."""
import math
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from umm_common import messages
from umm_common.topics import latched_qos
from umm_dynamics.trajectory import JointReference

NAMES = ["joint1", "joint2", "joint3"]
MS = 1_000_000
STORM = 300


def spin_for(ex, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.005)


def spin_until(ex, cond, limit=5.0):
    end = time.monotonic() + limit
    while time.monotonic() < end and not cond():
        ex.spin_once(timeout_sec=0.01)
    return cond()


def bad_joint_state(rng, last_stamp):
    """One adversarial JointState (and a label saying what it is)."""
    kind = rng.choice(["past", "future", "duplicate", "zero", "names", "size", "nan", "inf", "huge", "empty",
                       "denormal", "shuffled", "valid_jump"])
    stamp = last_stamp + MS
    q, qd, eff = rng.normal(0, 1, 3), rng.normal(0, 5, 3), rng.normal(0, 1, 3)
    names = list(NAMES)
    if kind == "past":
        stamp = max(0, last_stamp - int(rng.integers(1, 500)) * MS)
    elif kind == "future":
        stamp = last_stamp + int(1e9) * 1_000_000_000
    elif kind == "duplicate":
        stamp = last_stamp
    elif kind == "zero":
        stamp = 0
    elif kind == "names":
        names = ["joint1", "jointX", "joint3"] if rng.random() < 0.5 else ["joint1", "joint1", "joint3"]
    elif kind == "size":
        q = q[:2]
    elif kind == "nan":
        qd[int(rng.integers(3))] = math.nan
    elif kind == "inf":
        eff[int(rng.integers(3))] = -math.inf
    elif kind == "huge":
        qd = np.full(3, 1e300)
    elif kind == "empty":
        return kind, messages.arrays_to_joint_state(stamp, names)
    elif kind == "denormal":
        qd = np.full(3, 5e-324)
    elif kind == "shuffled":
        names, q, qd, eff = names[::-1], q[::-1], qd[::-1], eff[::-1]
    elif kind == "valid_jump":
        stamp = last_stamp + int(rng.integers(2, 50)) * MS
    return kind, messages.arrays_to_joint_state(stamp, names, q, qd, eff)


class Rig:
    def __init__(self, ctx, node, outputs):
        self.node = node
        self.helper = rclpy.create_node("fuzzer", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(node)
        self.ex.add_node(self.helper)
        self.got = {t: [] for t in outputs}
        for topic, typ in outputs.items():
            self.helper.create_subscription(typ, topic, self.got[topic].append, 1000)
        self.pubs = {}

    def pub(self, topic, typ, qos=1000):
        if topic not in self.pubs:
            self.pubs[topic] = self.helper.create_publisher(typ, topic, qos)
        return self.pubs[topic]

    def values(self, topic):
        out = []
        for m in self.got[topic]:
            for f in ("position", "velocity", "effort", "data"):
                out.extend(getattr(m, f, []) or [])
        return np.array(out, dtype=float)


@pytest.fixture
def ctx():
    c = rclpy.Context()
    rclpy.init(context=c, domain_id=65)
    yield c
    rclpy.try_shutdown(context=c)


def reference():
    t = np.linspace(0.0, 2.0, 201)
    q = np.outer(np.sin(t), [0.1, 0.2, 0.3])
    return JointReference(NAMES, t, q, np.zeros_like(q), np.zeros_like(q))


def storm(rig, rng, topics):
    """STORM messages spread over ``topics`` (JointState topics), valid ones among them, bursts."""
    last = 10 * MS
    for k in range(STORM):
        topic = topics[int(rng.integers(len(topics)))]
        if rng.random() < 0.3:
            last += MS
            msg = messages.arrays_to_joint_state(last, NAMES, rng.normal(0, 1, 3), rng.normal(0, 5, 3),
                                                 rng.normal(0, 1, 3))
        else:
            _kind, msg = bad_joint_state(rng, last)
        rig.pub(topic, JointState).publish(msg)
        if k % 50 == 0:
            spin_for(rig.ex, 0.02)          # bursts of 50 between spins
    spin_for(rig.ex, 0.3)
    return last


def recover(rig, topics, out_topic, stamp, answer_stamped=True):
    """One valid message per input topic at a fresh stamp (``stamp``: newer than anything of the
    storm, valid jumps included, and within the stamp policy's 1 s gap): the node answers it."""
    before = len(rig.got[out_topic])
    for topic in topics:
        rig.pub(topic, JointState).publish(messages.arrays_to_joint_state(stamp, NAMES, np.full(3, 0.1),
                                                                          np.full(3, 0.2), np.full(3, 0.01)))
    assert spin_until(rig.ex, lambda: len(rig.got[out_topic]) > before), f"no answer on {out_topic} after the storm"
    if answer_stamped:
        assert messages.stamp_to_ns(rig.got[out_topic][-1].header.stamp) == stamp


def test_fuzz_idp_node(ctx):
    from umm_dynamics.idp_node import IdpNode
    rig = Rig(ctx, IdpNode(context=ctx), {"/idp/torques": JointState})
    rig.pub("/reference_trajectory", JointTrajectory, latched_qos()).publish(messages.reference_to_msg(reference()))
    rng = np.random.default_rng(1)
    last = storm(rig, rng, ["/joint_states"])
    assert rig.node.dropped > 0
    assert np.all(np.isfinite(rig.values("/idp/torques")))
    recover(rig, ["/joint_states"], "/idp/torques", last + 200 * MS)


@pytest.mark.parametrize("timing", ["lockstep", "realtime"])
def test_fuzz_observer_node(ctx, timing):
    from umm_observer.observer_node import ObserverNode
    node = ObserverNode(context=ctx, parameter_overrides=[Parameter("timing", value=timing),
                                                          Parameter("pairing_timeout", value=0.05)])
    rig = Rig(ctx, node, {"/observer/disturbance": JointState, "/observer/residual": JointState})
    rng = np.random.default_rng(2)
    last = storm(rig, rng, ["/joint_states", "/idp/torques"])
    assert node.dropped > 0
    for t in ("/observer/disturbance", "/observer/residual"):
        assert np.all(np.isfinite(rig.values(t))), t
    recover(rig, ["/idp/torques", "/joint_states"], "/observer/disturbance", last + 200 * MS)


@pytest.mark.parametrize("timing", ["lockstep", "realtime"])
def test_fuzz_controller_node(ctx, timing):
    from umm_controller.controller_node import ControllerNode
    node = ControllerNode(context=ctx, parameter_overrides=[Parameter("timing", value=timing),
                                                            Parameter("input_timeout", value=0.05)])
    rig = Rig(ctx, node, {"/drive_commands": Float64MultiArray})
    rig.pub("/reference_trajectory", JointTrajectory, latched_qos()).publish(messages.reference_to_msg(reference()))
    rng = np.random.default_rng(3)
    last = storm(rig, rng, ["/joint_states", "/idp/torques", "/observer/disturbance"])
    assert node.dropped > 0
    assert np.all(np.isfinite(rig.values("/drive_commands")))
    recover(rig, ["/idp/torques", "/observer/disturbance", "/joint_states"], "/drive_commands", last + 200 * MS,
            answer_stamped=False)


def test_fuzz_sim_node(ctx, tmp_path):
    import os

    import yaml
    from umm_sim.sim_node import SimNode
    root = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
    with open(os.path.join(root, "config/scenarios/paper_circle.yaml")) as f:
        data = yaml.safe_load(f)
    data.update(duration=0.5, events=[])
    data["plant"]["initial_q"] = [0.3, 0.5, -0.8]
    for k in ("urdf", "hydro"):
        data["arm"][k] = os.path.join(root, data["arm"][k])
    data["drives"] = os.path.join(root, data["drives"])
    sc = tmp_path / "fuzz.yaml"
    sc.write_text(yaml.safe_dump(data))
    node = SimNode(context=ctx, parameter_overrides=[Parameter("scenario", value=str(sc)),
                                                     Parameter("start_delay", value=0.0),
                                                     Parameter("expected_subscribers", value=1)])
    rig = Rig(ctx, node, {"/joint_states": JointState})
    cmd = rig.pub("/drive_commands", Float64MultiArray)
    assert spin_until(rig.ex, lambda: node.started)
    rng = np.random.default_rng(4)
    kinds = []
    for k in range(STORM):
        kind = rng.choice(["valid", "short", "long", "nan", "inf", "huge", "empty"])
        kinds.append(kind)
        u = {"valid": rng.normal(0, 0.5, 3), "short": np.zeros(2), "long": np.zeros(5),
             "nan": np.array([math.nan, 0.0, 0.0]), "inf": np.array([0.0, math.inf, 0.0]),
             "huge": np.full(3, 1e300), "empty": np.zeros(0)}[kind]
        cmd.publish(messages.float_array(u))
        if k % 50 == 0:
            spin_for(rig.ex, 0.02)
    spin_for(rig.ex, 0.3)
    bad = sum(k in ("short", "long", "nan", "inf", "empty") for k in kinds)
    assert node.rejected > 0 and node.rejected <= bad
    assert np.all(np.isfinite(rig.values("/joint_states")))    # |u| clipped to u_max: the plant stays sane
    n = len(rig.got["/joint_states"])
    cmd.publish(messages.float_array(np.zeros(3)))
    assert spin_until(rig.ex, lambda: len(rig.got["/joint_states"]) > n or node.done)
