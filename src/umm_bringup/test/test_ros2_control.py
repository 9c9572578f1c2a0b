"""umm on a drive stack shaped like ros2_control (ros2_control_standin.py): only /joint_states
(position, velocity, effort = the measured current in A), commands on
/forward_command_controller/commands in current mode, no /drive_states, no /sim/ground_truth,
no /clock, the plant on the wall clock. umm's nodes get there with parameters and remaps only
(docs/ros2_control.md). The loop must close on the paper circle within 2x the tool error of
the lockstep voltage-interface run of the same mode."""
import json
import os
import subprocess
import sys
import time

import numpy as np
import rclpy
import yaml

from umm_bringup import analysis, launcher, report
from umm_bringup.composition import IntraProcess
from umm_bringup.inprocess import parameters, run_in_process
from umm_bringup.registry import node_class
from umm_common.runtime import make_executor
from umm_dynamics import load_arm

from ros2_control_standin import COMMANDS

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
CIRCLE = os.path.join(ROOT, "config/scenarios/paper_circle.yaml")
MODE = "acd_observer"
CYCLE = 0.001       # s: the controller_manager's update rate, 1 kHz (the scenario's period)
BROADCAST = 2       # joint_state_broadcaster at 500 Hz: the control nodes run at 2 ms, what one
                    # Python process holds in real time on 2 shared cores (docs/performance.md)
DOMAIN = 59
STANDIN = os.path.join(os.path.dirname(os.path.abspath(__file__)), "ros2_control_standin.py")


def _files(tmp_path):
    """The drives file of this stack (effort = current, as the amplifier reports it) and the
    circle, files absolute."""
    drives = yaml.safe_load(open(os.path.join(ROOT, "config/paper_drives.yaml")))
    drives["defaults"]["joint_state_effort"] = "current"
    drives_file = tmp_path / "current_mode_drives.yaml"
    drives_file.write_text(yaml.safe_dump(drives))
    sc = yaml.safe_load(open(CIRCLE))
    sc["arm"] = {k: os.path.join(ROOT, v) for k, v in sc["arm"].items()}
    sc["drives"] = str(drives_file)
    sc["control_period"] = CYCLE
    scenario = tmp_path / "circle.yaml"
    scenario.write_text(yaml.safe_dump(sc))
    return str(scenario), str(drives_file)


#: a run whose stand-in missed more of its cycles says more about the machine's load at that
#: moment than about the loop (4-5 % here as a rule; one CI run had 14 %, 7.3 mm): run again
TOO_LOADED = 0.10


def test_ros2_control_stack_in_current_mode_closes_the_loop(tmp_path):
    scenario, drives_file = _files(tmp_path)
    # the reference: the lockstep voltage run of the same mode on the shipped circle (1 ms)
    lock = run_in_process(CIRCLE, MODE, run_dir=str(tmp_path / "lockstep"), domain_id=58)
    reference_max = analysis.error_stats(report.read_bag(lock.bag))["max_mm"]
    cycles = yaml.safe_load(open(CIRCLE))["duration"] / CYCLE
    runs = []
    for attempt in range(3):
        runs.append(_closed_loop(tmp_path / f"run{attempt}", scenario, drives_file))
        if runs[-1]["missed"] <= TOO_LOADED * cycles:
            break
    got = min(runs, key=lambda r: r["missed"])      # the least loaded run is the one judged
    # within 2x the lockstep maximum: on this 2-core VM the stand-in (its own process, 1 kHz
    # hardware cycle) misses 4-5 % of its periods, and the maximum of single runs spread over
    # 2.8-4.5 mm in this round's runs (1.5x failed twice in twenty); an open loop is metres off
    assert got["max_mm"] <= 2.0 * reference_max, (got, reference_max)
    print(f"ros2_control stand-in, current mode, {CYCLE * BROADCAST * 1e3:g} ms real time: max {got['max_mm']:.2f} mm; "
          f"lockstep voltage {reference_max:.2f} mm ({len(runs)} run(s), {got['missed']} cycles missed)")


def _closed_loop(run_dir, scenario, drives_file) -> dict:
    """The umm stack against the stand-in, once: the tool error max (mm, from the measured joints)
    and the stand-in's missed cycles."""
    run_dir.mkdir()
    # the stack: every umm node but the simulator and the recorder, re-pointed by parameters
    # and remaps only
    specs, sc = launcher.plan(scenario, MODE, "/tmp/umm_ros2_control_unused",
                              extra=["controller_node:command_interface:=current",
                                     "sim_node:command_interface:=current",
                                     "controller_node:timing:=realtime", "observer_node:timing:=realtime",
                                     "idp_node:timing:=realtime",
                                     # a command acts at the next 1 ms cycle: on average half of it later
                                     "controller_node:command_transport:=0.0005"]
                              + [f"{n}:use_sim_time:=false" for n in ("idp_node", "observer_node",
                                                                     "controller_node", "reference_node")])
    specs = [s for s in specs if s.name not in ("sim_node", "recorder_node")]
    remaps = {"controller_node": ["-r", f"drive_commands:={COMMANDS}"]}
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx, domain_id=DOMAIN)
    nodes = {}
    ex = None
    try:
        for s in specs:
            nodes[s.name] = node_class(s.name)(context=ctx, parameter_overrides=parameters(s),
                                               cli_args=["--ros-args"] + remaps.get(s.name, []))
        arm = load_arm(sc.arm_urdf, sc.arm_hydro)
        ctrl = nodes["controller_node"]
        ex = make_executor("events", ctx)
        for n in nodes.values():
            ex.add_node(n)
        end = time.monotonic() + 30
        while ctrl.reference.reference is None and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert ctrl.reference.reference is not None, "no reference"
        q0 = ctrl.reference.reference.q[0]      # the arm starts on the path's first point
        # the control nodes among themselves by call, as the composed deployment runs them
        IntraProcess([nodes[k] for k in ("idp_node", "observer_node", "controller_node")], host=ctrl).wire()
        out = run_dir / "standin.json"
        proc = subprocess.Popen([sys.executable, STANDIN, "--scenario", scenario, "--drives", drives_file,
                                 "--q0", ",".join(repr(float(x)) for x in q0), "--out", str(out),
                                 "--broadcast-every", str(BROADCAST)],
                                env=dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN)))
        try:
            end = time.monotonic() + 150
            while proc.poll() is None and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.wait() == 0
        res = json.loads(out.read_text())
        assert res["done"]
        states = [(s, np.array(q)) for s, q in zip(res["stamps"], res["q"])]
        print(f"stand-in: {len(states)} states, {res['missed']} periods missed, {res['commands']} commands, "
              f"SCHED_FIFO {res['realtime_priority']}")
        assert res["bad"] == 0 and res["commands"] > 0.5 * len(states)
        # tool error from the measured joints alone: forward kinematics against the reference
        stamps = np.array([s for s, _ in states])
        t = (stamps - stamps[0]) * 1e-9
        err = []
        for stamp, q in states:
            qs = ctrl.reference.reference.sample(ctrl.reference.time(stamp))[0]
            err.append(np.linalg.norm(arm.tool_position(q) - arm.tool_position(qs)))
        err = np.array(err)[t >= analysis.SKIP]
        # the observers worked from /joint_states' effort in amperes (joint_state_effort: current)
        assert nodes["observer_node"].published > 0.5 * len(states)
        return {"max_mm": 1e3 * float(err.max()), "missed": int(res["missed"])}
    finally:
        if ex is not None:
            ex.shutdown()
        for n in list(nodes.values()):
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
