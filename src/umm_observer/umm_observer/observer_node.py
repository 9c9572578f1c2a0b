"""observer_node: the paper's diagnostic observers (eq. 17) as one ROS node holding n observers.

In: the drive state, from ``joint_states`` (alpha' = ip q', km I = effort / ip, the drives
file's conversion) or from ``drive_states`` (rotor speed and km I measured by the drive) when
``use_drive_states``; and ``idp/torques`` (P). Out, one per state, with its stamp:
  observer/disturbance  JointState, effort = ip D^ (output-shaft N m), the control estimate
  observer/diagnosis    JointState, effort = ip D^ of the diagnosis observer (tracking filter
                        matched to the measured noise), position = the noise std it leaves
                        (output N m), velocity = its bandwidth (rad/s); the detector's input
  observer/residual     (``publish_residual``) JointState, position = e = alpha' - x (rad/s),
                        velocity = mean K e + v over the step (rad/s^2, unfiltered),
                        effort = theta (relative friction rise of the detector, 0.2 = +20 %)
  /diagnostics          per joint OK / WARN / ERROR with the name and magnitude (on every level
                        change and every diagnostics_period s of wall time)

``timing: lockstep``: a state is processed once the ``idp/torques`` of the same stamp is in; if
it does not come within ``pairing_timeout`` s of wall time (or a P of a newer stamp arrives
first), with the latest P (zeros if none yet), WARN (counter ``p_fallbacks``).
``timing: realtime``: a state is processed as soon as the P of its stamp is in, waiting for it
at most ``input_wait`` x ``control_period`` (umm_common.timing.InputWait, as controller_node),
else with the freshest P there is (its age is reported); the drive command (``use_drive_commands``)
switches inside the interval at its arrival (receipt - answered stamp + ``command_transport``,
clamped to [0, dt]), the one before it held until then. Stamps follow umm_common.stamps (duplicates and stale
states dropped and counted; only a new run resets the observers). docs/observer.md.
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from std_msgs.msg import Float64MultiArray

from umm_common import diagnostics, messages, topics
from umm_common.config import ConfigError, as_section
from umm_common.lifecycle import ManagedNode
from umm_common.parameters import Param, ParameterTable
from umm_common.runtime import declare_parameters, input_wait, now_ns, run_node, warn_throttled
from umm_common.stamps import StampPolicy
from umm_common.timing import LatencyStats
from umm_dynamics import load_drives
from umm_dynamics.drive import COMMAND_INTERFACES

from .observer import (CONTROL_ESTIMATES, DETECTOR_METHODS, DIAGNOSIS, DIAGNOSIS_OBSERVERS, ESTIMATE_FILTERS,
                       FRICTION_SPEEDS, VARIANTS, AngleObserverParams,
                       DetectorParams, DriveCommands, ObserverBank, ObserverParams, diagnosis_params, rehearse)

TIMINGS = ("lockstep", "realtime")
PARAMETERS = ParameterTable(
    "observer_node",
    Param("drives", "the nominal drives file (docs/arm_format.md)", "config/paper_drives.yaml", kind="path"),
    Param("joint_names", "joints observed; [] = the drives file's", [], kind="strings"),
    Param("K", "1/s, linear gain of eq. 17 (paper 10)", target=(ObserverParams, "K"), min=0.0, read_only=False),
    Param("g_star", "rad/s^2, switching gain g* of eq. 17 (paper 7000)", target=(ObserverParams, "g_star"),
          min=0.0, above=True, read_only=False),
    Param("filter_tau", "s, LPF on K e + v (the paper gives none)", target=(ObserverParams, "filter_tau"),
          min=0.0, read_only=False),
    Param("variant", "sign (the paper's, chatters at 1 kHz) | boundary_layer", target=(ObserverParams, "variant"),
          choices=VARIANTS),
    Param("substeps", "internal Euler steps per sample", target=(ObserverParams, "substeps"), min=1, max=1000),
    Param("boundary", "rad/s, boundary layer phi; 0 = 2 g* dt / substeps", target=(ObserverParams, "boundary"),
          min=0.0, read_only=False),
    Param("friction_at", "speed of the nominal friction: measured | estimate (x)",
          target=(ObserverParams, "friction_at"), choices=FRICTION_SPEEDS),
    Param("estimate_filter", "control estimate: lowpass (filter_tau) | tracking (type 2, matched to the noise)",
          target=(ObserverParams, "estimate_filter"), choices=ESTIMATE_FILTERS),
    Param("diagnosis_observer", "angle (Kalman filter on the measured angle) | sliding_mode (eq. 17 on the speed)",
          "angle", choices=DIAGNOSIS_OBSERVERS),
    Param("control_estimate", "observer/disturbance: sliding_mode (eq. 17 on the speed) | diagnosis (the angle filter)",
          "sliding_mode", choices=CONTROL_ESTIMATES),
    Param("diagnosis_boundary", "rad/s, boundary layer phi of the diagnosis observer (g*/phi = 500 1/s)",
          DIAGNOSIS["boundary"], min=0.0),
    Param("noise_target", "rotor N m, noise std allowed on D^ (sets the tracking bandwidth)",
          target=(ObserverParams, "noise_target"), min=0.0, above=True, read_only=False),
    Param("bandwidth_min", "rad/s, least tracking bandwidth", target=(ObserverParams, "bandwidth_min"),
          min=0.0, above=True, read_only=False),
    Param("bandwidth_max", "rad/s, largest tracking bandwidth (no noise)", target=(ObserverParams, "bandwidth_max"),
          min=0.0, above=True, read_only=False),
    Param("noise_window", "s, forgetting window of the noise estimate", target=(ObserverParams, "noise_window"),
          min=0.0, above=True),
    Param("detect_threshold", "relative friction rise that raises WARN (0.1 = +10 %)",
          target=(DetectorParams, "threshold"), min=0.0, above=True, read_only=False),
    Param("detect_window", "s, forgetting window of the friction-rise estimate",
          target=(DetectorParams, "window"), min=0.0, above=True),
    Param("detect_hold_off", "samples above threshold before WARN (below 0.8x before clearing)",
          target=(DetectorParams, "hold_off"), min=1),
    Param("detect_error_factor", "ERROR above this times the threshold", target=(DetectorParams, "error_factor"),
          min=1.0, read_only=False),
    Param("detect_method", "cusum (CUSUM of the friction-rise likelihood ratio) | window (theta > threshold)",
          target=(DetectorParams, "method"), choices=DETECTOR_METHODS),
    Param("detect_rise", "relative friction rise the CUSUM is tuned to", target=(DetectorParams, "rise"),
          min=0.0, above=True),
    Param("detect_arl0", "s, mean time between false alarms the CUSUM threshold h = ln(arl0 / Tc) gives",
          target=(DetectorParams, "arl0"), min=0.0, above=True),
    Param("detect_learn", "s of healthy run after detect_ignore_before measuring sigma and Tc",
          target=(DetectorParams, "learn"), min=0.0, above=True),
    Param("detect_sigma_min", "rotor N m, floor of the learnt sigma", target=(DetectorParams, "sigma_min"),
          min=0.0, above=True),
    Param("detect_reversal_hold", "s after a speed reversal not counted as evidence",
          target=(DetectorParams, "reversal_hold"), min=0.0),
    Param("detect_lag_weight", "weight of the electrical-lag term (L/R) d(P/ip)/dt in the CUSUM's sigma",
          target=(DetectorParams, "lag_weight"), min=0.0),
    Param("detect_ignore_before", "s, start-up transient not judged", target=(DetectorParams, "ignore_before"),
          min=0.0),
    Param("use_drive_commands", "the angle filter predicts the current from drive_commands (eq. 1's electrical "
          "equation through the amplifier); false: the measured current alone", True),
    Param("command_interface", "what drive_commands carries (as controller_node and sim_node): voltage (V) | "
          "current (A) | effort (N m, output shaft)", "voltage", choices=COMMAND_INTERFACES),
    Param("command_transport", "s, realtime: time from the observer's receipt of a drive command to the drive "
          "applying it (added to its arrival delay: where the command switches inside the interval)", 0.0,
          min=0.0),
    Param("timing", "lockstep: pair each state with its own P; realtime: wait for it at most input_wait, "
          "then use the freshest P", "lockstep", choices=TIMINGS),
    Param("control_period", "s, the drive stack's period (real time: the unit of input_wait)", 0.001,
          min=0.0, above=True),
    Param("input_wait", "realtime: longest wait of a state for its own P, as a fraction of control_period "
          "(0: at once with the freshest)", 0.3, min=0.0, max=1.0),
    Param("use_drive_states", "read alpha' and km I from drive_states instead of joint_states", False),
    Param("publish_residual", "publish observer/residual (analysis; one more message per step)", True),
    Param("pairing_timeout", "s of wall time to wait for the idp/torques of a state (lockstep)", 0.5,
          min=0.0, above=True),
    Param("diagnostics_period", "s of wall time between /diagnostics reports", 1.0, min=0.0, above=True),
)


def core_params(values: dict) -> tuple:
    """(control observer, sliding-mode diagnosis observer, detector, diagnosis observer kind,
    control estimate, angle filter, drive commands on, command interface) parameters of the
    ObserverBank from the node's validated parameter values (node and offline replay)."""
    observer = PARAMETERS.build(ObserverParams, values)
    return (observer, diagnosis_params(observer, boundary=values["diagnosis_boundary"]),
            PARAMETERS.build(DetectorParams, values), values["diagnosis_observer"], values["control_estimate"],
            AngleObserverParams(), values["use_drive_commands"], values["command_interface"])


def validate_parameters(s) -> dict:
    """observer_node's parameters (Section or dict), validated with the drives file they name (the
    drive command of a current or effort interface needs the current loop); ConfigError naming the
    file and field."""
    s = as_section(s, "observer_node parameters")
    p = PARAMETERS.validate(s)
    if p["use_drive_commands"] and p["command_interface"] != "voltage":
        drives = load_drives(p["drives"], p["joint_names"] or None)
        try:
            drives.check_interface(p["command_interface"], s.file, s.field("command_interface"))
        except ConfigError as exc:
            raise ConfigError(exc.file, exc.field, f"{exc.message}: {p['drives']}") from None
    return p


class ObserverNode(ManagedNode):
    """n sliding-mode observers + fault detector, one estimate per drive state; a managed node
    (umm_common.lifecycle): configure loads the drives, only an active node estimates, and
    activate starts a new run (the observers restart from the next state)."""

    def __init__(self, **kwargs):
        super().__init__("observer_node", **kwargs)

    def configure(self) -> None:
        self.params = p = declare_parameters(self, PARAMETERS, validate_parameters, self._on_change)
        self.drives = load_drives(p["drives"], p["joint_names"] or None)
        self.joint_names = list(self.drives.joint_names)
        self.core = ObserverBank(self.drives, *core_params(p))   # the per-state maths (ObserverBank)
        self.drives.coulomb(np.zeros(self.drives.n))   # load the compiled eq. 1 helpers before the first state
        rehearse(self.drives, *core_params(p))          # and every kernel of the per-state path
        self.realtime = p["timing"] == "realtime"
        self.inactive_dropped = 0
        self.dropped = 0
        self.published = 0
        self.p_fallbacks = 0
        self.new_runs = 0
        self.use_commands = p["use_drive_commands"] and p["diagnosis_observer"] == "angle"
        self.commands = DriveCommands()   # the drive command held before each state (use_drive_commands)
        self.p_age = LatencyStats()
        self.stamps = StampPolicy()
        self._pending = {}       # stamp_ns -> (alpha_dot, motor_torque, wall time)
        self._torques = {}       # stamp_ns -> P
        self._latest_P = None
        self._latest_P_stamp = None
        out_qos = topics.state_qos()
        qos = topics.freshest_qos() if self.realtime else out_qos
        self.pub = self.create_publisher(JointState, topics.DISTURBANCE, out_qos)
        self.diag_est_pub = self.create_publisher(JointState, topics.DIAGNOSIS_ESTIMATE, out_qos)
        self.res_pub = self.create_publisher(JointState, topics.RESIDUAL, out_qos) if p["publish_residual"] else None
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        if p["use_drive_states"]:
            self.create_subscription(JointState, topics.DRIVE_STATES, self._on_drive_state, qos)
        else:
            self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_state, qos)
        self.create_subscription(JointState, topics.IDP_TORQUES, self._on_torques, qos)
        if self.use_commands:
            self.create_subscription(Float64MultiArray, topics.DRIVE_COMMANDS, self._on_command, topics.state_qos())
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        if not self.realtime:
            self.create_timer(min(0.05, p["pairing_timeout"] / 2), self._check_timeouts, clock=wall)
        self._fresh_inputs = input_wait(self, ("P",), p["input_wait"] * p["control_period"] if self.realtime else 0.0,
                                        self._process_realtime)
        self.create_timer(p["diagnostics_period"], self._report, clock=wall)

    def _on_change(self, changed: dict) -> None:
        """``ros2 param set`` of a gain or threshold: the observers keep their state."""
        self.core.set_params(*core_params(self.params))
        self.get_logger().info(f"parameters changed: {changed}")

    # ------------------------------------------------------------------ inputs
    def _arrays(self, msg: JointState):
        """(stamp, velocity, effort, position or None): the angle is the diagnosis observer's
        measurement where the state has one (without it the observer integrates the speed)."""
        try:
            stamp, a = messages.joint_state_to_arrays(msg, self.joint_names, ("position", "velocity", "effort"))
            return stamp, a["velocity"], a["effort"], a["position"]
        except messages.BadMessage:
            stamp, a = messages.joint_state_to_arrays(msg, self.joint_names, ("velocity", "effort"))
            return stamp, a["velocity"], a["effort"], None

    def _on_joint_state(self, msg: JointState) -> None:
        try:
            stamp, v, e, q = self._arrays(msg)
        except messages.BadMessage as exc:
            return self._drop(topics.JOINT_STATES, exc)
        alpha_dot, motor_torque = self.drives.rotor_state(v, e)
        self._state(topics.JOINT_STATES, stamp, alpha_dot, motor_torque, None if q is None else self.drives.ip * q)

    def _on_drive_state(self, msg: JointState) -> None:
        try:
            stamp, v, e, alpha = self._arrays(msg)
        except messages.BadMessage as exc:
            return self._drop(topics.DRIVE_STATES, exc)
        self._state(topics.DRIVE_STATES, stamp, v, e, alpha)

    def deactivate(self) -> None:
        """Nothing more is estimated or published: the states still waiting for their P go."""
        self._pending.clear()
        self._fresh_inputs.take_pending()

    def activate(self) -> None:
        if self.stamps.last is not None:
            self._new_run()          # re-activated mid-run: what it missed breaks the estimate
            self.stamps.reset()

    def _state(self, topic: str, stamp: int, alpha_dot, motor_torque, alpha) -> None:
        if not self.active:
            self.inactive_dropped += 1
            return
        try:
            verdict = self.stamps.check(stamp)
        except messages.BadMessage as exc:
            return self._drop(topic, exc)
        if verdict == StampPolicy.NEW_RUN:
            self._new_run(keep_from=stamp)
        if self.realtime:
            return self._fresh_inputs.state(stamp, (alpha_dot, motor_torque, 0.0, alpha))
        self._pending[stamp] = (alpha_dot, motor_torque, time.monotonic(), alpha)
        self._flush()

    def _on_torques(self, msg: JointState) -> None:
        try:
            stamp, a = messages.joint_state_to_arrays(msg, self.joint_names, ("effort",))
        except messages.BadMessage as exc:
            return self._drop(topics.IDP_TORQUES, exc)
        self._latest_P = a["effort"]
        self._latest_P_stamp = stamp
        if self.realtime:
            return self._fresh_inputs.input("P", stamp, a["effort"])
        self._torques[stamp] = a["effort"]
        if len(self._torques) > 100:
            for s in sorted(self._torques)[:-100]:
                del self._torques[s]
        # idp_node answers in order: a state older than this P without its own P never gets one
        for s in sorted(self._pending):
            if s < stamp and s not in self._torques:
                self._process(s, self._latest_P, fallback=True)
        self._flush()

    def _process_realtime(self, stamp: int, state) -> None:
        got = self._fresh_inputs.get("P")
        if got is None:
            self.p_fallbacks += 1
            P = np.zeros(self.drives.n)
        else:
            self.p_age.add((stamp - got[0]) * 1e-9)
            P = got[1]
        self._pending[stamp] = state
        self._process(stamp, P)

    def _on_command(self, msg: Float64MultiArray) -> None:
        """A drive command: kept for the state after the one it answers (DriveCommands); a bad
        one (wrong length, non-finite) is counted and leaves that state to the measured current."""
        try:
            values = messages.float_array_to_vector(msg, self.drives.n)
        except messages.BadMessage as exc:
            values = None
            warn_throttled(self, "command_rejected", f"{topics.DRIVE_COMMANDS} rejected "
                                                     f"({self.commands.rejected + 1} so far): {exc}")
        if self.realtime:
            # the receipt time on the states' clock (real time: the wall clock): the arrival delay
            # of the command after the state it answers, where it switches inside the interval
            self.commands.add(values, messages.answered_stamp(msg), self.stamps.last, now_ns(self))
            return
        self.commands.add(values, messages.answered_stamp(msg), self.stamps.last)
        self._flush()

    def _command_ready(self) -> bool:
        """Lockstep: the command held before the next state (the answer to the last processed
        one) is in, or none is used. Nothing is waited for before the first command (a stack
        without a commander on drive_commands, e.g. remapped away: the measured current, at once);
        once commands flow, a missing one is waited for up to pairing_timeout."""
        return (not self.use_commands or self.commands.received == 0
                or self.commands.has(self.core.last_stamp))

    def _drop(self, topic: str, exc) -> None:
        self.dropped += 1
        warn_throttled(self, "dropped", f"{topic} dropped ({self.dropped} so far): {exc}")

    def _new_run(self, keep_from: int | None = None) -> None:
        """A new run (stamp 0 again, or a new time base): observers and detector restart."""
        self.new_runs += 1
        self._fresh_inputs.reset(keep_from)    # a waiting state of the old run answered first
        self.core.new_run()
        self.commands.reset()
        self._pending.clear()

    def _flush(self) -> None:
        for s in sorted(self._pending):
            if s in self._torques and self._command_ready():
                self._process(s, self._torques.pop(s))
            else:
                break

    def _check_timeouts(self) -> None:
        now = time.monotonic()
        for s in sorted(self._pending):
            if now - self._pending[s][2] < self.params["pairing_timeout"]:
                break
            own = self._torques.pop(s, None)     # (a state that waited for its command has its P)
            if own is not None:
                self._process(s, own)
                continue
            P = self._latest_P if self._latest_P is not None else np.zeros(self.drives.n)
            self._process(s, P, fallback=True)

    # ------------------------------------------------------------------ core
    def _process(self, stamp: int, P, fallback: bool = False) -> None:
        alpha_dot, motor_torque, _, alpha = self._pending.pop(stamp)
        if fallback:
            self.p_fallbacks += 1
            warn_throttled(self, "p_fallback", f"no {topics.IDP_TORQUES} for stamp {stamp * 1e-9:.3f} s: latest P used "
                                   f"({self.p_fallbacks} so far)")
        before, switch = None, 0.0
        if not self.use_commands:
            command = None
        elif self.realtime:
            # real time: the new command acts from its arrival (+ command_transport), the one
            # before it until then
            command, before, delay = self.commands.held_over(self.core.last_stamp)
            if delay is not None:
                dt = (stamp - self.core.last_stamp) * 1e-9
                switch = min(max(delay + self.params["command_transport"], 0.0), max(dt, 0.0))
        else:
            command = self.commands.held_before(self.core.last_stamp)
        r = self.core.step(stamp, alpha_dot, motor_torque, P, alpha, command, before, switch)   # the per-state maths
        if r is None:
            # inputs finite but absurd (|alpha'| ~ 1e300): the estimate overflowed. Start the
            # observers again from the next state; nothing is published for this one
            warn_throttled(self, "nonfinite", f"D^ not finite at {stamp * 1e-9:.3f} s: observers restarted "
                                   f"({self.nonfinite} so far)")
            return
        self.pub.publish(messages.arrays_to_joint_state(stamp, self.joint_names, effort=r.ip_D_hat))
        self.diag_est_pub.publish(messages.arrays_to_joint_state(
            stamp, self.joint_names, r.ip_estimate_noise, r.bandwidth, r.ip_D_diagnosis))
        if self.res_pub is not None and r.residual_finite:
            self.res_pub.publish(messages.arrays_to_joint_state(stamp, self.joint_names, r.residual, r.switching,
                                                                r.theta))
        self.published += 1
        if r.levels_changed:
            self._report(stamp)

    # ------------------------------------------------------------------ diagnostics
    def statuses(self) -> list:
        name = diagnostics.status_prefix(self)
        out = [diagnostics.diagnostic_status(name, joint, diagnostics.LEVELS[lvl], text, joint, values)
               for joint, lvl, text, values in self.core.joint_statuses(self.joint_names)]
        problems = []
        if self.dropped:
            problems.append(f"{self.dropped} dropped")
        if self.p_fallbacks:
            problems.append(f"{self.p_fallbacks} P fallbacks")
        if self.nonfinite:
            problems.append(f"{self.nonfinite} non-finite estimates (observers restarted)")
        if self.commands.rejected:
            problems.append(f"{self.commands.rejected} drive commands rejected")
        level = diagnostics.WARN if problems else diagnostics.OK
        values = {"published": self.published, "dropped": self.dropped, "p_fallbacks": self.p_fallbacks,
                  "nonfinite": self.nonfinite,
                  "new_runs": self.new_runs, **self.stamps.counters()}
        if self.use_commands:
            values.update(self.commands.counters())
        if self.realtime:
            values.update(self.p_age.fields_ms("P_age"))
        out.append(diagnostics.diagnostic_status(name, "inputs", level, "; ".join(problems) or "ok",
                                                 "umm_observer", values))
        return out

    def noise_values(self, j: int) -> dict:
        """The observer's own noise figures of joint j (output-shaft N m, rad/s)."""
        return self.core.noise_values(j)

    # the core's state, as before the per-state logic moved into ObserverBank
    nonfinite = property(lambda self: self.core.nonfinite)
    observer = property(lambda self: self.core.observer)
    diagnosis = property(lambda self: self.core.diagnosis)
    detector = property(lambda self: self.core.detector)

    def _report(self, stamp: int | None = None) -> None:
        if stamp is None:
            stamp = self.core.last_stamp if self.core.last_stamp is not None else 0
        self.diag_pub.publish(diagnostics.diagnostic_array(stamp, self.statuses()))


def main(args=None) -> int:
    return run_node(ObserverNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
