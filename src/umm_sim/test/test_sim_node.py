"""sim_node in-process, driven through the topics only by a tiny PD "controller" node."""
import os
import time

import numpy as np
import rclpy
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import JointTrajectory

from umm_dynamics import load_arm
from umm_common import diagnostics, messages
from umm_common.topics import latched_qos
from umm_dynamics.trajectory import JointReference
from umm_sim.sim_node import SimNode, main

from conftest import ROOT

Q0 = [0.3, 0.5, -0.8]


def write_scenario(tmp_path, name="short", duration=0.2, initial_q=Q0, sensors=None, events=None):
    with open(os.path.join(ROOT, "config", "scenarios", "paper_circle.yaml")) as f:
        data = yaml.safe_load(f)
    data["name"] = name
    data["duration"] = duration
    data["plant"]["initial_q"] = initial_q
    data["events"] = (events if events is not None
                      else [{"time": 0.1, "joints": "all", "scale": {"kv": 1.2, "Mfr": 1.2}}])
    if sensors is not None:
        data["sensors"] = sensors
    for k in ("urdf", "hydro"):
        data["arm"][k] = os.path.join(ROOT, data["arm"][k])
    data["drives"] = os.path.join(ROOT, data["drives"])
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


class PdController:
    """Topics only: /joint_states in, one /drive_commands out per state (PD to q0 + 0.2 sin 10 t).
    ``misbehave(k)`` may return "bad" (wrong-length command) or "silent" (no answer)."""

    def __init__(self, ctx, joint_names, misbehave=None):
        self.node = rclpy.create_node("test_controller", context=ctx)
        self.names = joint_names
        self.misbehave = misbehave or (lambda k: None)
        self.states = []
        self.pub = self.node.create_publisher(Float64MultiArray, "/drive_commands", 10)
        self.node.create_subscription(JointState, "/joint_states", self.on_state, 1000)
        self.diags = []
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, 10)

    def on_state(self, msg):
        self.states.append(msg)
        k = len(self.states) - 1
        stamp, a = messages.joint_state_to_arrays(msg, self.names, ("position", "velocity"))
        t = stamp * 1e-9
        qs = np.array(Q0) + 0.2 * np.sin(10.0 * t)
        u = 20.0 * (qs - a["position"]) - 2.0 * a["velocity"]
        what = self.misbehave(k)
        if what == "silent":
            return
        if what == "bad":
            u = u[:2]
        if what == "slow":          # an artificially slowed controller: 3 ms per answer
            time.sleep(0.003)
        if what == "stale":         # first a late answer to the previous state, then the right one
            self.pub.publish(messages.float_array(u, messages.command_label(stamp - 1_000_000)))
        if what == "nan":           # a controller that only sends non-finite commands, slowly
            time.sleep(0.005)
            u = np.full_like(u, np.nan)
        self.pub.publish(messages.float_array(u, messages.command_label(stamp)))


def run(tmp_path, scenario, domain, misbehave=None, reference=None, extra_params=()):
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        sim = SimNode(context=ctx, parameter_overrides=[Parameter("scenario", value=scenario),
                                                       Parameter("start_delay", value=0.05), *extra_params])
        ctl = PdController(ctx, sim.joint_names, misbehave)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(sim)
        ex.add_node(ctl.node)
        if reference is not None:
            latched = ctl.node.create_publisher(JointTrajectory, "/reference_trajectory", latched_qos())
            latched.publish(messages.reference_to_msg(reference))
        end = time.monotonic() + 60.0
        while not sim.done and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        # deliver what is still in flight: on a loaded machine the executor may be tens of
        # callbacks behind a real-time run (20 spins left the last 14 states of one CI run)
        for _ in range(300):
            ex.spin_once(timeout_sec=0.005)
        assert sim.done, "sim_node did not finish"
        result = {"states": ctl.states, "counters": sim.counters(), "diags": ctl.diags,
                  "summary": sim.summary_line, "exit_code": sim.exit_code, "q0": sim.initial_q}
        sim.destroy_node()
        ctl.node.destroy_node()
        ex.shutdown()
        return result
    finally:
        rclpy.try_shutdown(context=ctx)


def as_tuples(states):
    return [(messages.stamp_to_ns(m.header.stamp), tuple(m.position), tuple(m.velocity), tuple(m.effort))
            for m in states]


def test_two_runs_are_bit_identical(tmp_path):
    sensors = {"seed": 7, "noise": {"position": 1e-5, "velocity": 1e-3, "current": 1e-3}, "encoder_counts": 2 ** 20}
    scenario = write_scenario(tmp_path, sensors=sensors)
    a = run(tmp_path, scenario, 21)
    b = run(tmp_path, scenario, 21)
    assert len(a["states"]) == 201 and a["exit_code"] == 0
    assert [s[0] for s in as_tuples(a["states"])] == [k * 1_000_000 for k in range(201)]
    assert as_tuples(a["states"]) == as_tuples(b["states"])
    c = a["counters"]
    assert c["steps"] == 200 and c["rejected"] == 0 and c["timeouts"] == 0
    assert "steps=200" in a["summary"] and "real_time_factor=" in a["summary"]
    # the PD moved the arm: not a trivially identical pair of rest states
    q = np.array([m.position for m in a["states"]])
    assert np.ptp(q[:, 1]) > 0.01


def test_rejected_and_missing_commands(tmp_path):
    scenario = write_scenario(tmp_path, name="faulty", duration=0.05, initial_q=None, events=[])
    arm = load_arm(os.path.join(ROOT, "config/paper_arm.urdf"), os.path.join(ROOT, "config/paper_arm_hydro.yaml"))
    t = np.linspace(0.0, 0.05, 51)
    qref = np.outer(np.ones_like(t), [0.1, 0.7, -1.1])
    ref = JointReference(arm.joint_names, t, qref, np.zeros_like(qref), np.zeros_like(qref))
    misbehave = {10: "bad", 11: "bad", 30: "silent"}.get
    r = run(tmp_path, scenario, 22, misbehave=misbehave, reference=ref,
            extra_params=[Parameter("command_timeout", value=1.0)])
    np.testing.assert_allclose(r["q0"], [0.1, 0.7, -1.1])
    states = as_tuples(r["states"])
    # every state exactly once: a rejected message answers its step once, a timeout advances once
    assert [s[0] for s in states] == [k * 1_000_000 for k in range(51)]
    np.testing.assert_allclose(states[0][1], [0.1, 0.7, -1.1], atol=0.0)
    c = r["counters"]
    assert c["rejected"] == 2 and c["timeouts"] == 1 and c["steps"] == 50
    levels = [st.level for d in r["diags"] for st in d.status if st.name == "sim_node: drives"]
    assert diagnostics.ERROR in levels


def test_lockstep_ignores_a_command_labelled_for_another_state(tmp_path):
    """A command whose label names another state does not step the plant: with a late answer to
    the previous state before each right one, the run is the same states as without them."""
    scenario = write_scenario(tmp_path, name="stale", duration=0.03, events=[])
    clean = run(tmp_path, scenario, 24)
    r = run(tmp_path, scenario, 24, misbehave=lambda k: "stale" if 5 <= k < 15 else None)
    assert as_tuples(r["states"]) == as_tuples(clean["states"])
    assert r["counters"]["ignored"] == clean["counters"]["ignored"] + 10 and r["counters"]["steps"] == 30


def test_realtime_accounts_for_a_slow_controller(tmp_path):
    """Real time against a controller that takes 3 ms per answer (period 1 ms): the simulator
    does not wait, measures the state-to-command latency (>= the 3 ms by construction), counts
    the states no command answered before the next one, and still ends the run on time."""
    scenario = write_scenario(tmp_path, name="slow", duration=0.2, events=[])
    r = run(tmp_path, scenario, 25, misbehave=lambda k: "slow",
            extra_params=[Parameter("mode", value="realtime")])
    c = r["counters"]
    assert r["exit_code"] == 0 and c["steps"] == 200 and c["timeouts"] == 0
    assert c["latency_p50_ms"] >= 3.0 and c["latency_max_ms"] >= 3.0
    assert c["unanswered_states"] > 0, c
    assert c["published"] + c["missed_periods"] == 201


def test_nan_only_commands_trip_the_watchdog_in_lockstep(tmp_path):
    """Issue 12 item 7: non-finite commands are rejected; once no valid command came for
    command_timeout the watchdog applies 0 V, counts a timeout per step and reports ERROR."""
    scenario = write_scenario(tmp_path, name="nan", duration=0.08, events=[])
    r = run(tmp_path, scenario, 24, misbehave=lambda k: "nan" if k >= 3 else None,
            extra_params=[Parameter("command_timeout", value=0.05)])
    c = r["counters"]
    assert c["steps"] == 80 and c["rejected"] == 77           # the answers to states 3..79
    assert c["timeouts"] > 0                                  # the watchdog took over ...
    levels = [st.level for d in r["diags"] for st in d.status if st.name == "sim_node: drives"]
    assert diagnostics.ERROR in levels                        # ... and said so


def test_bad_scenario_exits_2_before_publishing(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nduration: -1.0\n")
    rc = main(["sim_node", "--ros-args", "-p", f"scenario:={bad}"])
    assert rc == 2
    err = capsys.readouterr().err
    assert str(bad) in err and "duration" in err and "must be > 0" in err


def test_realtime_runs_on_the_wall_clock(tmp_path):
    """mode realtime: states on a 1 ms grid of wall-clock stamps (a late wake-up skips
    periods, counted), the whole run in about its duration, latency measured."""
    scenario = write_scenario(tmp_path, name="free", duration=0.2, events=[])
    wall0 = time.time_ns()
    t0 = time.monotonic()
    r = run(tmp_path, scenario, 23, extra_params=[Parameter("mode", value="realtime")])
    stamps = [s[0] for s in as_tuples(r["states"])]
    c = r["counters"]
    assert c["steps"] == 200 and r["exit_code"] == 0
    assert stamps[0] >= wall0 and stamps[0] - wall0 < 30e9          # wall time, not sim time
    steps = np.diff(stamps)
    assert np.all(steps > 0) and np.all(steps % 1_000_000 == 0)       # the period grid
    # every period either published or counted as missed (the test's own subscriber, depth 10,
    # may lose some on a loaded machine: the simulator's count is the reference)
    assert c["published"] + c["missed_periods"] == 201 and len(stamps) <= c["published"]
    assert (stamps[-1] - stamps[0]) == 200 * 1_000_000
    assert time.monotonic() - t0 < 30.0
    assert c["latency_p50_ms"] > 0.0 and "latency_p99=" in r["summary"]
