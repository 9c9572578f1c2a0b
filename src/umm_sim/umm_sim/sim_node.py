"""sim_node: the simulated drive stack (docs/topics.md, docs/sim.md).

Publishes ``joint_states`` (and ``drive_states`` when ``publish_drive_states``),
``sim/ground_truth`` and /diagnostics, plus /clock in lockstep; subscribes ``drive_commands``
and, when the scenario gives no initial_q, the latched ``reference_trajectory`` (its first point
is the start).

``mode: lockstep`` (default, deterministic): publish state k (stamp k * control_period, sim
time), wait for exactly one ``drive_commands`` message, advance one control period with it,
publish k+1, ... A rejected command (wrong length, non-finite) is counted and answers its step
with the last valid command held; a command whose label says it answers another state
(``u <stamp>``, messages.command_label: a late answer to a state dropped by a deactivation, a
duplicate) is ignored and counted; no command within ``command_timeout`` (wall s) advances with
zero volts and reports ERROR.

``mode: realtime`` (like a real arm): the plant is integrated against the wall clock on a
drift-free schedule of absolute deadlines (start + k * control_period), in a thread of its
own. It never waits: each command is held from the internal step at which it arrived (sample
and hold, as an amplifier does); a node that falls behind integrates the elapsed periods at
once and counts them as missed. States are stamped with wall time (ROS time, no /clock);
``sim/ground_truth`` keeps ``t`` = plant time since the start. Latency (state published to the
next command in), missed periods and command timeouts are on /diagnostics (WARN above 1 % of
the last second's periods missed).
"""
from __future__ import annotations

import threading
import time
from dataclasses import replace

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from umm_common import diagnostics, messages, topics
from umm_common.config import ConfigError, as_section
from umm_common.lifecycle import ManagedNode
from umm_common.parameters import Param, ParameterTable
from umm_common.runtime import declare_parameters, parameters_label, run_node, warn_throttled
from umm_common.timing import LatencyStats, MissRate
from umm_dynamics.drive import COMMAND_INTERFACES, COMMAND_UNITS, load_drives
from umm_scenario.scenario import load_scenario

from .plant import COULOMB_WIDTH, INTERNAL_STEP
from .simulation import Simulation

MODES = ("lockstep", "realtime")
PARAMETERS = ParameterTable(
    "sim_node",
    Param("scenario", "the scenario file (docs/scenarios.md)", "config/scenarios/paper_sine.yaml", kind="path"),
    Param("mode", "lockstep: wait for one command per state (deterministic); realtime: wall clock",
          "lockstep", choices=MODES),
    Param("internal_step", "s, RK4 step of the plant and the grid a command is applied on (from the first "
          "internal step after its arrival); must divide the control period", INTERNAL_STEP, min=0.0, above=True),
    Param("integration_step", "s, real time: the longest RK4 step over a span of one held command (0: "
          "internal_step); commands still act on the internal_step grid", 0.0, min=0.0),
    Param("coulomb_width", "rad/s at the rotor: Mc = Mfr tanh(alpha'/width); 0 = sign()", COULOMB_WIDTH, min=0.0),
    Param("command_timeout", "wall s without a valid command -> 0 V and ERROR", 1.0, min=0.0, above=True),
    Param("expected_subscribers", "start once joint_states has this many subscribers", 1, min=0),
    Param("start_delay", "wall s to wait once the subscribers are there", 0.5, min=0.0),
    Param("diagnostics_period", "plant s between /diagnostics reports", 1.0, min=0.0, above=True),
    Param("arm_urdf", "the plant's URDF ('' = the scenario's)", "", kind="path", optional=True),
    Param("arm_hydro", "the plant's hydrodynamics ('' = the scenario's)", "", kind="path", optional=True),
    Param("drives", "the plant's drives file ('' = the scenario's)", "", kind="path", optional=True),
    Param("joint_names", "order of the drive_commands entries; [] = the arm's (URDF) order", [], kind="strings"),
    Param("publish_drive_states", "also publish drive_states (rotor side); joint_states carries the same",
          False),
    Param("command_interface", "what drive_commands carries: voltage (V, the paper's) | current (A) | effort "
          "(N m, output shaft): the amplifiers in current mode, a current loop of the drives file's "
          "current_bandwidth (docs/sim.md)", "voltage", choices=COMMAND_INTERFACES),
    Param("publish_clock", "publish /clock in lockstep (the other nodes run on sim time)", True),
    Param("clock_period", "lockstep: sim s between two /clock messages (rounded to whole steps, at least "
                          "one; the last state's always); 0: every state", 0.01, min=0.0),
)


def validate_parameters(s) -> dict:
    """sim_node's parameters (Section of the ros__parameters, or a dict), checked together with
    the scenario they name; ConfigError naming file and field."""
    s = as_section(s, "sim_node parameters")
    p = PARAMETERS.validate(s)
    if p["use_sim_time"] is not False:
        raise s.error("use_sim_time", "must be false: sim_node is the source of time")
    if bool(p["arm_urdf"]) != bool(p["arm_hydro"]):
        raise s.error("arm_urdf", "give both arm_urdf and arm_hydro, or neither (the scenario's)")
    sc = load_scenario(p["scenario"])
    if p["command_interface"] != "voltage":
        drives_file = p["drives"] or sc.drives
        try:
            load_drives(drives_file).check_interface(p["command_interface"], s.file, s.field("command_interface"))
        except ConfigError as exc:
            raise ConfigError(exc.file, exc.field, f"{exc.message}: {drives_file}") from None
    ratio = sc.control_period / p["internal_step"]
    if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
        raise s.error("internal_step", f"{p['internal_step']} s does not divide the control period "
                                       f"{sc.control_period} s of {sc.file}")
    return p


class SimNode(ManagedNode):
    """The drives plus the arm in water, behind the drive-stack topics; a managed node
    (umm_common.lifecycle), as a ros2_control hardware interface is: configure loads and
    checks the scenario and builds the plant; activate starts the run (or resumes it);
    deactivate turns the amplifiers' output to zero: in lockstep the plant pauses, in real time
    it runs on with zero command and publishes nothing until activated again."""

    def __init__(self, **kwargs):
        super().__init__("sim_node", **kwargs)

    def configure(self) -> None:
        self.params = p = declare_parameters(self, PARAMETERS, validate_parameters)
        scenario = load_scenario(p["scenario"])
        if p["arm_urdf"]:
            scenario = replace(scenario, arm_urdf=p["arm_urdf"], arm_hydro=p["arm_hydro"])
        self.sim = Simulation(scenario, internal_step=p["internal_step"], coulomb_width=p["coulomb_width"],
                              integration_step=p["integration_step"] or None,
                              drives_file=p["drives"] or None, command_interface=p["command_interface"],
                              source=parameters_label(self))
        self.scenario = scenario
        self.sim.rehearse(scenario.initial_q)      # the kernels loaded now, not in the first periods
        self.joint_names = list(p["joint_names"] or self.sim.joint_names)
        if sorted(self.joint_names) != sorted(self.sim.joint_names):
            raise ConfigError(parameters_label(self), "sim_node.ros__parameters.joint_names",
                              f"must name the arm's joints {self.sim.joint_names}, got {self.joint_names}")
        # command entry i (joint_names order) drives arm joint _to_arm[i]
        self._to_arm = np.array([self.joint_names.index(j) for j in self.sim.joint_names])
        self.n = self.sim.n
        self.realtime = p["mode"] == "realtime"
        # counters (exposed, and on /diagnostics)
        self.rejected = 0
        self.ignored = 0
        self.timeouts = 0
        self.missed = 0
        self.published = 0               # states published
        self.unanswered = 0              # real time: states no command answered before the next one
        self.done = False
        self.done_event = threading.Event()
        self.summary_line = ""
        self.wall_time = None            # s from the start of the run to its end
        self.started = False
        self.initial_q = None if scenario.initial_q is None else np.asarray(scenario.initial_q, float)
        self._u_hold = np.zeros(self.n)
        self._last_valid = None          # wall time of the last valid command
        self._waiting_since = None       # lockstep: wall time state k was published
        self._ready_since = None
        self._timed_out = False
        self._wall_start = None
        self._was_saturated = False
        self._diag_every = max(1, int(round(p["diagnostics_period"] / self.sim.dt)))
        # real time: commands in arrival order (monotonic s, u), latency of state -> command
        self._arrivals = []
        self._lock = threading.Lock()
        self._command_event = threading.Event()   # real time: a command arrived (wakes the loop)
        self._published_at = None
        self._answered = True
        self._sent = {}                  # real time: stamp -> publish time of the states not yet answered
        self.latency = LatencyStats()
        self.jitter = LatencyStats()     # publish time - deadline
        self.wake = LatencyStats()       # real time: wake-up - deadline (the scheduler's lateness)
        self.busy = LatencyStats()       # real time: wake-up to the end of the period's work (plant, state, chain)
        self.ahead_work = LatencyStats()  # real time: integrating from a command's arrival on to the deadline
        self.miss_rate = MissRate(int(round(1.0 / self.sim.dt)))
        self._thread = None
        self._stamp0 = 0
        # publishers only after everything loaded; messages built once, fields refreshed per step
        qos = topics.state_qos()
        self.clock_pub = (self.create_publisher(Clock, topics.CLOCK, topics.clock_qos())
                          if p["publish_clock"] and not self.realtime else None)
        # every state's /clock was ~25 % of a lockstep step's deliveries in separate processes (to
        # idp, observer, controller, reference, recorder), for nodes whose computations run on
        # the states' stamps; at 100 Hz the separate-process loop ran 22 % faster (docs/sim.md)
        self._clock_every = max(1, int(round(p["clock_period"] / self.sim.dt)))
        self.clock_published = 0
        self.joint_pub = self.create_publisher(JointState, topics.JOINT_STATES, qos)
        self.drive_pub = (self.create_publisher(JointState, topics.DRIVE_STATES, qos)
                          if p["publish_drive_states"] else None)
        self.truth_pub = self.create_publisher(Float64MultiArray, topics.GROUND_TRUTH, qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        self.create_subscription(Float64MultiArray, topics.DRIVE_COMMANDS, self._on_command, qos)
        if self.initial_q is None:
            self.create_subscription(JointTrajectory, topics.REFERENCE_TRAJECTORY, self._on_reference,
                                     topics.latched_qos())
        self._truth_label = ",".join(self.sim.ground_truth_labels())
        self._start_timer = self.create_timer(0.01, self._try_start)
        if self.realtime:
            # real time: the periodic report from the executor's thread, not the loop's (building
            # and publishing it takes ~1 ms of a 1 ms period)
            self.create_timer(p["diagnostics_period"], self._report_realtime)
        self._watch_timer = None

    # ------------------------------------------------------------------ start
    def _on_reference(self, msg: JointTrajectory) -> None:
        if self.initial_q is not None:
            return
        try:
            _t, q, _qd, _qdd = messages.trajectory_to_arrays(msg, self.sim.joint_names)
        except messages.BadMessage as exc:
            self.ignored += 1
            self.get_logger().warn(f"{topics.REFERENCE_TRAJECTORY} rejected: {exc}")
            return
        self.initial_q = q[0].copy()

    # ------------------------------------------------------------------ lifecycle
    def cleanup_core(self) -> None:
        self.done = True                 # a real-time loop thread ends at its next period
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._watch_timer is not None:    # made at the start, not by configure
            self.destroy_timer(self._watch_timer)
            self._watch_timer = None

    def activate(self) -> None:
        """Start (the start timer does, once the graph is there), or resume a paused lockstep
        run: the step after the pause is taken with the zero the amplifiers held."""
        if self.started and self.realtime and not self.done:
            with self._lock:             # resume from zero: nothing from before the pause, no false timeout
                self._arrivals.clear()
                self._u_hold = np.zeros(self.n)
                self._last_valid = time.monotonic()
                self._timed_out = False
        if self.started and not self.realtime and not self.done and self._waiting_since is None:
            self._last_valid = time.monotonic()
            self._advance(np.zeros(self.n))

    def deactivate(self) -> None:
        """Amplifiers to zero: lockstep pauses (the state being answered is dropped)."""
        with self._lock:
            self._arrivals.clear()
            self._u_hold = np.zeros(self.n)
        if not self.realtime:
            self._waiting_since = None

    def _try_start(self) -> None:
        if self.started or not self.active:
            return
        if self.initial_q is None:
            self.get_logger().info(f"waiting for {topics.REFERENCE_TRAJECTORY} (the scenario gives no initial_q)",
                                   throttle_duration_sec=5.0)
            return
        ready = (self.count_publishers(self.resolve_topic_name(topics.DRIVE_COMMANDS)) >= 1
                 and self.count_subscribers(self.resolve_topic_name(topics.JOINT_STATES))
                 >= self.params["expected_subscribers"])
        now = time.monotonic()
        if not ready:
            self._ready_since = None
            return
        if self._ready_since is None:
            self._ready_since = now
        if now - self._ready_since < self.params["start_delay"]:
            return
        self._start_timer.cancel()
        self.started = True
        self.sim.start(self.initial_q)
        self._wall_start = now
        self._last_valid = now
        self.get_logger().info(f"start: scenario {self.scenario.name}, {self.sim.steps} steps of "
                               f"{self.sim.dt} s, {self.params['mode']}, "
                               f"q0 = {np.round(self.initial_q, 6).tolist()}")
        if self.realtime:
            self._thread = threading.Thread(target=self._realtime_loop, name="sim_node realtime", daemon=True)
            self._thread.start()
            return
        self._watch_timer = self.create_timer(0.01, self._watch_lockstep)
        self._waiting_since = time.monotonic()   # before publishing: the answer may come within the publish
        self._publish_state()

    # ------------------------------------------------------------------ commands
    def _on_command(self, msg: Float64MultiArray) -> None:
        arrival = time.monotonic()
        if not self.started or self.done or not self.active:
            self.ignored += 1
            return
        try:
            u = messages.float_array_to_vector(msg, self.n)[self._to_arm]
        except messages.BadMessage as exc:
            self.rejected += 1
            warn_throttled(self, "rejected", f"{topics.DRIVE_COMMANDS} rejected ({self.rejected} so far): {exc}")
            u = None
        if self.realtime:
            with self._lock:
                answers = messages.answered_stamp(msg)
                if answers is not None:          # the command says which state it answers
                    sent = self._sent.pop(answers, None)
                    if sent is not None:
                        self.latency.add(arrival - sent)
                elif not self._answered and self._published_at is not None:
                    self.latency.add(arrival - self._published_at)   # else: since the latest state
                self._answered = True
                if u is not None:
                    self._arrivals.append((arrival, u))
                    self._command_event.set()
            return
        answers = messages.answered_stamp(msg)
        if answers is not None and answers != self.sim.stamp_ns:
            # a command that says it answers another state (a late answer to a state dropped by
            # a deactivation, a duplicate): not this state's answer, so it does not step the plant
            self.ignored += 1
            warn_throttled(self, "stale", f"{topics.DRIVE_COMMANDS} for state {answers * 1e-9:.3f} s ignored: "
                                          f"waiting for the answer to {self.sim.stamp_ns * 1e-9:.3f} s")
            return
        if u is not None:
            self._u_hold = u
            self._last_valid = arrival
            self._timed_out = False
        if self._waiting_since is not None:
            # valid or not, this message answers state k: advance once with the held command
            self._advance(self._held())

    def _held(self) -> np.ndarray:
        """Lockstep: the command for the step being answered; the watchdog's 0 V (a timeout:
        counted, ERROR) when no valid command came for command_timeout, e.g. a controller that
        only sends non-finite values."""
        if time.monotonic() - self._last_valid > self.params["command_timeout"]:
            self._timeout()
            return np.zeros(self.n)
        return self._u_hold

    def _watch_lockstep(self) -> None:
        if self.done or self._waiting_since is None or not self.active:
            return
        if time.monotonic() - self._waiting_since > self.params["command_timeout"]:
            self._timeout()
            self._advance(self._u_hold)

    def _timeout(self) -> None:
        self.timeouts += 1
        self._u_hold = np.zeros(self.n)
        if not self._timed_out:
            self._timed_out = True
            self.get_logger().error(f"no valid {topics.DRIVE_COMMANDS} for {self.params['command_timeout']} s at "
                                    f"t = {self.sim.k * self.sim.dt:.3f} s: applying 0 V")
        self._diagnose(force_level=diagnostics.ERROR,
                       text=f"no valid {topics.DRIVE_COMMANDS} within {self.params['command_timeout']} s: 0 V applied")

    # ------------------------------------------------------------------ lockstep stepping
    def _advance(self, u) -> None:
        self._waiting_since = None
        try:
            self.sim.step(u)
        except FloatingPointError as exc:
            return self._diverged(exc)
        if self.sim.finished:
            self._publish_state()
            self._finish()
        else:
            # waiting before publishing: with intra-process delivery the command comes back
            # within the publish call
            self._waiting_since = time.monotonic()
            self._publish_state()

    def _diverged(self, exc) -> None:
        self.get_logger().error(str(exc))
        self._diagnose(force_level=diagnostics.ERROR, text=str(exc))
        self._finish(exit_code=1)

    # ------------------------------------------------------------------ real-time stepping
    def _schedule(self, arrivals, t_from: float, start: int, total: int) -> list:
        """The piecewise-constant command from internal step ``start`` to ``total`` of the
        period that began at wall time ``t_from`` (steps may run into the next periods): each
        command from the internal step at which it arrived (sample and hold), zero from
        ``command_timeout`` after the last valid one (the watchdog). Returns [(steps, u), ...]
        and the step at which the last arrival took effect."""
        h = self.sim.plant.h
        schedule = []
        step = start
        u = self._u_hold
        for t_arr, u_new in arrivals:
            j = min(total, max(step, int(np.ceil((t_arr - t_from) / h - 1e-9))))
            if j > step:
                schedule.append((j - step, self._watchdog(u, t_from + step * h)))
                step = j
            u = u_new
            self._last_valid = t_arr
        last = step
        if step < total:
            schedule.append((total - step, self._watchdog(u, t_from + step * h)))
        self._u_hold = u
        return schedule, last

    def _take_arrivals(self, before: float | None = None) -> list:
        """The commands that arrived (before wall time ``before``; the later ones stay for the
        next period), in arrival order."""
        with self._lock:
            if before is None:
                arrivals, self._arrivals = self._arrivals, []
            else:
                cut = next((i for i, (t, _u) in enumerate(self._arrivals) if t >= before), len(self._arrivals))
                arrivals, self._arrivals = self._arrivals[:cut], self._arrivals[cut:]
            self._command_event.clear()
        return arrivals

    def _watchdog(self, u, t: float) -> np.ndarray:
        if t - self._last_valid > self.params["command_timeout"]:
            if not self._timed_out:
                self._timeout()
            return np.zeros(self.n)
        self._timed_out = False
        return u

    def _realtime_loop(self) -> None:
        """The plant against the wall clock: absolute deadlines t0 + k dt (no drift). A drive
        samples its state at the deadline, so the state is integrated ahead of it: a command
        that arrives in period k is applied from its arrival (the past up to it integrated at
        once with the command held before) and the plant is integrated on to t_k+1 with it; a
        later command in the same period takes that back (snapshot) and goes on from its own
        arrival. At the deadline the state is ready and published at once. Late wake-ups
        integrate every elapsed period and count the extra ones as missed."""
        # (the start-up heap was frozen at activation: ManagedNode, timing.freeze_startup_heap)
        sim = self.sim
        dt = sim.dt
        ratio = sim.steps_per_period
        t0 = time.monotonic()
        self._stamp0 = self.get_clock().now().nanoseconds
        self._last_valid = t0
        self._publish_state(deadline=t0)
        h = sim.plant.h
        k = 0
        while not self.done and rclpy_ok(self.context):
            t_k = t0 + k * dt
            deadline = t_k + dt
            ahead = None          # snapshot at the last arrival, before integrating on to the deadline
            with self._lock:
                if self._arrivals:              # left from the last period: taken at once
                    self._command_event.set()
            while True:
                pause = deadline - time.monotonic()
                if pause <= 0.0 or self.done:
                    break
                if not self._command_event.wait(pause):
                    continue
                # a command in the period's last internal step acts from the next period on
                arrivals = self._take_arrivals(before=deadline - h)
                if not arrivals or not self.active:
                    continue
                t_work = time.monotonic()
                if ahead is not None:
                    sim.restore(ahead[0])
                    self._u_hold, self._last_valid = ahead[1:]
                start = sim.substep
                schedule, last = self._schedule(arrivals, t_k, start, ratio)
                try:
                    done = start
                    for nsteps, u in schedule:       # up to the last arrival: for good
                        m = min(nsteps, last - done)
                        if m <= 0:
                            break
                        sim.advance_steps(m, u)
                        done += m
                    ahead = (sim.snapshot(), self._u_hold, self._last_valid)
                    sim.advance_steps(ratio - sim.substep, self._watchdog(self._u_hold, t_k + last * h))
                except FloatingPointError as exc:
                    return self._diverged(exc)
                self.ahead_work.add(time.monotonic() - t_work)
            if self.done:
                break
            now = time.monotonic()
            self.wake.add(now - deadline)
            periods = max(1, min(int((now - t0) / dt) - k, sim.steps - k))
            self.missed += periods - 1
            active = self.active
            try:
                if not active:
                    if ahead is not None:
                        sim.restore(ahead[0])
                    sim.advance_steps(periods * ratio - sim.substep, np.zeros(self.n))
                elif periods > 1 or sim.k == k:
                    # late, or no command in the period: integrate what is left from where the
                    # committed state stands (the ahead part is redone with the later arrivals)
                    if ahead is not None:
                        sim.restore(ahead[0])
                        self._u_hold, self._last_valid = ahead[1:]
                    start = sim.substep
                    # commands after the last deadline (a late wake-up) act from the next period
                    late = self._take_arrivals(before=t_k + periods * dt - h)
                    schedule, _last = self._schedule(late, t_k, start, periods * ratio)
                    for nsteps, u in schedule:
                        sim.advance_steps(nsteps, u)
            except FloatingPointError as exc:
                return self._diverged(exc)
            k += periods
            self.miss_rate.add(k, periods - 1)
            if active:
                self._publish_state(deadline=t0 + k * dt)
            self.busy.add(time.monotonic() - now)
            if sim.finished:
                self._finish()

    # ------------------------------------------------------------------ outputs
    def _publish_state(self, deadline: float | None = None) -> None:
        if self.realtime:
            stamp = self._stamp0 + self.sim.k * self.sim.dt_ns
        else:
            stamp = self.sim.stamp_ns
        m = self.sim.measurement()
        ros_stamp = messages.ns_to_stamp(stamp)
        if self.clock_pub is not None and (self.sim.k % self._clock_every == 0 or self.sim.finished):
            self.clock_pub.publish(Clock(clock=ros_stamp))
            self.clock_published += 1
        js = messages.arrays_to_joint_state(stamp, self.sim.joint_names, m["q"], m["qd"], m["joint_effort"])
        if self.realtime:
            with self._lock:
                self._published_at = time.monotonic()
                if not self._answered:
                    self.unanswered += 1
                self._answered = False
                self._sent[stamp] = self._published_at
                if len(self._sent) > 2000:      # states never answered: forget the oldest
                    for s in sorted(self._sent)[:-1000]:
                        del self._sent[s]
            self.jitter.add(self._published_at - deadline)
            self.joint_pub.publish(js)          # the state first: nothing else on the state-to-command path
            self._publish_side(stamp, m)
        else:
            # lockstep: everything of this state before its /joint_states publish. Composed
            # (intra-process delivery) that publish runs the chain, and with it the plant's next
            # steps, before it returns
            self._publish_side(stamp, m)
            self.joint_pub.publish(js)
        self.published += 1

    def _publish_side(self, stamp: int, m: dict) -> None:
        """The state's /drive_states and /sim/ground_truth, then its saturation warning and
        diagnostics (periodic in lockstep; at once when a drive enters saturation)."""
        if self.drive_pub is not None:
            self.drive_pub.publish(messages.arrays_to_joint_state(stamp, self.sim.joint_names, m["alpha"],
                                                                  m["alpha_dot"], m["rotor_effort"]))
        self.truth_pub.publish(messages.float_array(self.sim.ground_truth(), self._truth_label))
        saturated = bool(self.sim.saturated.any())
        if saturated:
            joints = [j for j, s in zip(self.sim.joint_names, self.sim.saturated) if s]
            warn_throttled(self, "saturation", f"saturation at t = {self.sim.k * self.sim.dt:.3f} s on {joints}")
        if (self.sim.k % self._diag_every == 0 and not self.realtime) or (saturated and not self._was_saturated):
            self._diagnose()   # periodically, and at once when a drive enters saturation
        self._was_saturated = saturated

    def counters(self) -> dict:
        s = self.sim.summary()
        c = {"steps": s["steps"], "published": self.published, "rejected": self.rejected, "timeouts": self.timeouts,
             "ignored": self.ignored,
             "voltage_saturations": s["voltage_saturations"], "current_saturations": s["current_saturations"],
             "max_abs_u": round(s["max_abs_u"], 6), "command_interface": self.params["command_interface"],
             "active": self.active}
        if self.realtime:
            c.update({"missed_periods": self.missed, "missed_last_s": round(self.miss_rate.fraction, 6),
                      "unanswered_states": self.unanswered, **self.latency.fields_ms("latency", (50.0, 99.0, 99.9)),
                      "publish_jitter_p99_ms": round(1e3 * self.jitter.percentiles()["p99"], 4),
                      **self.wake.fields_ms("wake_late"), **self.busy.fields_ms("period_busy"),
                      **self.ahead_work.fields_ms("ahead_work")})
        return c

    def _report_realtime(self) -> None:
        if self.started and not self.done and self.active:
            self._diagnose()

    def _diagnose(self, force_level=None, text="") -> None:
        c = self.counters()
        if force_level is not None:
            level = force_level
        elif np.any(self.sim.saturated):
            level = diagnostics.WARN
            text = "saturation on " + ", ".join(j for j, s in zip(self.sim.joint_names, self.sim.saturated) if s)
        elif self.realtime and self.miss_rate.fraction > 0.01:
            level = diagnostics.WARN
            text = f"{100 * self.miss_rate.fraction:.1f} % of the last second's periods missed"
        elif self.rejected:
            level, text = diagnostics.WARN, f"{self.rejected} commands rejected"
        else:
            level, text = diagnostics.OK, "ok"
        st = diagnostics.diagnostic_status(diagnostics.status_prefix(self), "drives", level, text, "umm_sim", c)
        stamp = self._stamp0 + self.sim.stamp_ns if self.realtime else self.sim.stamp_ns
        self.diag_pub.publish(diagnostics.diagnostic_array(stamp, [st]))

    def _finish(self, exit_code: int = 0) -> None:
        wall = self.wall_time = time.monotonic() - self._wall_start
        c = self.counters()
        sim_time = self.sim.k * self.sim.dt
        status = "done" if exit_code == 0 else "FAILED"
        extra = ""
        if self.realtime:
            lat = self.latency.percentiles(whole_run=True)
            extra = (f" missed_periods={self.missed} latency_p50={1e3 * lat['p50']:.3f}ms "
                     f"latency_p99={1e3 * lat['p99']:.3f}ms latency_p99.9={1e3 * lat['p99.9']:.3f}ms "
                     f"latency_max={1e3 * self.latency.max:.3f}ms"
                     f" wake_late_p99={1e3 * self.wake.percentiles(whole_run=True)['p99']:.3f}ms"
                     f" wake_late_max={1e3 * self.wake.max:.3f}ms"
                     f" period_busy_p50={1e3 * self.busy.percentiles(whole_run=True)['p50']:.3f}ms"
                     f" period_busy_p99={1e3 * self.busy.percentiles(whole_run=True)['p99']:.3f}ms"
                     f" period_busy_max={1e3 * self.busy.max:.3f}ms")
        self.summary_line = (f"sim_node: {self.scenario.name} {status}: steps={c['steps']} rejected={c['rejected']} "
                             f"timeouts={c['timeouts']} voltage_saturations={c['voltage_saturations']} "
                             f"current_saturations={c['current_saturations']} max|u|={c['max_abs_u']:.4g} "
                             f"{COMMAND_UNITS[self.params['command_interface']]} "
                             f"wall={wall:.3f} s real_time_factor={sim_time / max(wall, 1e-9):.3g}{extra}"
                             + (f" clock={self.clock_published}" if self.clock_pub is not None else ""))
        print(self.summary_line, flush=True)
        if exit_code == 0:
            self._diagnose()
        if self._watch_timer is not None:
            self._watch_timer.cancel()
        self.done = True
        self.exit_code = exit_code
        self.done_event.set()


def rclpy_ok(context) -> bool:
    return context.ok()


def main(args=None) -> int:
    return run_node(SimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
