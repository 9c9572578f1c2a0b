"""sim_node: the simulated drive stack (docs/topics.md, docs/sim.md).

Publishes /clock, /joint_states, /drive_states, /sim/ground_truth (all with the stamp of the
state, t_k = k * control_period) and /diagnostics; subscribes /drive_commands and, when the
scenario gives no initial_q, the latched /reference_trajectory (its first point is the start).

Lockstep (default): publish state k, wait for exactly one /drive_commands message, advance one
control period with it, publish k+1, ... up to state ``steps``; then a one-line summary and
the node is done (``node.done``, ``node.done_event``; ``main()`` returns 0). A rejected
command (wrong length, non-finite) is counted and answers its step with the last valid
command held; no command within ``command_timeout`` (wall s) advances with zero volts and
reports ERROR. Free running: steps at the wall-clock rate with the latest valid command held.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from umm_dynamics import ros_io
from umm_dynamics.config import ConfigError, Section, as_section, resolve_path
from umm_dynamics.node_runtime import clock_qos, latched_qos, read_parameters, run_node, state_qos
from umm_dynamics.scenario import load_scenario

from .plant import COULOMB_WIDTH, INTERNAL_STEP
from .simulation import Simulation

MODES = ("lockstep", "free_running")
DEFAULTS = {
    "scenario": "config/scenarios/paper_sine.yaml",
    "mode": "lockstep",
    "internal_step": INTERNAL_STEP,
    "coulomb_width": COULOMB_WIDTH,
    "command_timeout": 1.0,
    "expected_subscribers": 1,
    "start_delay": 0.5,
    "diagnostics_period": 1.0,
    "arm_urdf": "",
    "arm_hydro": "",
    "drives": "",
    "use_sim_time": False,
}


@dataclass(frozen=True)
class SimParams:
    scenario: str
    mode: str
    internal_step: float
    coulomb_width: float
    command_timeout: float
    expected_subscribers: int
    start_delay: float
    diagnostics_period: float
    arm_urdf: str
    arm_hydro: str
    drives: str


def validate_parameters(s) -> SimParams:
    """Check sim_node's parameters (a Section of the ros__parameters, or a dict); ConfigError
    naming file and field if bad. Empty arm_urdf / arm_hydro / drives: the scenario's files."""
    s = as_section(s, "sim_node parameters")

    def path(key):
        v = s.str(key, DEFAULTS[key])
        return resolve_path(v) if v else ""

    p = SimParams(scenario=s.file_path("scenario", DEFAULTS["scenario"]),
                  mode=s.str("mode", "lockstep", choices=MODES),
                  internal_step=s.float("internal_step", INTERNAL_STEP, min=0.0, strict=True),
                  coulomb_width=s.float("coulomb_width", COULOMB_WIDTH, min=0.0),
                  command_timeout=s.float("command_timeout", 1.0, min=0.0, strict=True),
                  expected_subscribers=s.int("expected_subscribers", 1, min=0),
                  start_delay=s.float("start_delay", 0.5, min=0.0),
                  diagnostics_period=s.float("diagnostics_period", 1.0, min=0.0, strict=True),
                  arm_urdf=path("arm_urdf"), arm_hydro=path("arm_hydro"), drives=path("drives"))
    if s.raw("use_sim_time", False) is not False:
        raise s.error("use_sim_time", "must be false: sim_node is the source of /clock")
    s.done()
    if bool(p.arm_urdf) != bool(p.arm_hydro):
        raise s.error("arm_urdf", "give both arm_urdf and arm_hydro, or neither (the scenario's)")
    return p


class SimNode(Node):
    """The drives plus the arm in water, behind the drive-stack topics."""

    def __init__(self, **kwargs):
        super().__init__("sim_node", **kwargs)
        self.params = p = validate_parameters(read_parameters(self, DEFAULTS))
        scenario = load_scenario(p.scenario)
        if p.arm_urdf:
            scenario = replace(scenario, arm_urdf=p.arm_urdf, arm_hydro=p.arm_hydro)
        self.sim = Simulation(scenario, internal_step=p.internal_step, coulomb_width=p.coulomb_width,
                              drives_file=p.drives or None)
        self.scenario = scenario
        self.joint_names = self.sim.joint_names
        self.n = self.sim.n
        # counters (exposed, and on /diagnostics)
        self.rejected = 0
        self.ignored = 0
        self.timeouts = 0
        self.done = False
        self.done_event = threading.Event()
        self.exit_code = None
        self.summary_line = ""
        self.started = False
        self.initial_q = None if scenario.initial_q is None else np.asarray(scenario.initial_q, float)
        self._u_hold = np.zeros(self.n)
        self._last_valid = None          # wall time of the last valid command
        self._waiting_since = None       # lockstep: wall time state k was published
        self._ready_since = None
        self._timed_out = False
        self._wall_start = None
        self._was_saturated = False
        self._diag_every = max(1, int(round(p.diagnostics_period / self.sim.dt)))
        # publishers only after everything loaded
        self.clock_pub = self.create_publisher(
            Clock, "/clock", clock_qos())
        self.joint_pub = self.create_publisher(JointState, "/joint_states", state_qos())
        self.drive_pub = self.create_publisher(JointState, "/drive_states", state_qos())
        self.truth_pub = self.create_publisher(Float64MultiArray, "/sim/ground_truth", state_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Float64MultiArray, "/drive_commands", self._on_command, state_qos())
        if self.initial_q is None:
            self.create_subscription(JointTrajectory, "/reference_trajectory", self._on_reference, latched_qos())
        self._start_timer = self.create_timer(0.01, self._try_start)
        self._watch_timer = None
        self._truth_label = ",".join(self.sim.ground_truth_labels())

    # ------------------------------------------------------------------ start
    def _on_reference(self, msg: JointTrajectory) -> None:
        if self.initial_q is not None:
            return
        try:
            ref = ros_io.msg_to_reference(msg, self.joint_names)
        except ros_io.BadMessage as exc:
            self.ignored += 1
            self.get_logger().warn(f"/reference_trajectory rejected: {exc}")
            return
        self.initial_q = ref.q[0].copy()

    def _try_start(self) -> None:
        if self.started:
            return
        if self.initial_q is None:
            self.get_logger().info("waiting for /reference_trajectory (the scenario gives no initial_q)",
                                   throttle_duration_sec=5.0)
            return
        ready = (self.count_publishers("/drive_commands") >= 1
                 and self.count_subscribers("/joint_states") >= self.params.expected_subscribers)
        now = time.monotonic()
        if not ready:
            self._ready_since = None
            return
        if self._ready_since is None:
            self._ready_since = now
        if now - self._ready_since < self.params.start_delay:
            return
        self._start_timer.cancel()
        self.started = True
        self.sim.start(self.initial_q)
        self._wall_start = now
        self._last_valid = now
        self.get_logger().info(f"start: scenario {self.scenario.name}, {self.sim.steps} steps of "
                               f"{self.sim.dt} s, {self.params.mode}, q0 = {np.round(self.initial_q, 6).tolist()}")
        self._publish_state()
        if self.params.mode == "lockstep":
            self._waiting_since = time.monotonic()
            self._watch_timer = self.create_timer(0.01, self._watch_lockstep)
        else:
            self._watch_timer = self.create_timer(self.sim.dt, self._free_tick)

    # ------------------------------------------------------------------ commands
    def _on_command(self, msg: Float64MultiArray) -> None:
        if not self.started or self.done:
            self.ignored += 1
            return
        try:
            self._u_hold = ros_io.float_array_to_vector(msg, self.n)
            self._last_valid = time.monotonic()
            self._timed_out = False
        except ros_io.BadMessage as exc:
            self.rejected += 1
            self.get_logger().warn(f"/drive_commands rejected ({self.rejected} so far): {exc}",
                                   throttle_duration_sec=1.0)
        if self.params.mode == "lockstep" and self._waiting_since is not None:
            # valid or not, this message answers state k: advance once with the held command
            self._advance(self._held())

    def _held(self) -> np.ndarray:
        if time.monotonic() - self._last_valid > self.params.command_timeout:
            return np.zeros(self.n)
        return self._u_hold

    def _watch_lockstep(self) -> None:
        if self.done or self._waiting_since is None:
            return
        if time.monotonic() - self._waiting_since > self.params.command_timeout:
            self._timeout()
            self._advance(self._u_hold)

    def _timeout(self) -> None:
        self.timeouts += 1
        self._u_hold = np.zeros(self.n)
        if not self._timed_out:
            self._timed_out = True
            self.get_logger().error(f"no valid /drive_commands for {self.params.command_timeout} s at "
                                    f"t = {self.sim.k * self.sim.dt:.3f} s: applying 0 V")
        self._diagnose(force_level=ros_io.ERROR,
                       text=f"no valid /drive_commands within {self.params.command_timeout} s: 0 V applied")

    def _free_tick(self) -> None:
        if self.done:
            return
        if time.monotonic() - self._last_valid > self.params.command_timeout:
            self._timeout()
            self._last_valid = time.monotonic()
        self._advance(self._u_hold)

    # ------------------------------------------------------------------ stepping
    def _advance(self, u) -> None:
        self._waiting_since = None
        try:
            self.sim.step(u)
        except FloatingPointError as exc:
            self.get_logger().error(str(exc))
            self._diagnose(force_level=ros_io.ERROR, text=str(exc))
            self._finish(exit_code=1)
            return
        self._publish_state()
        if self.sim.finished:
            self._finish()
        elif self.params.mode == "lockstep":
            self._waiting_since = time.monotonic()

    def _publish_state(self) -> None:
        stamp = self.sim.stamp_ns
        m = self.sim.measurement()
        self.clock_pub.publish(Clock(clock=ros_io.ns_to_stamp(stamp)))
        self.joint_pub.publish(ros_io.arrays_to_joint_state(stamp, self.joint_names, m["q"], m["qd"], m["joint_effort"]))
        self.drive_pub.publish(ros_io.arrays_to_joint_state(stamp, self.joint_names, m["alpha"], m["alpha_dot"],
                                                            m["rotor_effort"]))
        self.truth_pub.publish(ros_io.float_array(self.sim.ground_truth(), self._truth_label))
        if np.any(self.sim.saturated):
            joints = [j for j, s in zip(self.joint_names, self.sim.saturated) if s]
            self.get_logger().warn(f"saturation at t = {self.sim.k * self.sim.dt:.3f} s on {joints}",
                                   throttle_duration_sec=1.0)
        saturated = bool(np.any(self.sim.saturated))
        if self.sim.k % self._diag_every == 0 or (saturated and not self._was_saturated):
            self._diagnose()   # periodically, and at once when a drive enters saturation
        self._was_saturated = saturated

    def counters(self) -> dict:
        s = self.sim.summary()
        return {"steps": s["steps"], "rejected": self.rejected, "timeouts": self.timeouts, "ignored": self.ignored,
                "voltage_saturations": s["voltage_saturations"], "current_saturations": s["current_saturations"],
                "max_abs_u": round(s["max_abs_u"], 6)}

    def _diagnose(self, force_level=None, text="") -> None:
        c = self.counters()
        if force_level is not None:
            level = force_level
        elif np.any(self.sim.saturated):
            level = ros_io.WARN
            text = "saturation on " + ", ".join(j for j, s in zip(self.joint_names, self.sim.saturated) if s)
        elif self.rejected:
            level, text = ros_io.WARN, f"{self.rejected} commands rejected"
        else:
            level, text = ros_io.OK, "ok"
        st = ros_io.diagnostic_status(self.get_name(), "drives", level, text, "umm_sim", c)
        self.diag_pub.publish(ros_io.diagnostic_array(self.sim.stamp_ns, [st]))

    def _finish(self, exit_code: int = 0) -> None:
        wall = time.monotonic() - self._wall_start
        c = self.counters()
        sim_time = self.sim.k * self.sim.dt
        status = "done" if exit_code == 0 else "FAILED"
        self.summary_line = (f"sim_node: {self.scenario.name} {status}: steps={c['steps']} rejected={c['rejected']} "
                             f"timeouts={c['timeouts']} voltage_saturations={c['voltage_saturations']} "
                             f"current_saturations={c['current_saturations']} max|u|={c['max_abs_u']:.4g} V "
                             f"wall={wall:.3f} s real_time_factor={sim_time / max(wall, 1e-9):.3g}")
        print(self.summary_line, flush=True)
        if exit_code == 0:
            self._diagnose()
        if self._watch_timer is not None:
            self._watch_timer.cancel()
        self.done = True
        self.exit_code = exit_code
        self.done_event.set()


def main(args=None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
