"""reference_node: the scenario's tool path turned into the joint reference, published once.

``reference_trajectory`` (JointTrajectory, transient local, depth 1): q*, q*', q*'' every control
period from t = 0 to the scenario's duration; header.stamp = ``start_time`` (default 0, i.e.
relative: t = 0 is the first state of the run, sim time 0 in lockstep, the first state's
wall-clock stamp in real time; a time > 0 starts the path at that ROS time, the
JointTrajectory convention t = header.stamp + time_from_start: for drives that publish from
boot, where "the first state" is not the start of anything).
/reference_path (nav_msgs/Path, transient local): the tool path p*(t) every
``path_decimation`` points, for plots. Invalid scenario or unreachable path: ConfigError at start.
"""
from __future__ import annotations

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from umm_common import messages, topics
from umm_common.config import ConfigError
from umm_common.parameters import Param, ParameterTable
from umm_common.runtime import declare_parameters, run_node
from umm_dynamics.model import load_arm
from umm_scenario.scenario import load_scenario

from .ik import IKError, joint_reference
from .paths import tool_path

PARAMETERS = ParameterTable(
    "reference_node",
    Param("scenario", "the scenario whose tool path is followed", "config/scenarios/paper_sine.yaml", kind="path"),
    Param("path_decimation", "reference_path keeps every n-th point", 10, min=1),
    Param("frame_id", "frame of reference_path", "base_link"),
    Param("start_time", "s of ROS time the path starts at (0: at the first state of the run)", 0.0, min=0.0),
)


def validate_parameters(s) -> dict:
    """reference_node's parameters and the scenario's path section; ConfigError if bad."""
    p = PARAMETERS.validate(s)
    sc = load_scenario(p["scenario"])
    tool_path(sc.path, sc.file)
    return p


def build_reference(scenario_file: str):
    """(scenario, arm, tool path, JointReference) of a scenario; IK failures as ConfigError."""
    sc = load_scenario(scenario_file)
    arm = load_arm(sc.arm_urdf, sc.arm_hydro)
    path = tool_path(sc.path, sc.file)
    try:
        ref = joint_reference(arm, path, sc.duration, sc.control_period, seed=sc.initial_q)
    except IKError as exc:
        raise ConfigError(sc.file, "path", str(exc)) from None
    return sc, arm, path, ref



class ReferenceNode(Node):
    def __init__(self, **kwargs):
        super().__init__("reference_node", **kwargs)
        self.params = declare_parameters(self, PARAMETERS, validate_parameters)
        self.scenario, self.arm, self.path, self.reference = build_reference(self.params["scenario"])
        self.exit_code = None
        self.traj_pub = self.create_publisher(JointTrajectory, topics.REFERENCE_TRAJECTORY, topics.latched_qos())
        self.path_pub = self.create_publisher(Path, topics.REFERENCE_PATH, topics.latched_qos())
        self.start_ns = messages.epoch_seconds_to_ns(self.params["start_time"])
        self.traj_pub.publish(messages.reference_to_msg(self.reference, self.start_ns))
        self.path_pub.publish(self.path_msg())
        self.get_logger().info(f"{self.scenario.name}: {len(self.reference.t)} reference points published")

    def path_msg(self) -> Path:
        msg = Path()
        msg.header.frame_id = self.params["frame_id"]
        msg.header.stamp = messages.ns_to_stamp(self.start_ns)      # 0: relative, as the trajectory
        t = self.reference.t[::self.params["path_decimation"]]
        for tk, p in zip(t, self.path.positions(t)):
            ps = PoseStamped()
            ps.header.frame_id = self.params["frame_id"]
            ps.header.stamp = messages.ns_to_stamp(self.start_ns + messages.seconds_to_ns(float(tk)))
            ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = (float(v) for v in p)
            ps.pose.orientation.w = 1.0
            msg.poses.append(ps)
        return msg


def main(args=None) -> int:
    return run_node(ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
