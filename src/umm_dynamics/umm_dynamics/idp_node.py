"""idp_node: the paper's step 1 as a ROS node. Every ``joint_states`` message in gives one
``idp/torques`` message out (same stamp) whose effort is P = inverse_dynamics(q, qd, qdd*(t))
per joint, output-shaft N m (paper eq. 3).

evaluation = measured (default): q, qd measured, qdd desired from ``reference_trajectory`` at
the state's stamp. evaluation = desired: q*, qd*, qdd* all from the reference (the classic
computed-torque feed-forward; no measurement noise enters P). Before a reference arrives, P
is evaluated with qdd = 0 and the node reports WARN. A reference stamped 0 starts at the first
state of the run (the JointTrajectory convention "start now"): sim time 0 in lockstep, the
wall-clock stamp of the first state in real time.
"""
from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from umm_common import diagnostics, messages, topics
from umm_common.lifecycle import ManagedNode
from umm_common.parameters import Param, ParameterTable
from umm_common.runtime import declare_parameters, run_node, warn_throttled
from umm_common.stamps import StampPolicy

from .idp import EVALUATIONS, InverseDynamicsCalculator
from .model import load_arm
from . import trajectory
from .trajectory import JointReference
PARAMETERS = ParameterTable(
    "idp_node",
    Param("arm_urdf", "the arm's URDF", "config/paper_arm.urdf", kind="path"),
    Param("arm_hydro", "the arm's hydrodynamics YAML (docs/arm_format.md)", "config/paper_arm_hydro.yaml",
          kind="path"),
    Param("evaluation", "measured: P(q, qd, qdd*(t)); desired: P(q*, qd*, qdd*(t))", "measured",
          choices=EVALUATIONS),
    Param("timing", "lockstep: answer every state; realtime: the freshest state only (keep last 1)", "lockstep",
          choices=("lockstep", "realtime")),
    Param("diagnostics_period", "s of wall time between /diagnostics reports", 1.0, min=0.0, above=True),
)


def validate_parameters(s) -> dict:
    """idp_node's parameters (a Section of the ros__parameters, or a dict), validated."""
    return PARAMETERS.validate(s)


class IdpNode(ManagedNode):
    """Hydrodynamic inverse dynamics calculator (the paper's BPC block of Fig. 2), a managed
    node (umm_common.lifecycle): configure loads the arm; only an active node answers states."""

    def __init__(self, **kwargs):
        super().__init__("idp_node", **kwargs)

    def configure(self) -> None:
        self.params = p = declare_parameters(self, PARAMETERS)
        self.arm = load_arm(p["arm_urdf"], p["arm_hydro"])
        self.joint_names = list(self.arm.joint_names)
        self.core = InverseDynamicsCalculator(self.arm, p["evaluation"])   # the per-state maths (umm_dynamics.idp)
        self.reference = self.core.reference
        self.stamps = StampPolicy()
        self.dropped = 0
        self.nonfinite = 0
        self.published = 0
        self.inactive_dropped = 0
        self._zero = np.zeros(self.arm.n)
        self.arm.inverse_dynamics(self._zero, self._zero, self._zero)   # load the compiled kernels now,
        trajectory.warm_up(self.arm.n)  # not in the first callback (that would delay the first state)
        self.pub = self.create_publisher(JointState, topics.IDP_TORQUES, topics.state_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(JointTrajectory, topics.REFERENCE_TRAJECTORY, self._on_reference,
                                 topics.latched_qos())
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_state,
                                 topics.freshest_qos() if p["timing"] == "realtime" else topics.state_qos())
        self.create_timer(p["diagnostics_period"], self._report)

    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            self.reference.set(JointReference(self.joint_names, *messages.trajectory_to_arrays(msg, self.joint_names)),
                               relative=messages.stamp_to_ns(msg.header.stamp) == 0)
        except messages.BadMessage as exc:
            self.dropped += 1
            self.get_logger().warn(f"{topics.REFERENCE_TRAJECTORY} rejected: {exc}")

    def compute(self, stamp_ns: int, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """P for the state (q, qd) at ``stamp_ns`` under the configured evaluation."""
        return self.core.compute(stamp_ns, q, qd)

    def _on_state(self, msg: JointState) -> None:
        if not self.active:
            self.inactive_dropped += 1
            return
        try:
            stamp, a = messages.joint_state_to_arrays(msg, self.joint_names, ("position", "velocity"))
            verdict = self.stamps.check(stamp)
        except messages.BadMessage as exc:
            self.dropped += 1
            warn_throttled(self, "dropped", f"{topics.JOINT_STATES} dropped ({self.dropped} so far): {exc}")
            return
        if verdict == StampPolicy.NEW_RUN:
            self.reference.new_run()
        self.reference.anchor(stamp)
        P = self.compute(stamp, a["position"], a["velocity"])
        if not np.isfinite(P).all():      # finite but absurd state (|q'| ~ 1e150): P overflows
            self.nonfinite += 1
            warn_throttled(self, "nonfinite", f"P not finite for the state at {stamp * 1e-9:.3f} s: not published "
                                   f"({self.nonfinite} so far)")
            return
        self.pub.publish(messages.arrays_to_joint_state(stamp, self.joint_names, effort=P))
        self.published += 1

    def _report(self) -> None:
        if not self.reference.ready:
            level, text = diagnostics.WARN, f"no {topics.REFERENCE_TRAJECTORY} yet: P evaluated with qdd = 0"
        elif self.dropped or self.nonfinite:
            level, text = diagnostics.WARN, f"{self.dropped} bad messages dropped, {self.nonfinite} non-finite P"
        else:
            level, text = diagnostics.OK, "ok"
        st = diagnostics.diagnostic_status(diagnostics.status_prefix(self), "inverse dynamics", level, text,
                                           "umm_dynamics",
                                           {"published": self.published, "dropped": self.dropped,
                                            "nonfinite": self.nonfinite,
                                            "evaluation": self.params["evaluation"], **self.stamps.counters()})
        self.diag_pub.publish(diagnostics.diagnostic_array(self.get_clock().now().nanoseconds, [st]))


def main(args=None) -> int:
    return run_node(IdpNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
