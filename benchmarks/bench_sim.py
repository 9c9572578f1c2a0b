#!/usr/bin/env python3
"""umm_sim benchmark: plant speed and accuracy, and the sim node's real-time factor.

    python benchmarks/bench_sim.py [--scenario config/scenarios/paper_sine.yaml] [--repeats 3]

1. Plant alone (no ROS) on the scenario's run (paper arm with the plant's x1.2 hydrodynamics
   and the t = 2 s friction fault), driven by a joint PD (kP = 10 V/rad, kD = 0.4 V s/rad, the
   paper's TACD gains without the integral) on the joint reference of the scenario's tool
   path (umm_controller IK): internal steps per second, real-time factor, and the largest
   joint-angle difference against the same run at a 1e-5 s step (10x finer than the default).
2. sim_node alone in lockstep against an instant responder node (same process, one
   executor): the responder latches the joint reference on /reference_trajectory (the start
   point) and answers every /joint_states with a zero command at once.
Medians of ``--repeats`` runs. Prints a table.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), ".."))
for pkg in ("umm_dynamics", "umm_controller", "umm_sim"):
    sys.path.insert(0, os.path.join(ROOT, "src", pkg))
os.environ.setdefault("UMM_ROOT", ROOT)

from umm_dynamics import load_arm  # noqa: E402
from umm_scenario.scenario import load_scenario  # noqa: E402
from umm_sim.plant import COULOMB_WIDTH, INTERNAL_STEP  # noqa: E402
from umm_sim.simulation import Simulation  # noqa: E402

KP, KD = 10.0, 0.4
FINE_STEP = 1e-5


def joint_reference(scenario):
    from umm_controller.ik import joint_reference as ik_reference
    from umm_controller.paths import tool_path
    arm = load_arm(scenario.arm_urdf, scenario.arm_hydro)
    return ik_reference(arm, tool_path(scenario.path, scenario.file), scenario.duration)


def plant_run(scenario, ref, h, width=COULOMB_WIDTH, integration_step=None, arrival=None):
    """(q trajectory, wall s of the stepping) of the PD-driven run at internal step h.
    ``arrival`` (fraction of the period, real time): each command acts from there, the previous
    one before it; ``integration_step``: the real-time RK4 step bound (Plant)."""
    sim = Simulation(scenario, internal_step=h, coulomb_width=width, integration_step=integration_step)
    sim.start(ref.q[0])
    qs = [sim.plant.q]
    ratio = sim.steps_per_period
    j = None if arrival is None else int(round(arrival * ratio))
    u_prev = np.zeros(sim.n)
    t0 = time.perf_counter()
    while not sim.finished:
        q_ref, qd_ref, _ = ref.sample(sim.k * sim.dt)
        u = KP * (q_ref - sim.plant.q) + KD * (qd_ref - sim.plant.qd)
        sim.step_held([(ratio, u)] if j is None else [(j, u_prev), (ratio - j, u)])
        u_prev = u
        qs.append(sim.plant.q)
    return np.array(qs), time.perf_counter() - t0


def node_rtf(scenario_path, ref, h, repeats):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import JointTrajectory
    from umm_common import messages
    from umm_common.topics import latched_qos as reference_qos
    from umm_sim.sim_node import SimNode

    rtfs = []
    for _ in range(repeats):
        ctx = rclpy.Context()
        rclpy.init(context=ctx, domain_id=29)
        try:
            sim = SimNode(context=ctx, parameter_overrides=[Parameter("scenario", value=scenario_path),
                                                           Parameter("internal_step", value=h),
                                                           Parameter("start_delay", value=0.1)])
            peer = rclpy.create_node("instant_responder", context=ctx)
            pub = peer.create_publisher(Float64MultiArray, "/drive_commands", 10)
            zero = messages.float_array(np.zeros(sim.n))
            peer.create_subscription(JointState, "/joint_states", lambda _m: pub.publish(zero), 10)
            latched = peer.create_publisher(JointTrajectory, "/reference_trajectory", reference_qos())
            latched.publish(messages.reference_to_msg(ref))     # the start point, as reference_node gives it
            ex = SingleThreadedExecutor(context=ctx)
            ex.add_node(sim)
            ex.add_node(peer)
            t_start = None
            while not sim.done:
                ex.spin_once(timeout_sec=0.05)
                if t_start is None and sim.started:
                    t_start = time.perf_counter()
            wall = time.perf_counter() - t_start
            rtfs.append(sim.sim.steps * sim.sim.dt / wall)
            sim.destroy_node()
            peer.destroy_node()
            ex.shutdown()
        finally:
            rclpy.try_shutdown(context=ctx)
    return statistics.median(rtfs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default=os.path.join(ROOT, "config", "scenarios", "paper_sine.yaml"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", default="1e-4,2e-4,5e-4,1e-3", help="internal steps to measure (s)")
    ap.add_argument("--no-node", action="store_true", help="skip the sim_node measurement")
    a = ap.parse_args()
    sc = load_scenario(a.scenario)
    ref = joint_reference(sc)
    sim_time = sc.steps * sc.control_period
    plant_run(sc, ref, sc.control_period)            # compile / load the numba cache
    fine, _ = plant_run(sc, ref, FINE_STEP)
    print(f"scenario {sc.name}: {sim_time} s, control period {sc.control_period} s, PD kP={KP} kD={KD} "
          f"on the IK joint reference, coulomb_width={COULOMB_WIDTH} rad/s, reference step {FINE_STEP} s", flush=True)
    print(f"{'internal step s':>16} {'steps/s':>10} {'plant RTF':>10} {'max |dq| rad':>13}")
    for h in (float(x) for x in a.steps.split(",")):
        walls, q = [], None
        for _ in range(a.repeats):
            q, w = plant_run(sc, ref, h)
            walls.append(w)
        wall = statistics.median(walls)
        mark = "  (default)" if h == INTERNAL_STEP else ""
        print(f"{h:>16.1e} {sim_time / h / wall:>10.0f} {sim_time / wall:>10.2f} "
              f"{np.max(np.abs(q - fine)):>13.2e}{mark}", flush=True)
    # real time: each command acts 0.3 of a period after its state (a split span), the 1e-4 s
    # command grid integrated with RK4 steps of at most integration_step (sim_node's parameter)
    fine_rt, _ = plant_run(sc, ref, FINE_STEP, arrival=0.3)
    print(f"real time (each command from 0.3 of the period on), against the same at {FINE_STEP} s:")
    print(f"{'integration step s':>19} {'spans/s':>10} {'plant RTF':>10} {'max |dq| rad':>13}")
    for hi in (None, 2.5e-4, 5e-4, 1e-3):
        walls, q = [], None
        for _ in range(a.repeats):
            q, w = plant_run(sc, ref, INTERNAL_STEP, integration_step=hi, arrival=0.3)
            walls.append(w)
        wall = statistics.median(walls)
        label = f"{hi:.1e}" if hi is not None else f"{INTERNAL_STEP:.1e} (grid)"
        print(f"{label:>19} {2 * sc.steps / wall:>10.0f} {sim_time / wall:>10.2f} "
              f"{np.max(np.abs(q - fine_rt)):>13.2e}", flush=True)
    if not a.no_node:
        rtf = node_rtf(a.scenario, ref, INTERNAL_STEP, a.repeats)
        print(f"sim_node lockstep vs instant responder (internal step {INTERNAL_STEP} s): real-time factor {rtf:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
