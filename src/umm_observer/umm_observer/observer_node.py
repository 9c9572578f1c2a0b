"""observer_node: the paper's diagnostic observers (eq. 17) as one ROS node holding n observers.

In: /drive_states (alpha', km I per joint), /idp/torques (P). Out, one per drive state, with
its stamp, once the /idp/torques of the same stamp is in:
  /observer/disturbance  JointState, effort = ip D^ (output-shaft N m)
  /observer/residual     JointState, position = e = alpha' - x (rad/s), velocity = mean K e + v
                         over the step (rad/s^2, unfiltered), effort = theta (relative friction
                         rise of the detector, 0.2 = +20 %)
  /diagnostics           per joint OK / WARN / ERROR with the name and magnitude (on every level
                         change and every diagnostics_period s of wall time)
If the P of a pending state does not come within ``pairing_timeout`` s of wall time (or a P of
a newer stamp arrives first), the state is processed with the latest P (zeros if none yet) and
the node reports WARN (counter ``p_fallbacks``). docs/observer.md.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState

from umm_dynamics import load_drives, ros_io
from umm_dynamics.config import ConfigError, Section, as_section
from umm_dynamics.model import load_arm
from umm_dynamics.node_runtime import read_parameters, run_node, state_qos

from .observer import (VARIANTS, DetectorParams, FaultDetector, ObserverParams,
                       SlidingModeObserver)

DEFAULTS = {
    "arm_urdf": "config/paper_arm.urdf",
    "arm_hydro": "config/paper_arm_hydro.yaml",
    "drives": "config/paper_drives.yaml",
    "K": 10.0,
    "g_star": 7000.0,
    "filter_tau": 0.001,
    "variant": "boundary_layer",
    "substeps": 10,
    "boundary": 0.0,
    "detect_threshold": 0.1,
    "detect_window": 0.1,
    "detect_hold_off": 20,
    "detect_error_factor": 3.0,
    "detect_ignore_before": 0.3,
    "pairing_timeout": 0.5,
    "diagnostics_period": 1.0,
}


@dataclass(frozen=True)
class ObserverNodeParams:
    arm_urdf: str
    arm_hydro: str
    drives: str
    observer: ObserverParams
    detector: DetectorParams
    pairing_timeout: float
    diagnostics_period: float


def validate_parameters(s) -> ObserverNodeParams:
    """Check observer_node's parameters (Section or dict); ConfigError naming the field."""
    s = as_section(s, "observer_node parameters")
    files = {k: s.file_path(k, DEFAULTS[k]) for k in ("arm_urdf", "arm_hydro", "drives")}
    obs = ObserverParams(K=s.float("K", DEFAULTS["K"], min=0.0),
                         g_star=s.float("g_star", DEFAULTS["g_star"], min=0.0, strict=True),
                         filter_tau=s.float("filter_tau", DEFAULTS["filter_tau"], min=0.0),
                         variant=s.str("variant", DEFAULTS["variant"], choices=VARIANTS),
                         substeps=s.int("substeps", DEFAULTS["substeps"], min=1, max=1000),
                         boundary=s.float("boundary", DEFAULTS["boundary"], min=0.0))
    det = DetectorParams(threshold=s.float("detect_threshold", DEFAULTS["detect_threshold"], min=0.0, strict=True),
                         window=s.float("detect_window", DEFAULTS["detect_window"], min=0.0, strict=True),
                         hold_off=s.int("detect_hold_off", DEFAULTS["detect_hold_off"], min=1),
                         error_factor=s.float("detect_error_factor", DEFAULTS["detect_error_factor"], min=1.0),
                         ignore_before=s.float("detect_ignore_before", DEFAULTS["detect_ignore_before"], min=0.0))
    p = ObserverNodeParams(**files, observer=obs, detector=det,
                           pairing_timeout=s.float("pairing_timeout", DEFAULTS["pairing_timeout"], min=0.0, strict=True),
                           diagnostics_period=s.float("diagnostics_period", DEFAULTS["diagnostics_period"],
                                                      min=0.0, strict=True))
    s.raw("use_sim_time", False)
    s.done()
    return p


class ObserverNode(Node):
    """n sliding-mode observers + fault detector, lockstep-paired on the state's stamp."""

    def __init__(self, **kwargs):
        super().__init__("observer_node", **kwargs)
        self.params = validate_parameters(read_parameters(self, DEFAULTS))
        arm = load_arm(self.params.arm_urdf, self.params.arm_hydro)
        self.joint_names = list(arm.joint_names)
        self.drives = load_drives(self.params.drives, self.joint_names)
        self.observer = SlidingModeObserver(self.drives, self.params.observer)
        self.drives.coulomb(np.zeros(self.drives.n))   # load the compiled eq. 1 helpers before the first state
        self.detector = FaultDetector(self.drives, self.params.detector)
        self.exit_code = None
        self.dropped = 0
        self.published = 0
        self.p_fallbacks = 0
        self._pending = {}       # stamp_ns -> (alpha_dot, motor_torque, wall time)
        self._torques = {}       # stamp_ns -> P
        self._latest_P = None
        self._last_stamp = None
        self._levels = np.zeros(self.drives.n, dtype=int)
        self.pub = self.create_publisher(JointState, "/observer/disturbance", state_qos())
        self.res_pub = self.create_publisher(JointState, "/observer/residual", state_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(JointState, "/drive_states", self._on_drive_state, state_qos())
        self.create_subscription(JointState, "/idp/torques", self._on_torques, state_qos())
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(min(0.05, self.params.pairing_timeout / 2), self._check_timeouts, clock=wall)
        self.create_timer(self.params.diagnostics_period, self._report, clock=wall)

    # ------------------------------------------------------------------ inputs
    def _on_drive_state(self, msg: JointState) -> None:
        try:
            stamp, a = ros_io.joint_state_to_arrays(msg, self.joint_names, ("velocity", "effort"))
        except ros_io.BadMessage as exc:
            return self._drop("/drive_states", exc)
        self._pending[stamp] = (a["velocity"], a["effort"], time.monotonic())
        self._flush()

    def _on_torques(self, msg: JointState) -> None:
        try:
            stamp, a = ros_io.joint_state_to_arrays(msg, self.joint_names, ("effort",))
        except ros_io.BadMessage as exc:
            return self._drop("/idp/torques", exc)
        self._torques[stamp] = a["effort"]
        self._latest_P = a["effort"]
        if len(self._torques) > 100:
            for s in sorted(self._torques)[:-100]:
                del self._torques[s]
        # idp_node answers in order: a state older than this P without its own P never gets one
        for s in sorted(self._pending):
            if s < stamp and s not in self._torques:
                self._process(s, self._latest_P, fallback=True)
        self._flush()

    def _drop(self, topic: str, exc) -> None:
        self.dropped += 1
        self.get_logger().warn(f"{topic} dropped ({self.dropped} so far): {exc}", throttle_duration_sec=1.0)

    def _flush(self) -> None:
        for s in sorted(self._pending):
            if s in self._torques:
                self._process(s, self._torques.pop(s))
            else:
                break

    def _check_timeouts(self) -> None:
        now = time.monotonic()
        for s in sorted(self._pending):
            if now - self._pending[s][2] < self.params.pairing_timeout:
                break
            P = self._latest_P if self._latest_P is not None else np.zeros(self.drives.n)
            self._process(s, P, fallback=True)

    # ------------------------------------------------------------------ core
    def _process(self, stamp: int, P, fallback: bool = False) -> None:
        alpha_dot, motor_torque, _ = self._pending.pop(stamp)
        if fallback:
            self.p_fallbacks += 1
            self.get_logger().warn(f"no /idp/torques for stamp {stamp * 1e-9:.3f} s: latest P used "
                                   f"({self.p_fallbacks} so far)", throttle_duration_sec=1.0)
        if self._last_stamp is not None and stamp <= self._last_stamp:
            self.observer.reset()           # time went backwards: a new run
            self.detector = FaultDetector(self.drives, self.params.detector)
            self._last_stamp = None
        dt = 0.0 if self._last_stamp is None else (stamp - self._last_stamp) * 1e-9
        D_hat = self.observer.update(dt, alpha_dot, motor_torque, P)
        levels = self.detector.update(stamp * 1e-9, D_hat, alpha_dot)
        self._last_stamp = stamp
        ip = self.drives.ip
        self.pub.publish(ros_io.arrays_to_joint_state(stamp, self.joint_names, effort=ip * D_hat))
        self.res_pub.publish(ros_io.arrays_to_joint_state(
            stamp, self.joint_names, position=self.observer.residual, velocity=self.observer.switching,
            effort=self.detector.theta))
        self.published += 1
        if np.any(levels != self._levels):
            self._levels = levels
            self._report(stamp)

    # ------------------------------------------------------------------ diagnostics
    def statuses(self) -> list:
        name = self.get_name()
        out = []
        Dout = self.drives.ip * self.observer.estimate
        for j, joint in enumerate(self.joint_names):
            lvl = int(self._levels[j])
            rise = 100.0 * float(self.detector.theta[j])
            text = ("ok" if lvl == 0 else f"unmodelled torque on {joint}: friction {rise:+.0f} % "
                    f"(ip D^ = {Dout[j]:.3g} N m)")
            out.append(ros_io.diagnostic_status(
                name, joint, (ros_io.OK, ros_io.WARN, ros_io.ERROR)[lvl], text, joint,
                {"ip_D_hat_Nm": float(Dout[j]), "friction_rise": float(self.detector.theta[j]),
                 "first_detection_s": float(self.detector.first_detection[j])}))
        level = ros_io.WARN if (self.p_fallbacks or self.dropped) else ros_io.OK
        text = "ok" if level == ros_io.OK else f"{self.dropped} dropped, {self.p_fallbacks} P fallbacks"
        out.append(ros_io.diagnostic_status(name, "inputs", level, text, "umm_observer",
                                            {"published": self.published, "dropped": self.dropped,
                                             "p_fallbacks": self.p_fallbacks}))
        return out

    def _report(self, stamp: int | None = None) -> None:
        if stamp is None:
            stamp = self._last_stamp if self._last_stamp is not None else 0
        self.diag_pub.publish(ros_io.diagnostic_array(stamp, self.statuses()))


def main(args=None) -> int:
    return run_node(ObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
