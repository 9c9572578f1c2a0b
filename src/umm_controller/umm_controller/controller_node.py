"""controller_node: TACD + adaptive compensator (paper Fig. 2) as a ROS node.

One ``drive_commands`` message (the command per joint in the unit of ``command_interface``:
u in V by default, A or N m for a current-mode amplifier; ``joint_names`` order) per ``joint_states``
message, from the reference sampled at the state's stamp and the inputs P (``idp/torques``)
and D^ (``observer/disturbance``); alpha' = ip q' from the state, or the rotor speed of
``drive_states`` when ``use_drive_states``.

``timing: lockstep`` (deterministic): a state waits until the inputs carrying its stamp are in
(``wait_for_all_inputs``, the default: every mode runs the same pipeline; false: only the inputs
the mode uses). After ``input_timeout`` s of wall time (or when a newer state arrives) it is
computed with what is there, in the mode those inputs allow (modes.degraded_mode), with WARN;
an input that timed out is then not waited for again until one of its messages arrives.

``timing: realtime`` (a plant that does not wait): a state is answered at once from the
freshest inputs there are (their stamps say how old: composed, the chain delivers the state's
own P and D^ before the state; across processes they are the previous state's). With
``input_wait`` > 0 a state whose own inputs (those its mode needs, carrying its stamp) are not
in waits for them at most ``input_wait`` x ``control_period`` of wall time
(umm_common.timing.InputWait: a one-shot timer, never blocking the executor); an input that
missed a wait is not waited for again until one comes within the wait of its state (a dead
node costs one wait). ``delay_compensation``: the command acts when it
reaches the drive, not at the state's stamp, so the state is predicted that far ahead (lead =
the state's age when the command is computed + ``command_transport``, at most one period:
q + q' lead + q*'' lead^2 / 2, q' + q*'' lead) and the reference sampled there. An input older
than ``max_input_age`` counts as missing (degraded mode). dt is the measured time between
states. The age of the inputs used, the lead and the node's own state-to-command time are on
/diagnostics.

No reference yet: hold the first measured position (q* = q0, q*' = 0). A non-finite command is
never published (zeros instead, counted). Stamps follow umm_common.stamps. docs/controller.md.
"""
from __future__ import annotations

import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from umm_common import diagnostics, messages, topics
from umm_common.config import ConfigError, all_finite, as_section
from umm_common.modes import MODES, NEEDS, degraded_mode
from umm_common.lifecycle import ManagedNode
from umm_common.parameters import Param, ParameterTable
from umm_common.runtime import declare_parameters, input_wait, now_ns, run_node, warn_throttled
from umm_common.stamps import StampPolicy
from umm_common.timing import LatencyStats
from umm_dynamics import load_arm, load_drives
from umm_dynamics.drive import COMMAND_INTERFACES, COMMAND_UNITS
from umm_dynamics.trajectory import AnchoredReference, JointReference

from .control import ControllerParams, TACDController, predicted, warm_up

TIMINGS = ("lockstep", "realtime")
PARAMETERS = ParameterTable(
    "controller_node",
    Param("drives", "the nominal drives file (docs/arm_format.md)", "config/paper_drives.yaml", kind="path"),
    Param("joint_names", "order of the drive_commands entries; [] = the drives file's", [], kind="strings"),
    Param("mode", "pid | acd | acd_observer | acd_observer_ff (docs/controller.md)",
          target=(ControllerParams, "mode"), choices=MODES),
    Param("kp", "V/rad, proportional gain (paper 10)", target=(ControllerParams, "kp"), min=0.0, read_only=False),
    Param("ki", "V/(rad s), integral gain (paper 0.01)", target=(ControllerParams, "ki"), min=0.0, read_only=False),
    Param("kd", "V s/rad, derivative gain (paper 0.4)", target=(ControllerParams, "kd"), min=0.0, read_only=False),
    Param("i_clamp", "V, limit of the integral term", target=(ControllerParams, "i_clamp"), min=0.0,
          read_only=False),
    Param("full_compensator", "eq. 22 (with the L terms) instead of eq. 23",
          target=(ControllerParams, "full_compensator")),
    Param("estimate_derivative", "eq. 22 only: also L D^' (destabilises with the observer)",
          target=(ControllerParams, "estimate_derivative")),
    Param("derivative_tau", "s, filtered derivatives of eq. 22", target=(ControllerParams, "derivative_tau"),
          min=0.0),
    Param("arm_urdf", "the arm's URDF (acd_observer_ff: P* along the reference)", "config/paper_arm.urdf",
          kind="path"),
    Param("arm_hydro", "the arm's hydrodynamics YAML (acd_observer_ff)", "config/paper_arm_hydro.yaml", kind="path"),
    Param("inversion", "acd_observer_ff: invert the whole drive along the reference (false: eq. 20 only)",
          target=(ControllerParams, "inversion")),
    Param("inversion_feedback", "inversion: + measured eq. 23 minus its reference value (false: + R (D^ - model))",
          target=(ControllerParams, "inversion_feedback")),
    Param("coulomb_width", "rad/s rotor, inversion: Mfr tanh(a*'/width), 0 = sign",
          target=(ControllerParams, "coulomb_width"), min=0.0),
    Param("identification", "acd_observer_ff: identify friction and hydrodynamic scale online (RLS on D^)",
          target=(ControllerParams, "identification")),
    Param("id_forgetting", "RLS forgetting factor per sample", target=(ControllerParams, "id_forgetting"),
          min=0.0, max=1.0, above=True),
    Param("id_filter_tau", "s, the observer's LPF applied to the regressors",
          target=(ControllerParams, "id_filter_tau"), min=0.0),
    Param("id_min_speed", "rad/s rotor, no identification below", target=(ControllerParams, "id_min_speed"),
          min=0.0),
    Param("id_bound", "projection: |scale factor - 1| <= id_bound", target=(ControllerParams, "id_bound"),
          min=0.0, above=True),
    Param("id_start", "s of reference time before the first identification update",
          target=(ControllerParams, "id_start"), min=0.0),
    Param("id_shared", "one hydrodynamic (and payload) factor for the whole arm, from every joint's D^",
          target=(ControllerParams, "id_shared")),
    Param("id_payload", "also identify a point payload at the tool (kg)", target=(ControllerParams, "id_payload")),
    Param("id_payload_max", "kg, projection: |payload| <= id_payload_max",
          target=(ControllerParams, "id_payload_max"), min=0.0, above=True),
    Param("command_interface", "what drive_commands carries: voltage (V, the paper's) | current (A) | effort "
          "(N m, output shaft), for amplifiers in current mode (docs/controller.md)",
          target=(ControllerParams, "command_interface"), choices=COMMAND_INTERFACES),
    Param("control_period", "s, dt of the very first step", 0.001, min=0.0, above=True),
    Param("timing", "lockstep: wait for the inputs of each state; realtime: never wait", "lockstep",
          choices=TIMINGS),
    Param("use_drive_states", "alpha' from drive_states instead of ip q' of joint_states", False),
    Param("input_timeout", "s of wall time before a state is computed with the inputs it has (lockstep)", 1.0,
          min=0.0, above=True),
    Param("wait_for_all_inputs", "lockstep: wait for P and D^ in every mode (same pipeline, nothing lost)", True),
    Param("max_input_age", "s, realtime: an older P or D^ counts as missing", 0.05, min=0.0, above=True),
    Param("delay_compensation", "realtime: predict the state to when the command acts (its age + "
          "command_transport) and sample the reference there", True),
    Param("command_transport", "s, realtime: expected time from publishing a command to the drive applying it",
          0.0, min=0.0),
    Param("input_wait", "realtime: longest wait of a state for its own P and D^, as a fraction of "
          "control_period (0, the default: answer at once from the freshest)", 0.0, min=0.0, max=1.0),
    Param("diagnostics_period", "s of wall time between /diagnostics reports", 1.0, min=0.0, above=True),
)


def validate_parameters(s) -> dict:
    """controller_node's parameters (Section or dict), validated with the drives file they
    name (a current or effort command_interface needs its current loop); ConfigError naming
    file and field."""
    s = as_section(s, "controller_node parameters")
    p = PARAMETERS.validate(s)
    if p["command_interface"] != "voltage":
        drives = load_drives(p["drives"], p["joint_names"] or None)
        try:
            drives.check_interface(p["command_interface"], s.file, s.field("command_interface"))
        except ConfigError as exc:
            raise ConfigError(exc.file, exc.field, f"{exc.message}: {p['drives']}") from None
    if p["mode"].endswith("_ff") and p["inversion"]:      # the inversion needs the arm of these joints
        names = list(p["joint_names"]) or list(load_drives(p["drives"]).joint_names)
        arm = load_arm(p["arm_urdf"], p["arm_hydro"])
        if sorted(names) != sorted(arm.joint_names):
            raise ConfigError(s.file, s.field("arm_urdf"), f"the arm's joints {list(arm.joint_names)} are not the "
                                                           f"controller's {names} ({p['arm_urdf']})")
    return p


class ControllerNode(ManagedNode):
    """The TACD of every joint plus its adaptive compensator; a managed node
    (umm_common.lifecycle): configure loads the drives; active, it answers every state with
    the control law; inactive (deactivated), with the safe output 0 (0 V, 0 A or 0 N m), one
    command per state as ever, so a lockstep plant steps on and an amplifier holds zero."""

    def __init__(self, **kwargs):
        super().__init__("controller_node", **kwargs)

    def configure(self) -> None:
        self.params = p = declare_parameters(self, PARAMETERS, validate_parameters, self._on_change)
        self.drives = load_drives(p["drives"], p["joint_names"] or None)
        self.joint_names = list(self.drives.joint_names)
        self.arm = load_arm(p["arm_urdf"], p["arm_hydro"]) if p["mode"].endswith("_ff") and p["inversion"] else None
        self.core = TACDController(self.drives, PARAMETERS.build(ControllerParams, p), self.arm)
        self.drives.coulomb(np.zeros(self.drives.n))   # load the compiled eq. 1 helpers before the first state
        warm_up(self.drives)                           # and the control step's kernels
        self.mode = p["mode"]
        self.realtime = p["timing"] == "realtime"
        self.safe_commands = 0      # states answered with the safe output (inactive)
        self.reference = AnchoredReference()
        self._hold = None
        self.dropped = 0
        self.published = 0
        self.degraded = 0           # commands computed in a degraded mode
        self.nonfinite = 0
        self.last_mode = self.mode
        self.stamps = StampPolicy()
        self.ages = {"P": LatencyStats(), "D": LatencyStats()}
        self.compute_time = LatencyStats()
        self.leads = LatencyStats()  # realtime: the lead of delay_compensation
        self._inputs = {}           # lockstep: stamp -> {"js": (q, qd), "ds": alpha', "P": .., "D": .., "t0": wall}
        self._last_stamp = None
        self._missing = set()       # inputs that timed out: not waited for until they come back
        qos = topics.freshest_qos() if self.realtime else topics.state_qos()
        self.pub = self.create_publisher(Float64MultiArray, topics.DRIVE_COMMANDS, topics.state_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(JointTrajectory, topics.REFERENCE_TRAJECTORY, self._on_reference,
                                 topics.latched_qos())
        self.create_subscription(JointState, topics.JOINT_STATES, self._on_joint_states, qos)
        if p["use_drive_states"]:
            self.create_subscription(JointState, topics.DRIVE_STATES, self._on_drive_states, qos)
        self.create_subscription(JointState, topics.IDP_TORQUES, self._on_torques, qos)
        self.create_subscription(JointState, topics.DISTURBANCE, self._on_disturbance, qos)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        if not self.realtime:
            self.create_timer(min(0.02, p["input_timeout"] / 2), self._check_timeouts, clock=wall)
        # real time: the freshest inputs, and a state's bounded wait for its own (umm_common.timing)
        self._own_inputs = (("ds",) if p["use_drive_states"] else ()) + NEEDS[self.mode]   # the mode's, besides q
        self._fresh_inputs = input_wait(self, self._own_inputs,
                                        p["input_wait"] * p["control_period"] if self.realtime else 0.0,
                                        lambda stamp, payload: self._compute_realtime(stamp, *payload))
        self.create_timer(p["diagnostics_period"], self._report, clock=wall)

    def _on_change(self, changed: dict) -> None:
        """``ros2 param set`` of a gain: new gains from the next state on, integral kept."""
        self.core.set_gains(PARAMETERS.build(ControllerParams, self.params))
        self.get_logger().info(f"parameters changed: {changed}")

    # ------------------------------------------------------------------ inputs
    def _parse(self, topic, msg, fields):
        try:
            return messages.joint_state_to_arrays(msg, self.joint_names, fields)
        except messages.BadMessage as exc:
            self._drop(topic, exc)
            return None, None

    def _drop(self, topic, exc) -> None:
        self.dropped += 1
        warn_throttled(self, "dropped", f"{topic} dropped ({self.dropped} so far): {exc}")

    def _on_reference(self, msg: JointTrajectory) -> None:
        try:
            arrays = messages.trajectory_to_arrays(msg, self.joint_names)
        except messages.BadMessage as exc:
            return self._drop(topics.REFERENCE_TRAJECTORY, exc)
        ref = JointReference(self.joint_names, *arrays)
        try:
            self.core.set_reference(ref)      # acd_observer_ff: P* along it, once
        except ValueError as exc:             # P* not finite along it: not followed
            return self._drop(topics.REFERENCE_TRAJECTORY, exc)
        self.reference.set(ref, relative=messages.stamp_to_ns(msg.header.stamp) == 0)

    def _on_joint_states(self, msg: JointState) -> None:
        t_in = time.monotonic()
        stamp, a = self._parse(topics.JOINT_STATES, msg, ("position", "velocity"))
        if stamp is None:
            return
        try:
            verdict = self.stamps.check(stamp)
        except messages.BadMessage as exc:
            return self._drop(topics.JOINT_STATES, exc)
        if verdict == StampPolicy.NEW_RUN:
            early = self._inputs.get(stamp)   # inputs of the new run's first state that came first
            self._reset_run(keep_from=stamp)
            if early is not None:
                self._inputs[stamp] = early
        q, qd = a["position"], a["velocity"]
        if not self.active:
            return self._publish_safe(stamp)
        if self.realtime:
            return self._fresh_inputs.state(stamp, (q, qd, t_in))
        # a newer state: older states still waiting will not get their inputs in time
        for s in sorted(self._inputs):
            if s < stamp and "js" in self._inputs[s]:
                self._compute(s)
        self._bucket(stamp)["js"] = (q, qd)
        self._try(stamp)

    def _on_drive_states(self, msg: JointState) -> None:
        self._input("ds", topics.DRIVE_STATES, msg, "velocity")

    def _on_torques(self, msg: JointState) -> None:
        self._input("P", topics.IDP_TORQUES, msg, "effort")

    def _on_disturbance(self, msg: JointState) -> None:
        self._input("D", topics.DISTURBANCE, msg, "effort", self.drives.ip)    # ip D^ -> D^, rotor side

    def _input(self, key, topic, msg, field, divide_by=None) -> None:
        stamp, a = self._parse(topic, msg, (field,))
        if stamp is None:
            return
        self._arrived(key)           # the source is alive, even if this message is too late
        value = a[field] if divide_by is None else a[field] / divide_by
        if self.realtime:
            return self._fresh_inputs.input(key, stamp, value)
        if not self._stale(stamp):
            self._bucket(stamp)[key] = value
            self._try(stamp)

    def _arrived(self, key: str) -> None:
        if key in self._missing:
            self._missing.discard(key)
            self.get_logger().info(f"input {key} is back")

    # ------------------------------------------------------------------ lockstep pairing
    def _bucket(self, stamp: int) -> dict:
        b = self._inputs.get(stamp)
        if b is None:
            b = self._inputs[stamp] = {"t0": time.monotonic()}
        return b

    def _stale(self, stamp) -> bool:
        # the first stamp of a new run is never stale: its P or D^ may come before its state
        return (self._last_stamp is not None and stamp != 0 and stamp <= self._last_stamp
                and stamp not in self._inputs)

    def _needs(self) -> tuple:
        extra = ("P", "D") if self.params["wait_for_all_inputs"] else NEEDS[self.mode]
        first = ("js", "ds") if self.params["use_drive_states"] else ("js",)
        return tuple(k for k in first + extra if k not in self._missing)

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
            if "js" in b and now - b["t0"] >= self.params["input_timeout"]:
                self._missing.update(k for k in self._needs() if k not in b)
                self._compute(s)

    def _reset_run(self, keep_from: int | None = None) -> None:
        self._inputs.clear()
        self._fresh_inputs.reset(keep_from)
        self._last_stamp = None
        self._hold = None
        self.reference.new_run()
        self.core = TACDController(self.drives, PARAMETERS.build(ControllerParams, self.params), self.arm)
        if self.reference.ready:
            self.core.set_reference(self.reference.reference)

    # ------------------------------------------------------------------ lifecycle
    def deactivate(self) -> None:
        """Safe output from now on: the states still waiting for their inputs (lockstep) are
        answered with 0 at once; in real time 0 is published at once (the amplifier holds it)."""
        pending = sorted(s for s, b in self._inputs.items() if "js" in b)
        for s in pending:
            self._inputs.pop(s)
            self._publish_safe(s)
        waiting = self._fresh_inputs.take_pending()
        if waiting is not None:
            self._publish_safe(waiting[0])
        elif self.realtime and not pending:
            self._publish_safe(self._last_stamp or 0)

    def _publish_safe(self, stamp: int) -> None:
        self._last_stamp = stamp if self._last_stamp is None else max(stamp, self._last_stamp)
        self.pub.publish(messages.float_array(np.zeros(self.drives.n), messages.command_label(stamp)))
        self.safe_commands += 1
        self.published += 1

    # ------------------------------------------------------------------ core
    def _compute_realtime(self, stamp: int, q, qd, t_in: float) -> None:
        inputs = {}
        limit = int(self.params["max_input_age"] * 1e9)
        for key in ("P", "D", "ds"):
            got = self._fresh_inputs.get(key)
            if got is None:
                continue
            age = stamp - got[0]
            if key in self.ages:
                self.ages[key].add(age * 1e-9)
            if 0 <= age <= limit:          # (a negative age: not this run's)
                inputs[key] = got[1]
        lead = 0.0
        if self.params["delay_compensation"]:
            age = (now_ns(self) - stamp) * 1e-9
            lead = min(max(age + self.params["command_transport"], 0.0), self.params["control_period"])
            self.leads.add(lead)
        self._command(stamp, q, qd, inputs, lead)
        self.compute_time.add(time.monotonic() - t_in)

    def _compute(self, stamp: int) -> None:
        b = self._inputs.pop(stamp)
        q, qd = b["js"]
        self._command(stamp, q, qd, b)

    def _command(self, stamp: int, q, qd, b: dict, lead: float = 0.0) -> None:
        alpha_dot = b.get("ds")     # None: ip q' (within the prediction, or below)
        mode = degraded_mode(self.mode, "P" in b, "D" in b)
        lacking = [k for k in self._own_inputs if k not in b]
        if mode != self.mode or lacking:
            self.degraded += 1
            warn_throttled(self, "degraded", f"stamp {stamp * 1e-9:.3f} s: inputs missing ({', '.join(lacking)}): "
                                             f"mode {mode}")
        self.reference.anchor(stamp)
        if not self.reference.ready:
            if self._hold is None:
                self._hold = q.copy()
            z = np.zeros_like(q)
            qs, qds, qdds, qddds = self._hold, z, z, z
            t = None
        else:
            t = self.reference.time(stamp)
            ref = self.reference.reference
            if lead > 0.0:      # delay_compensation: the state and the reference when the command acts
                a, qs, qds, qdds, qddds = ref.sample_ahead(t, t + lead)
                q, qd, alpha_dot = predicted(lead, a, q, qd, alpha_dot, self.drives.ip)
                t += lead
            else:
                qs, qds, qdds, qddds = ref.sample_with_jerk(t)
        if alpha_dot is None:       # q' is still the measured one here
            alpha_dot = self.drives.ip * qd
        dt = self.params["control_period"] if self._last_stamp is None else (stamp - self._last_stamp) * 1e-9
        u = self.core.step(dt, q, qd, alpha_dot, qs, qds, qdds, qddds, b.get("P"), b.get("D"), mode=mode,
                           t_ref=t)
        if not all_finite(u):
            self.nonfinite += 1
            u = np.zeros_like(u)
        self.last_mode = mode
        self._last_stamp = stamp
        self.pub.publish(messages.float_array(u, messages.command_label(stamp)))
        self.published += 1

    # ------------------------------------------------------------------ diagnostics
    def statuses(self) -> list:
        problems = []
        if not self.reference.ready:
            problems.append(f"no {topics.REFERENCE_TRAJECTORY}: holding position")
        if self.degraded:
            problems.append(f"{self.degraded} commands in a degraded mode (last {self.last_mode})")
        if self.dropped:
            problems.append(f"{self.dropped} bad messages dropped")
        if self.nonfinite:
            problems.append(f"{self.nonfinite} non-finite commands replaced by 0 V")
        if not self.active:
            unit = COMMAND_UNITS[self.params["command_interface"]]
            problems.insert(0, f"inactive: answering every state with 0 {unit}")
        level = diagnostics.WARN if problems else diagnostics.OK
        values = {"mode": self.mode, "last_mode": self.last_mode, "published": self.published,
                  "command_interface": self.params["command_interface"], "safe_commands": self.safe_commands,
                  "degraded": self.degraded, "dropped": self.dropped, "nonfinite": self.nonfinite,
                  **self.stamps.counters(), **self.core.identified(self.joint_names)}
        if self.realtime:
            for key, stats in self.ages.items():
                values.update(stats.fields_ms(f"{key}_age"))
            values["waited_out"] = self._fresh_inputs.waited_out
            values["not_waited_for"] = ",".join(sorted(self._fresh_inputs.late)) or "-"
            values.update(self.compute_time.fields_ms("compute"))
            values.update(self.leads.fields_ms("lead"))
        return [diagnostics.diagnostic_status(diagnostics.status_prefix(self), "control", level,
                                              "; ".join(problems) or "ok", "umm_controller", values)]

    def _report(self) -> None:
        stamp = self._last_stamp if self._last_stamp is not None else 0
        self.diag_pub.publish(diagnostics.diagnostic_array(stamp, self.statuses()))


def main(args=None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
