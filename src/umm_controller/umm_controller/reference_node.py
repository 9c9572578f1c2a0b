"""reference_node: the scenario's tool path turned into the joint reference, published once.

/reference_trajectory (JointTrajectory, transient local, depth 1): q*, q*', q*'' every control
period from t = 0 to the scenario's duration (header.stamp = 0: t = time_from_start, sim time).
/reference_path (nav_msgs/Path, transient local): the tool path p*(t) every
``path_decimation`` points, for plots. Invalid scenario or unreachable path: ConfigError at start.
"""
from __future__ import annotations

from dataclasses import dataclass

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from trajectory_msgs.msg import JointTrajectory

from umm_dynamics import ros_io
from umm_dynamics.config import ConfigError, as_section
from umm_dynamics.model import load_arm
from umm_dynamics.node_runtime import latched_qos, read_parameters, run_node
from umm_dynamics.scenario import load_scenario

from .ik import IKError, joint_reference
from .paths import tool_path

DEFAULTS = {"scenario": "config/scenarios/paper_sine.yaml", "path_decimation": 10, "frame_id": "base_link"}


@dataclass(frozen=True)
class ReferenceParams:
    scenario: str
    path_decimation: int
    frame_id: str


def validate_parameters(s) -> ReferenceParams:
    """Check reference_node's parameters and the scenario's path section; ConfigError if bad."""
    s = as_section(s, "reference_node parameters")
    p = ReferenceParams(scenario=s.file_path("scenario", DEFAULTS["scenario"]),
                        path_decimation=s.int("path_decimation", DEFAULTS["path_decimation"], min=1),
                        frame_id=s.str("frame_id", DEFAULTS["frame_id"]))
    s.raw("use_sim_time", False)
    s.done()
    sc = load_scenario(p.scenario)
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
        self.params = validate_parameters(read_parameters(self, DEFAULTS))
        self.scenario, self.arm, self.path, self.reference = build_reference(self.params.scenario)
        self.exit_code = None
        self.traj_pub = self.create_publisher(JointTrajectory, "/reference_trajectory", latched_qos())
        self.path_pub = self.create_publisher(Path, "/reference_path", latched_qos())
        self.traj_pub.publish(ros_io.reference_to_msg(self.reference, 0))
        self.path_pub.publish(self.path_msg())
        self.get_logger().info(f"{self.scenario.name}: {len(self.reference.t)} reference points published")

    def path_msg(self) -> Path:
        msg = Path()
        msg.header.frame_id = self.params.frame_id
        t = self.reference.t[::self.params.path_decimation]
        for tk, p in zip(t, self.path.positions(t)):
            ps = PoseStamped()
            ps.header.frame_id = self.params.frame_id
            ps.header.stamp = ros_io.ns_to_stamp(ros_io.seconds_to_ns(float(tk)))
            ps.pose.position.x, ps.pose.position.y, ps.pose.position.z = (float(v) for v in p)
            ps.pose.orientation.w = 1.0
            msg.poses.append(ps)
        return msg


def main(args=None) -> int:
    return run_node(ReferenceNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
