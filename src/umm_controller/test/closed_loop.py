"""Test/tuning helper: the paper's closed loop without ROS (lockstep, 1 ms).

TEMPORARY plant: until umm_sim.plant is committed this integrates the coupled drive + arm
model of NOTES.md section 1 itself (RK4, 4 substeps per control period) from the umm_dynamics
arm (scaled 1.2) and Drives methods. Replace by umm_sim.plant when it lands (one plant only).
"""
from __future__ import annotations

import numpy as np

from umm_dynamics import load_arm, load_drives
from umm_dynamics.scenario import load_scenario
from umm_controller.control import ControllerParams, TACDController
from umm_controller.ik import jerk, joint_reference
from umm_controller.paths import tool_path
from umm_observer.observer import ObserverParams, SlidingModeObserver

COULOMB_WIDTH = 0.5   # rad/s rotor side, tanh smoothing of the plant's Coulomb friction


class _Plant:
    def __init__(self, arm, drives):
        self.arm, self.drives = arm, drives

    def deriv(self, q, qd, I, u):
        d, arm = self.drives, self.arm
        a = d.ip * qd
        M = arm.mass_matrix(q) + np.diag(d.J * d.ip ** 2)
        tau = d.ip * (d.km * I - d.kv * a - d.coulomb(a, COULOMB_WIDTH)) - arm.bias_torques(q, qd)
        qdd = np.linalg.solve(M, tau)
        Id = d.current_rate(u, a, I)
        return qd, qdd, Id


def run(scenario_file: str, mode: str = "acd_observer", duration: float | None = None,
        observer: ObserverParams = ObserverParams(), controller: dict | None = None, substeps: int = 4):
    sc = load_scenario(scenario_file)
    arm = load_arm(sc.arm_urdf, sc.arm_hydro)
    nom = load_drives(sc.drives, arm.joint_names)
    plant_arm = arm.scaled(**sc.hydro_scale)
    T = sc.duration if duration is None else duration
    dt = sc.control_period
    ref = joint_reference(arm, tool_path(sc.path, sc.file), sc.duration, dt)
    qddd = jerk(ref)
    ctrl = TACDController(nom, ControllerParams(mode=mode, **(controller or {})))
    obs = SlidingModeObserver(nom, observer)
    steps = int(round(T / dt))
    q = ref.q[0].copy(); qd = ref.qd[0].copy() * 0; I = np.zeros(arm.n)
    out = {k: [] for k in ("t", "tool_err", "D_true", "D_hat", "u", "q_err", "alpha_dot", "motor_torque", "P")}
    plant = _Plant(plant_arm, nom)
    for k in range(steps + 1):
        t = k * dt
        drv = nom
        for ev in sc.events:
            if t >= ev.time - 1e-12:
                drv = nom.scaled(**ev.scale)
        plant.drives = drv
        a = nom.ip * qd
        # sample: P_idp from measured state and desired acceleration; ground-truth D
        qs, qds, qdds = ref.q[min(k, len(ref.t) - 1)], ref.qd[min(k, len(ref.t) - 1)], ref.qdd[min(k, len(ref.t) - 1)]
        P = arm.inverse_dynamics(q, qd, qdds)
        _, qdd_true, _ = plant.deriv(q, qd, I, np.zeros(arm.n))
        P_true = plant_arm.inverse_dynamics(q, qd, qdd_true)
        D_true = (drv.kv * a + drv.coulomb(a, COULOMB_WIDTH) + P_true / nom.ip
                  - (nom.kv * a + nom.coulomb(a) + P / nom.ip))
        Dh = obs.update(dt if k else 0.0, a, nom.km * I, P)
        u = ctrl.step(dt, q, qd, a, qs, qds, qdds, qddd[min(k, len(ref.t) - 1)], P, Dh)
        out["t"].append(t)
        out["tool_err"].append(np.linalg.norm(arm.tool_position(q) - tool_path(sc.path, sc.file).positions(t)[0])
                               if False else np.linalg.norm(plant_arm.tool_position(q) - ref_tool(sc, arm, ref, k)))
        out["D_true"].append(D_true); out["D_hat"].append(Dh); out["u"].append(u); out["q_err"].append(qs - q)
        out["alpha_dot"].append(a); out["motor_torque"].append(nom.km * I); out["P"].append(P)
        if k == steps:
            break
        h = dt / substeps
        for _ in range(substeps):
            k1 = plant.deriv(q, qd, I, u)
            k2 = plant.deriv(q + 0.5 * h * k1[0], qd + 0.5 * h * k1[1], I + 0.5 * h * k1[2], u)
            k3 = plant.deriv(q + 0.5 * h * k2[0], qd + 0.5 * h * k2[1], I + 0.5 * h * k2[2], u)
            k4 = plant.deriv(q + h * k3[0], qd + h * k3[1], I + h * k3[2], u)
            q = q + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            qd = qd + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
            I = I + h / 6 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
    return {k: np.array(v) for k, v in out.items()}


_tool_cache = {}


def ref_tool(sc, arm, ref, k):
    key = sc.file
    if key not in _tool_cache:
        _tool_cache[key] = tool_path(sc.path, sc.file).positions(ref.t)
    return _tool_cache[key][min(k, len(ref.t) - 1)]


def summary(res, t_from=0.5):
    m = res["t"] >= t_from - 1e-9
    e = res["tool_err"][m]
    return {"max_mm": 1e3 * e.max(), "rms_mm": 1e3 * np.sqrt(np.mean(e ** 2))}


def observer_nrms(res, t_from=0.05):
    m = res["t"] >= t_from - 1e-9
    err = res["D_hat"][m] - res["D_true"][m]
    return np.sqrt(np.mean(err ** 2, axis=0)) / np.sqrt(np.mean(res["D_true"][m] ** 2, axis=0))
