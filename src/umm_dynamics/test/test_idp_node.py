"""idp_node in-process: one /idp/torques per /joint_states, same stamp; bad messages dropped."""
import os
import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from umm_dynamics import load_arm
from umm_common import messages
from umm_common.config import ConfigError
from umm_dynamics.idp_node import IdpNode, validate_parameters
from umm_common.topics import latched_qos
from umm_dynamics.trajectory import JointReference

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
URDF = os.path.join(ROOT, "config", "paper_arm.urdf")
HYDRO = os.path.join(ROOT, "config", "paper_arm_hydro.yaml")


@pytest.fixture()
def ctx():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=51)
    yield context
    rclpy.try_shutdown(context=context)


def spin_until(executor, cond, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not cond():
        executor.spin_once(timeout_sec=0.02)
    return cond()


def test_idp_node_answers_each_state_and_drops_bad_ones(ctx):
    arm = load_arm(URDF, HYDRO)
    node = IdpNode(context=ctx, parameter_overrides=[Parameter("arm_urdf", value=URDF),
                                                     Parameter("arm_hydro", value=HYDRO)])
    peer = rclpy.create_node("peer", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(peer)
    got = []
    peer.create_subscription(JointState, "/idp/torques", got.append, 10)
    ref_pub = peer.create_publisher(JointTrajectory, "/reference_trajectory", latched_qos())
    state_pub = peer.create_publisher(JointState, "/joint_states", 10)
    t = np.linspace(0.0, 1.0, 1001)
    ref = JointReference(arm.joint_names, t, np.outer(t, [0.1, 0.2, 0.3]), np.tile([0.1, 0.2, 0.3], (1001, 1)),
                         np.outer(np.sin(t), [1.0, -2.0, 0.5]))
    ref_pub.publish(messages.reference_to_msg(ref))
    assert spin_until(ex, lambda: node.reference.ready and state_pub.get_subscription_count() > 0)
    q, qd = np.array([0.1, -0.3, 0.6]), np.array([0.5, 0.2, -0.4])
    stamps = [250_000_000, 500_000_000, 750_000_000]
    for s in stamps:
        state_pub.publish(messages.arrays_to_joint_state(s, arm.joint_names, q, qd, np.zeros(3)))
    bad = messages.arrays_to_joint_state(1, arm.joint_names, q[:2], qd, np.zeros(3))
    state_pub.publish(bad)
    swapped = messages.arrays_to_joint_state(900_000_000, arm.joint_names[::-1], q[::-1], qd[::-1], np.zeros(3))
    state_pub.publish(swapped)
    assert spin_until(ex, lambda: len(got) == 4 and node.dropped == 1)
    for msg, s in zip(got, stamps + [900_000_000]):
        assert messages.stamp_to_ns(msg.header.stamp) == s
        _, _, qdd = ref.sample((s - stamps[0]) * 1e-9)   # stamped 0: t = 0 at the first state
        np.testing.assert_allclose(msg.effort, arm.inverse_dynamics(q, qd, qdd), atol=1e-12)
    assert list(got[0].name) == arm.joint_names
    node.destroy_node()
    peer.destroy_node()


def test_validate_parameters_names_the_field(tmp_path):
    with pytest.raises(ConfigError, match=r"idp_node parameters: evaluation: must be one of"):
        validate_parameters({"evaluation": "guess"})
    with pytest.raises(ConfigError, match=r"unknown key"):
        validate_parameters({"arm_urfd": "x"})


def test_bad_parameter_files_exit_2_with_file_and_field(tmp_path, capsys):
    """Started as a process would be (main with a ROS command line): nothing starts."""
    from umm_dynamics.idp_node import main
    missing = tmp_path / "nope.yaml"
    assert main(["idp_node", "--ros-args", "--params-file", str(missing)]) == 2
    assert f"{missing}: file not found" in capsys.readouterr().err
    typo = tmp_path / "typo.yaml"
    typo.write_text("idp_node:\n  ros__parameters:\n    evaluatoin: measured\n")
    assert main(["idp_node", "--ros-args", "--params-file", str(typo)]) == 2
    assert f"{typo}: idp_node.ros__parameters.evaluatoin: unknown key" in capsys.readouterr().err


@pytest.mark.parametrize("timing", ["lockstep", "realtime"])
def test_activation_freezes_the_startup_heap_in_real_time_only(ctx, timing):
    """A managed node whose loop has deadlines freezes the heap it built at activation (a full
    collection of a node's heap takes tens of ms: docs/design.md); a lockstep one leaves the
    collector alone."""
    import gc
    gc.unfreeze()
    try:
        node = IdpNode(context=ctx, parameter_overrides=[Parameter("arm_urdf", value=URDF),
                                                         Parameter("arm_hydro", value=HYDRO),
                                                         Parameter("timing", value=timing)])
        assert node.active
        assert (gc.get_freeze_count() > 0) == (timing == "realtime")
        node.destroy_node()
    finally:
        gc.unfreeze()
