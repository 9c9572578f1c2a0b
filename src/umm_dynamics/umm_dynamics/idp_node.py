"""idp_node: the paper's step 1 as a ROS node. Every /joint_states message in gives one
/idp/torques message out (same stamp) whose effort is P = inverse_dynamics(q, qd, qdd*(t))
per joint, output-shaft N m (paper eq. 3).

evaluation = measured (default): q, qd measured, qdd desired from /reference_trajectory at
the state's stamp. evaluation = desired: q*, qd*, qdd* all from the reference (the classic
computed-torque feed-forward; no measurement noise enters P). Before a reference arrives, P
is evaluated with qdd = 0 and the node reports WARN.
"""
from __future__ import annotations

from dataclasses import dataclass

from rclpy.node import Node
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory
from diagnostic_msgs.msg import DiagnosticArray

import numpy as np

from . import ros_io
from .config import Section, as_section
from .model import load_arm
from .node_runtime import latched_qos, read_parameters, run_node, state_qos

EVALUATIONS = ("measured", "desired")
DEFAULTS = {
    "arm_urdf": "config/paper_arm.urdf",
    "arm_hydro": "config/paper_arm_hydro.yaml",
    "evaluation": "measured",
    "diagnostics_period": 1.0,
}


@dataclass(frozen=True)
class IdpParams:
    arm_urdf: str
    arm_hydro: str
    evaluation: str
    diagnostics_period: float


def validate_parameters(s: Section) -> IdpParams:
    """Check idp_node's parameters (a Section of the ros__parameters); ConfigError if bad."""
    s = as_section(s, "idp_node parameters")
    p = IdpParams(arm_urdf=s.file_path("arm_urdf", DEFAULTS["arm_urdf"]),
                  arm_hydro=s.file_path("arm_hydro", DEFAULTS["arm_hydro"]),
                  evaluation=s.str("evaluation", "measured", choices=EVALUATIONS),
                  diagnostics_period=s.float("diagnostics_period", 1.0, min=0.0, strict=True))
    s.raw("use_sim_time", False)
    s.done()
    return p



class IdpNode(Node):
    """Hydrodynamic inverse dynamics calculator (the paper's BPC block of Fig. 2)."""

    def __init__(self, **kwargs):
        super().__init__("idp_node", **kwargs)
        self.params = validate_parameters(read_parameters(self, DEFAULTS))
        self.arm = load_arm(self.params.arm_urdf, self.params.arm_hydro)
        self.joint_names = self.arm.joint_names
        self.reference = None
        self.dropped = 0
        self.published = 0
        self.exit_code = None
        self._zero = np.zeros(self.arm.n)
        self.arm.inverse_dynamics(self._zero, self._zero, self._zero)   # load the compiled kernel now,
        # not in the first callback (that would delay the first state past the others' timeouts)
        self.pub = self.create_publisher(JointState, "/idp/torques", state_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointTrajectory, "/reference_trajectory", self._on_reference, latched_qos())
        self.create_subscription(JointState, "/joint_states", self._on_state, state_qos())
        self.create_timer(self.params.diagnostics_period, self._report)

    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            self.reference = ros_io.msg_to_reference(msg, self.joint_names)
        except ros_io.BadMessage as exc:
            self.dropped += 1
            self.get_logger().warn(f"/reference_trajectory rejected: {exc}")

    def compute(self, stamp_ns: int, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """P for the state (q, qd) at ``stamp_ns`` under the configured evaluation."""
        if self.reference is None:
            return self.arm.inverse_dynamics(q, qd, self._zero)
        qs, qds, qdds = self.reference.sample(stamp_ns * 1e-9)
        if self.params.evaluation == "desired":
            return self.arm.inverse_dynamics(qs, qds, qdds)
        return self.arm.inverse_dynamics(q, qd, qdds)

    def _on_state(self, msg: JointState) -> None:
        try:
            stamp, a = ros_io.joint_state_to_arrays(msg, self.joint_names, ("position", "velocity"))
        except ros_io.BadMessage as exc:
            self.dropped += 1
            self.get_logger().warn(f"/joint_states dropped ({self.dropped} so far): {exc}",
                                   throttle_duration_sec=1.0)
            return
        P = self.compute(stamp, a["position"], a["velocity"])
        self.pub.publish(ros_io.arrays_to_joint_state(stamp, self.joint_names, effort=P))
        self.published += 1

    def _report(self) -> None:
        if self.reference is None:
            level, text = ros_io.WARN, "no /reference_trajectory yet: P evaluated with qdd = 0"
        elif self.dropped:
            level, text = ros_io.WARN, f"{self.dropped} bad messages dropped"
        else:
            level, text = ros_io.OK, "ok"
        st = ros_io.diagnostic_status(self.get_name(), "inverse dynamics", level, text, "umm_dynamics",
                                      {"published": self.published, "dropped": self.dropped,
                                       "evaluation": self.params.evaluation})
        self.diag_pub.publish(ros_io.diagnostic_array(self.get_clock().now().nanoseconds, [st]))


def main(args=None) -> int:
    return run_node(IdpNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
