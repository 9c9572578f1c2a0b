"""reference_node in-process: the whole reference once, transient local, late joiners get it."""
import time

import numpy as np
import pytest

import rclpy  # noqa: E402
from nav_msgs.msg import Path  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from umm_common import messages  # noqa: E402
from umm_dynamics.trajectory import JointReference
from umm_common.config import ConfigError  # noqa: E402
from umm_controller.reference_node import ReferenceNode, validate_parameters  # noqa: E402
from umm_common.topics import latched_qos  # noqa: E402


def test_reference_published_once_for_late_subscribers():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=33)
    try:
        node = ReferenceNode(context=ctx, parameter_overrides=[
            Parameter("scenario", value="config/scenarios/paper_circle.yaml")])
        helper = rclpy.create_node("reference_test_helper", context=ctx)
        got, paths = [], []
        helper.create_subscription(JointTrajectory, "/reference_trajectory", got.append, latched_qos())
        helper.create_subscription(Path, "/reference_path", paths.append, latched_qos())
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(helper)
        end = time.monotonic() + 10
        while time.monotonic() < end and not (got and paths):
            ex.spin_once(timeout_sec=0.05)
        assert len(got) == 1 and len(paths) == 1
        ref = JointReference(node.arm.joint_names, *messages.trajectory_to_arrays(got[0], node.arm.joint_names))
        assert len(ref.t) == 4201 and ref.t[1] == pytest.approx(0.001)
        p = node.arm.tool_position(ref.q[1000])
        np.testing.assert_allclose(p, [0.3 * np.sin(1.5) + 0.4, 0.3 * np.cos(1.5) + 0.4, 0.01], atol=1e-9)
        assert len(paths[0].poses) == 421
    finally:
        rclpy.shutdown(context=ctx)


def test_start_time_stamps_the_reference_absolutely():
    """start_time > 0: header.stamp is that time and every point's t is it plus its
    time_from_start (the JointTrajectory convention the consumers read)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=34)
    try:
        node = ReferenceNode(context=ctx, parameter_overrides=[
            Parameter("scenario", value="config/scenarios/paper_circle.yaml"),
            Parameter("start_time", value=1.8e9 + 0.25)])
        helper = rclpy.create_node("reference_test_helper", context=ctx)
        got = []
        helper.create_subscription(JointTrajectory, "/reference_trajectory", got.append, latched_qos())
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        ex.add_node(helper)
        end = time.monotonic() + 10
        while time.monotonic() < end and not got:
            ex.spin_once(timeout_sec=0.05)
        assert messages.stamp_to_ns(got[0].header.stamp) == 1_800_000_000_250_000_000
        t, *_ = messages.trajectory_to_arrays(got[0], node.arm.joint_names)
        assert t[0] == pytest.approx(1.8e9 + 0.25, abs=1e-6) and t[1000] - t[0] == pytest.approx(1.0, abs=1e-6)
    finally:
        rclpy.shutdown(context=ctx)


def test_bad_scenario_is_a_config_error(tmp_path):
    f = tmp_path / "s.yaml"
    src = open("config/scenarios/paper_sine.yaml").read().replace("speed: 0.6", "speed: -0.6")
    f.write_text(src)
    with pytest.raises(ConfigError, match=r"s\.yaml: path\.speed"):
        validate_parameters({"scenario": str(f)})
