"""controller_node: TACD + adaptive compensator (paper Fig. 2) as a ROS node.

One /drive_commands per /joint_states, computed from the inputs carrying that state's stamp
(/joint_states, /drive_states, /idp/torques, /observer/disturbance) and the reference
sampled at the stamp. A state waits until every input is in (``wait_for_all_inputs``, the
default: every mode runs the same pipeline, so in a lockstep run idp_node and observer_node
answer every state even in ``pid`` mode and nothing is lost or timing-dependent; false: only
the inputs the mode uses). After ``input_timeout`` s of wall time (or when a newer state
arrives) it is computed with what is there, in the mode those inputs allow
(control.degraded_mode), with WARN on /diagnostics; an input that timed out is then not
waited for again until one of its messages arrives (a dead node costs one timeout, not one
per step).
No reference yet: hold the first measured position (q* = q0, q*' = 0). A non-finite command is
never published (zeros instead, counted). docs/controller.md.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from umm_dynamics import load_drives, ros_io
from umm_dynamics.config import Section, as_section
from umm_dynamics.model import load_arm
from umm_dynamics.node_runtime import latched_qos, read_parameters, run_node, state_qos
from umm_dynamics.trajectory import JointReference

from .control import MODES, NEEDS, ControllerParams, TACDController, degraded_mode
from .ik import jerk

DEFAULTS = {
    "arm_urdf": "config/paper_arm.urdf",
    "arm_hydro": "config/paper_arm_hydro.yaml",
    "drives": "config/paper_drives.yaml",
    "mode": "acd_observer",
    "kp": 10.0,
    "ki": 0.01,
    "kd": 0.4,
    "i_clamp": 1.0,
    "full_compensator": False,
    "estimate_derivative": False,
    "derivative_tau": 0.002,
    "control_period": 0.001,
    "input_timeout": 1.0,
    "wait_for_all_inputs": True,
    "diagnostics_period": 1.0,
}


@dataclass(frozen=True)
class ControllerNodeParams:
    arm_urdf: str
    arm_hydro: str
    drives: str
    controller: ControllerParams
    control_period: float
    input_timeout: float
    wait_for_all_inputs: bool
    diagnostics_period: float


def validate_parameters(s) -> ControllerNodeParams:
    """Check controller_node's parameters (Section or dict); ConfigError naming the field."""
    s = as_section(s, "controller_node parameters")
    files = {k: s.file_path(k, DEFAULTS[k]) for k in ("arm_urdf", "arm_hydro", "drives")}
    c = ControllerParams(mode=s.str("mode", DEFAULTS["mode"], choices=MODES),
                         kp=s.float("kp", DEFAULTS["kp"], min=0.0), ki=s.float("ki", DEFAULTS["ki"], min=0.0),
                         kd=s.float("kd", DEFAULTS["kd"], min=0.0),
                         i_clamp=s.float("i_clamp", DEFAULTS["i_clamp"], min=0.0),
                         full_compensator=s.bool("full_compensator", DEFAULTS["full_compensator"]),
                         estimate_derivative=s.bool("estimate_derivative", DEFAULTS["estimate_derivative"]),
                         derivative_tau=s.float("derivative_tau", DEFAULTS["derivative_tau"], min=0.0))
    p = ControllerNodeParams(**files, controller=c,
                             control_period=s.float("control_period", DEFAULTS["control_period"], min=0.0, strict=True),
                             input_timeout=s.float("input_timeout", DEFAULTS["input_timeout"], min=0.0, strict=True),
                             wait_for_all_inputs=s.bool("wait_for_all_inputs", DEFAULTS["wait_for_all_inputs"]),
                             diagnostics_period=s.float("diagnostics_period", DEFAULTS["diagnostics_period"],
                                                        min=0.0, strict=True))
    s.raw("use_sim_time", False)
    s.done()
    return p



class ControllerNode(Node):
    """The TACD of every joint plus its adaptive compensator, lockstep on the state's stamp."""

    def __init__(self, **kwargs):
        super().__init__("controller_node", **kwargs)
        self.params = validate_parameters(read_parameters(self, DEFAULTS))
        arm = load_arm(self.params.arm_urdf, self.params.arm_hydro)
        self.joint_names = list(arm.joint_names)
        self.drives = load_drives(self.params.drives, self.joint_names)
        self.core = TACDController(self.drives, self.params.controller)
        self.drives.coulomb(np.zeros(self.drives.n))   # load the compiled eq. 1 helpers before the first state
        self.mode = self.params.controller.mode
        self.exit_code = None
        self.reference = None
        self._jerk = None
        self._hold = None
        self.dropped = 0
        self.published = 0
        self.degraded = 0           # commands computed in a degraded mode
        self.nonfinite = 0
        self.last_mode = self.mode
        self._inputs = {}           # stamp -> {"js": (q, qd), "ds": alpha', "P": .., "D": .., "t0": wall}
        self._last_stamp = None
        self._missing = set()       # inputs that timed out: not waited for until they come back
        self.pub = self.create_publisher(Float64MultiArray, "/drive_commands", state_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointTrajectory, "/reference_trajectory", self._on_reference, latched_qos())
        self.create_subscription(JointState, "/joint_states", self._on_joint_states, state_qos())
        self.create_subscription(JointState, "/drive_states", self._on_drive_states, state_qos())
        self.create_subscription(JointState, "/idp/torques", self._on_torques, state_qos())
        self.create_subscription(JointState, "/observer/disturbance", self._on_disturbance, state_qos())
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(min(0.02, self.params.input_timeout / 2), self._check_timeouts, clock=wall)
        self.create_timer(self.params.diagnostics_period, self._report, clock=wall)

    # ------------------------------------------------------------------ inputs
    def _bucket(self, stamp: int) -> dict:
        b = self._inputs.get(stamp)
        if b is None:
            b = self._inputs[stamp] = {"t0": time.monotonic()}
        return b

    def _parse(self, topic, msg, fields):
        try:
            return ros_io.joint_state_to_arrays(msg, self.joint_names, fields)
        except ros_io.BadMessage as exc:
            self.dropped += 1
            self.get_logger().warn(f"{topic} dropped ({self.dropped} so far): {exc}", throttle_duration_sec=1.0)
            return None, None

    def _stale(self, stamp) -> bool:
        # stamp 0 is never stale: it starts a new run, and its P or D^ may come before its state
        return (self._last_stamp is not None and stamp != 0 and stamp <= self._last_stamp
                and stamp not in self._inputs)

    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            ref = ros_io.msg_to_reference(msg, self.joint_names)
        except ros_io.BadMessage as exc:
            self.dropped += 1
            self.get_logger().warn(f"/reference_trajectory rejected: {exc}")
            return
        self.reference = ref
        j = jerk(ref)
        self._jerk = JointReference(ref.joint_names, ref.t, j, np.zeros_like(j), np.zeros_like(j))

    def _on_joint_states(self, msg: JointState) -> None:
        stamp, a = self._parse("/joint_states", msg, ("position", "velocity"))
        if stamp is None:
            return
        if self._last_stamp is not None and stamp <= self._last_stamp:
            if stamp != 0:   # a stale or repeated state: not a new run
                self.dropped += 1
                self.get_logger().warn(f"/joint_states stamp {stamp * 1e-9:.3f} s is not newer than "
                                       f"{self._last_stamp * 1e-9:.3f} s: dropped", throttle_duration_sec=1.0)
                return
            early = self._inputs.get(0)   # inputs of the new run's state 0 that came first
            self._reset_run()   # stamp 0 again: a new run (simulator restarted)
            if early is not None:
                self._inputs[0] = early
        # a newer state: older states still waiting will not get their inputs in time
        for s in sorted(self._inputs):
            if s < stamp and "js" in self._inputs[s]:
                self._compute(s)
        self._bucket(stamp)["js"] = (a["position"], a["velocity"])
        self._try(stamp)

    def _on_drive_states(self, msg: JointState) -> None:
        stamp, a = self._parse("/drive_states", msg, ("velocity",))
        if stamp is not None:
            self._arrived("ds")      # the source is alive, even if this message is too late
        if stamp is not None and not self._stale(stamp):
            self._bucket(stamp)["ds"] = a["velocity"]
            self._try(stamp)

    def _on_torques(self, msg: JointState) -> None:
        stamp, a = self._parse("/idp/torques", msg, ("effort",))
        if stamp is not None:
            self._arrived("P")
        if stamp is not None and not self._stale(stamp):
            self._bucket(stamp)["P"] = a["effort"]
            self._try(stamp)

    def _on_disturbance(self, msg: JointState) -> None:
        stamp, a = self._parse("/observer/disturbance", msg, ("effort",))
        if stamp is not None:
            self._arrived("D")
        if stamp is not None and not self._stale(stamp):
            self._bucket(stamp)["D"] = a["effort"] / self.drives.ip    # rotor side
            self._try(stamp)

    def _arrived(self, key: str) -> None:
        if key in self._missing:
            self._missing.discard(key)
            self.get_logger().info(f"input {key} is back")

    def _needs(self) -> tuple:
        extra = ("P", "D") if self.params.wait_for_all_inputs else NEEDS[self.mode]
        return tuple(k for k in ("js", "ds") + extra if k not in self._missing)

    def _try(self, stamp: int) -> None:
        b = self._inputs.get(stamp)
        if b is not None and all(k in b for k in self._needs()):
            self._compute(stamp)
        if len(self._inputs) > 200:      # inputs whose state never came
            for s in sorted(self._inputs)[:-200]:
                del self._inputs[s]

    def _check_timeouts(self) -> None:
        now = time.monotonic()
        for s in sorted(self._inputs):
            b = self._inputs[s]
            if "js" in b and now - b["t0"] >= self.params.input_timeout:
                self._missing.update(k for k in self._needs() if k not in b)
                self._compute(s)

    def _reset_run(self) -> None:
        self._inputs.clear()
        self._last_stamp = None
        self._hold = None
        self.core = TACDController(self.drives, self.params.controller)

    # ------------------------------------------------------------------ core
    def _compute(self, stamp: int) -> None:
        b = self._inputs.pop(stamp)
        q, qd = b["js"]
        alpha_dot = b["ds"] if "ds" in b else self.drives.ip * qd
        mode = degraded_mode(self.mode, "P" in b, "D" in b)
        if mode != self.mode or "ds" not in b or any(k in self._missing for k in NEEDS[self.mode]):
            self.degraded += 1
            self.get_logger().warn(f"stamp {stamp * 1e-9:.3f} s: inputs missing "
                                   f"({', '.join(k for k in self._needs() if k not in b)}): mode {mode}",
                                   throttle_duration_sec=1.0)
        t = stamp * 1e-9
        if self.reference is None:
            if self._hold is None:
                self._hold = q.copy()
            qs, qds, qdds, qddds = self._hold, np.zeros_like(q), np.zeros_like(q), np.zeros_like(q)
        else:
            qs, qds, qdds = self.reference.sample(t)
            qddds = self._jerk.sample(t)[0]
        dt = self.params.control_period if self._last_stamp is None else (stamp - self._last_stamp) * 1e-9
        u = self.core.step(dt, q, qd, alpha_dot, qs, qds, qdds, qddds, b.get("P"), b.get("D"), mode=mode)
        if not np.all(np.isfinite(u)):
            self.nonfinite += 1
            u = np.zeros_like(u)
        self.last_mode = mode
        self._last_stamp = stamp
        self.pub.publish(ros_io.float_array(u, "u"))
        self.published += 1

    # ------------------------------------------------------------------ diagnostics
    def statuses(self) -> list:
        problems = []
        if self.reference is None:
            problems.append("no /reference_trajectory: holding position")
        if self.degraded:
            problems.append(f"{self.degraded} commands in a degraded mode (last {self.last_mode})")
        if self.dropped:
            problems.append(f"{self.dropped} bad messages dropped")
        if self.nonfinite:
            problems.append(f"{self.nonfinite} non-finite commands replaced by 0 V")
        level = ros_io.WARN if problems else ros_io.OK
        return [ros_io.diagnostic_status(self.get_name(), "control", level, "; ".join(problems) or "ok",
                                         "umm_controller",
                                         {"mode": self.mode, "last_mode": self.last_mode, "published": self.published,
                                          "degraded": self.degraded, "dropped": self.dropped,
                                          "nonfinite": self.nonfinite})]

    def _report(self) -> None:
        stamp = self._last_stamp if self._last_stamp is not None else 0
        self.diag_pub.publish(ros_io.diagnostic_array(stamp, self.statuses()))


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
