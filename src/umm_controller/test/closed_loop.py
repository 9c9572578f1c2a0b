"""Test/tuning helper: the paper's closed loop without ROS, in lockstep at the control period.

The plant is umm_sim's (``umm_sim.simulation.Simulation``, the same code sim_node runs); this
helper plays idp_node (P = arm.inverse_dynamics(q, qd, qdd*(t))), observer_node and
controller_node in-process, and evaluates against the simulator's ground truth.
"""
from __future__ import annotations

import numpy as np

from umm_dynamics import load_arm, load_drives
from umm_scenario.scenario import load_scenario
from umm_controller.control import ControllerParams, TACDController
from umm_controller.ik import joint_reference
from umm_controller.paths import tool_path
from umm_observer.observer import ObserverParams, SlidingModeObserver
from umm_sim.simulation import Simulation


def run(scenario_file: str, mode: str = "acd_observer", duration: float | None = None,
        observer: ObserverParams = ObserverParams(), controller: dict | None = None):
    sc = load_scenario(scenario_file)
    arm = load_arm(sc.arm_urdf, sc.arm_hydro)
    nom = load_drives(sc.drives, arm.joint_names)
    dt = sc.control_period
    ref = joint_reference(arm, tool_path(sc.path, sc.file), sc.duration, dt, seed=sc.initial_q)
    p_ref = tool_path(sc.path, sc.file).positions(ref.t)
    qddd = ref.qddd
    ctrl = TACDController(nom, ControllerParams(mode=mode, **(controller or {})))
    obs = SlidingModeObserver(nom, observer)
    sim = Simulation(sc, arm=arm)
    sim.start(ref.q[0] if sc.initial_q is None else sc.initial_q)
    n = arm.n
    steps = sim.steps if duration is None else int(round(duration / dt))
    out = {k: [] for k in ("t", "tool_err", "D_true", "D_hat", "u", "q_err", "alpha_dot", "motor_torque", "P")}
    for k in range(steps + 1):
        m = sim.measurement()
        gt = sim.ground_truth()
        t = gt[0]
        qs, qds, qdds = ref.q[k], ref.qd[k], ref.qdd[k]
        a = m["alpha_dot"]
        P = arm.inverse_dynamics(m["q"], m["qd"], qdds)
        load_true = gt[4:4 + n] + gt[4 + n:4 + 2 * n] + gt[4 + 2 * n:4 + 3 * n]
        D_true = load_true - (nom.kv * a + nom.coulomb(a) + P / nom.ip)
        Dh = obs.update(dt if k else 0.0, a, m["rotor_effort"], P)
        u = ctrl.step(dt, m["q"], m["qd"], a, qs, qds, qdds, qddd[k], P, Dh)
        out["t"].append(t)
        out["tool_err"].append(np.linalg.norm(gt[1:4] - p_ref[k]))
        out["D_true"].append(D_true); out["D_hat"].append(Dh); out["u"].append(u); out["q_err"].append(qs - m["q"])
        out["alpha_dot"].append(a); out["motor_torque"].append(m["rotor_effort"]); out["P"].append(P)
        if k == steps or sim.finished:
            break
        sim.step(u)
    return {k: np.array(v) for k, v in out.items()}


def summary(res, t_from=0.5):
    m = res["t"] >= t_from - 1e-9
    e = res["tool_err"][m]
    return {"max_mm": 1e3 * e.max(), "rms_mm": 1e3 * np.sqrt(np.mean(e ** 2))}


def observer_nrms(res, t_from=0.05):
    """Per joint RMS(D^ - D_true) / RMS(D_true) after t_from."""
    m = res["t"] >= t_from - 1e-9
    err = res["D_hat"][m] - res["D_true"][m]
    return np.sqrt(np.mean(err ** 2, axis=0)) / np.sqrt(np.mean(res["D_true"][m] ** 2, axis=0))
