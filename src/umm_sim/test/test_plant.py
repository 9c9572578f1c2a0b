"""The plant against analytic cases, energy conservation and Pinocchio (NOTES.md section 1)."""
import math
import os

import numpy as np
import pinocchio as pin
import pytest
import yaml

from umm_dynamics import load_arm, load_drives
from umm_common.config import ConfigError
from umm_scenario.scenario import load_scenario
from umm_sim.plant import Plant
from umm_sim.simulation import Simulation, drives_in_force
from umm_sim.sim_node import validate_parameters

from conftest import ROOT

URDF = os.path.join(ROOT, "config", "paper_arm.urdf")
HYDRO = os.path.join(ROOT, "config", "paper_arm_hydro.yaml")
DRIVES = os.path.join(ROOT, "config", "paper_drives.yaml")
PAPER = dict(J=1e-4, R=0.2, L=0.002, kg=35.0, ip=100.0, kw=0.02, km=0.02, kv=0.005, Mfr=0.06)

ONE_JOINT_URDF = """<?xml version="1.0"?>
<robot name="one">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1e9" upper="1e9" effort="100" velocity="1e9"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="1.0"/>
      <inertia ixx="{I}" ixy="0" ixz="0" iyy="{I}" iyz="0" izz="{I}"/></inertial>
  </link>
</robot>
"""
ONE_JOINT_HYDRO = """
effects: {added_mass: false, buoyancy: false, gravity: false, drag: false, roll_drag: false}
links:
  link1:
    cylinder: {radius: 0.05, length: 0.1, axis: [0.0, 0.0, 1.0]}
"""


def one_joint(tmp_path, inertia):
    (tmp_path / "one.urdf").write_text(ONE_JOINT_URDF.format(I=inertia))
    (tmp_path / "one.yaml").write_text(ONE_JOINT_HYDRO)
    (tmp_path / "drives.yaml").write_text(yaml.safe_dump({"defaults": load_yaml_defaults(), "joints": {"joint1": {}}}))
    arm = load_arm(str(tmp_path / "one.urdf"), str(tmp_path / "one.yaml"))
    return arm, load_drives(str(tmp_path / "drives.yaml"), arm.joint_names)


def load_yaml_defaults():
    with open(DRIVES) as f:
        return yaml.safe_load(f)["defaults"]


def paper():
    arm = load_arm(URDF, HYDRO)
    return arm, load_drives(DRIVES, arm.joint_names)


def test_single_drive_reaches_the_analytic_steady_speed(tmp_path):
    arm, drives = one_joint(tmp_path, 0.1)
    plant = Plant(arm, drives)
    plant.set_rest([0.0])
    u = 1.0
    for _ in range(1000):
        plant.advance([u], 1e-3)
    p = PAPER
    expected = (p["kg"] * p["km"] * u - p["R"] * p["Mfr"]) / (p["R"] * p["kv"] + p["kw"] * p["km"])
    assert p["ip"] * plant.qd[0] == pytest.approx(expected, rel=1e-9)
    # steady current: km I = kv alpha' + Mfr
    assert plant.current[0] == pytest.approx((p["kv"] * expected + p["Mfr"]) / p["km"], rel=1e-9)


def test_electrical_time_constant_is_L_over_R(tmp_path):
    arm, drives = one_joint(tmp_path, 1e8)      # the rotor as good as locked
    plant = Plant(arm, drives)
    plant.set_rest([0.0])
    tau = PAPER["L"] / PAPER["R"]
    u = 1.0
    i_inf = PAPER["kg"] * u / PAPER["R"]
    plant.advance([u], tau)
    assert plant.current[0] / i_inf == pytest.approx(1.0 - math.exp(-1.0), rel=1e-7)
    plant.advance([u], 4 * tau)
    assert plant.current[0] / i_inf == pytest.approx(1.0 - math.exp(-5.0), rel=1e-7)


def energy_total(plant):
    return plant.kinetic_energy() + plant.potential_energy() + plant.magnetic_energy()


def test_energy_balance_over_a_run():
    """electrical input = copper + friction + drag + change of kinetic (with added mass and
    rotors), potential (gravity - buoyancy) and magnetic energy; payload makes gravity count."""
    arm, drives = paper()
    arm = arm.scaled(1.2, 1.2, 1.2).with_payload(2.0, (0.0, 0.0, 0.0), 5e-4)
    plant = Plant(arm, drives.scaled(kv=1.2, Mfr=1.2), energy=True)
    plant.set_rest([0.3, 0.5, -0.8])
    e0 = energy_total(plant)
    for k in range(800):
        t = k * 1e-3
        plant.advance([2.0 * math.sin(5 * t), 1.5 * math.cos(3 * t), -1.0 * math.sin(7 * t)], 1e-3)
    e = plant.energies
    stored = energy_total(plant) - e0
    residual = e["input"] - e["copper"] - e["friction"] - e["drag"] - stored
    assert e["input"] > 100.0 and e["drag"] > 0.0 and e["friction"] > 0.0 and abs(stored) > 1.0
    assert abs(residual) < 1e-3 * e["input"]


def test_energy_balance_holds_at_the_current_limit():
    arm, drives = paper()
    plant = Plant(arm, drives.scaled(i_max=0.5), energy=True)   # 100 A
    plant.set_rest([0.3, 0.5, -0.8])
    e0 = energy_total(plant)
    limited = np.zeros(3, dtype=bool)
    for _ in range(100):
        _, _, lim = plant.advance([5.0, -5.0, 0.01], 1e-3)
        limited |= lim
        assert np.all(np.abs(plant.current) <= 100.0 + 1e-12)
    assert limited.tolist() == [True, True, False]
    e = plant.energies
    residual = e["input"] - e["copper"] - e["friction"] - e["drag"] - (energy_total(plant) - e0)
    assert abs(residual) < 1e-3 * e["input"]


def test_energy_is_conserved_without_friction_drag_and_input():
    arm, drives = paper()
    arm = arm.with_options(effects={"drag": False, "roll_drag": False, "buoyancy": False})
    plant = Plant(arm, drives.scaled(R=0.0, kv=0.0, Mfr=0.0), energy=True)
    plant.set_state([0.3, 0.5, -0.8], [0.5, -1.0, 2.0], [0.0, 0.0, 0.0])
    e0 = energy_total(plant)
    for _ in range(500):
        plant.advance([0.0, 0.0, 0.0], 1e-3)
    assert np.max(np.abs(plant.current)) > 1.0       # energy did flow into the inductances
    assert abs(energy_total(plant) - e0) < 1e-8 * abs(e0)


def test_stored_energies_match_pinocchio():
    arm, drives = paper()
    dry = arm.with_options(effects={"added_mass": False, "buoyancy": False})
    plant = Plant(dry, drives)
    model, data = dry.model, dry.model.createData()
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd = rng.uniform(-2, 2, 3), rng.uniform(-2, 2, 3)
        plant.set_state(q, qd, np.zeros(3))
        assert plant.potential_energy() == pytest.approx(pin.computePotentialEnergy(model, data, q), abs=1e-12)
        rotors = 0.5 * np.sum(drives.J * drives.ip ** 2 * qd ** 2)
        assert plant.kinetic_energy() - rotors == pytest.approx(pin.computeKineticEnergy(model, data, q, qd), rel=1e-12)


def test_voltage_limit_clips_and_reports():
    arm, drives = paper()
    plant = Plant(arm, drives)
    plant.set_rest([0.0, 0.5, -0.8])
    u_app, v_sat, i_sat = plant.advance([100.0, -100.0, 1.0], 1e-3)
    assert u_app.tolist() == [10.0, -10.0, 1.0] and v_sat.tolist() == [True, True, False]
    assert not i_sat.any()


def test_events_set_nominal_times_scale_without_compounding(tmp_path):
    arm, drives = paper()
    sc = load_scenario(os.path.join(ROOT, "config", "scenarios", "paper_sine.yaml"))
    ev = sc.events[0]
    assert drives_in_force(drives, sc.events, 1.999).kv.tolist() == drives.kv.tolist()
    np.testing.assert_allclose(drives_in_force(drives, sc.events, 2.0).Mfr, 1.2 * drives.Mfr, rtol=1e-15)
    twice = drives_in_force(drives, [ev, ev], 3.0)
    np.testing.assert_allclose(twice.kv, 1.2 * drives.kv, rtol=1e-15)


def short_scenario(tmp_path, **changes):
    with open(os.path.join(ROOT, "config", "scenarios", "paper_sine.yaml")) as f:
        data = yaml.safe_load(f)
    data.update(duration=0.02, events=[{"time": 0.0095, "joints": ["joint2"], "scale": {"kv": 1.2, "Mfr": 1.5}}])
    data["plant"]["initial_q"] = [0.1, 0.6, -1.0]
    for k, v in changes.items():
        if k in ("initial_q",):
            data["plant"][k] = v
        else:
            data[k] = v
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_scenario(str(path), root=ROOT)


def test_simulation_applies_events_on_step_boundaries(tmp_path):
    sim = Simulation(short_scenario(tmp_path))
    sim.start([0.1, 0.6, -1.0])
    labels = sim.ground_truth_labels()
    kv2, mfr1 = labels.index("kv.joint2"), labels.index("Mfr.joint1")
    seen = {}
    while True:
        gt = sim.ground_truth()
        seen[sim.k] = (gt[kv2], gt[labels.index("Mfr.joint2")], gt[mfr1])
        if sim.finished:
            break
        sim.step([0.5, 0.5, 0.5])
    assert seen[9] == (0.005, 0.06, 0.06)
    assert seen[10] == pytest.approx((0.006, 0.09, 0.06), rel=1e-15)
    assert seen[20] == seen[10] and sim.k == 20


def test_sensor_noise_never_touches_the_plant(tmp_path):
    noisy = short_scenario(tmp_path, sensors={"seed": 5, "noise": {"position": 1e-3, "velocity": 0.1, "current": 0.1},
                                              "encoder_counts": 4096})
    clean = short_scenario(tmp_path)
    runs = []
    for sc in (noisy, clean):
        sim = Simulation(sc)
        sim.start([0.1, 0.6, -1.0])
        meas = []
        for _ in range(5):
            sim.step([1.0, -0.5, 0.2])
            meas.append(sim.measurement())
        runs.append((sim.plant.y.copy(), meas))
    assert np.array_equal(runs[0][0], runs[1][0])
    m = runs[0][1][-1]
    res = 2 * math.pi / 4096
    np.testing.assert_allclose(m["q"] / res, np.round(m["q"] / res), atol=1e-9)
    assert not np.allclose(m["alpha_dot"], runs[1][1][-1]["alpha_dot"])
    np.testing.assert_allclose(m["alpha"], 100.0 * m["q"])


def test_bad_scenarios_name_file_and_field(tmp_path):
    sc = short_scenario(tmp_path, initial_q=[0.1, 0.2])
    with pytest.raises(ConfigError, match=r"s\.yaml: plant\.initial_q: must have 3 elements"):
        Simulation(sc)
    sc = short_scenario(tmp_path, events=[{"time": 0.01, "joints": ["elbow"], "scale": {"kv": 1.2}}])
    with pytest.raises(ConfigError, match=r"s\.yaml: events\[0\]\.joints: no joint 'elbow'"):
        Simulation(sc)
    with pytest.raises(ConfigError, match=r"s\.yaml: control_period: .* whole number of internal steps"):
        Simulation(short_scenario(tmp_path), internal_step=3e-4)
    with pytest.raises(ConfigError, match=r"s\.yaml: events\[0\]\.scale\.kw: must be > 0"):
        short_scenario(tmp_path, events=[{"time": 0.01, "scale": {"kw": -1.0}}])
    with pytest.raises(ConfigError, match=r"s\.yaml: duration: must be > 0"):
        short_scenario(tmp_path, duration=0.0)


def test_validate_parameters_names_the_field():
    with pytest.raises(ConfigError, match=r"sim_node parameters: mode: must be one of"):
        validate_parameters({"mode": "fast"})
    with pytest.raises(ConfigError, match=r"use_sim_time: must be false"):
        validate_parameters({"use_sim_time": True})
    with pytest.raises(ConfigError, match=r"internal_step: must be > 0"):
        validate_parameters({"internal_step": 0.0})
    with pytest.raises(ConfigError, match=r"unknown key"):
        validate_parameters({"internal_stp": 1e-4})
    p = validate_parameters({})
    assert p["mode"] == "lockstep" and p["internal_step"] == 1e-4 and p["expected_subscribers"] == 1
    with pytest.raises(ConfigError, match=r"internal_step: 0.0003 s does not divide the control period"):
        validate_parameters({"internal_step": 3e-4})


def test_a_non_finite_plant_state_stops_the_run(tmp_path):
    sim = Simulation(short_scenario(tmp_path))
    sim.start([0.1, 0.6, -1.0])
    sim.plant.y[4] = math.nan
    with pytest.raises(FloatingPointError, match="non-finite in the step from t = 0.0000 s"):
        sim.step([0.0, 0.0, 0.0])


def test_arm_coasting_to_rest_at_zero_volts_steps_on():
    """Issue 12 item 2: the paper circle's plant from q0 = 0.5 rad, 2 V on every drive for 300
    control steps, then 0 V, crashed with ZeroDivisionError at step ~2218 (velocities ~1e-84
    reached the closed-form drag). It steps on, and the arm stays at rest."""
    sim = Simulation(load_scenario(os.path.join(ROOT, "config", "scenarios", "paper_circle.yaml")))
    plant = sim.plant
    plant.set_rest([0.5, 0.5, 0.5])
    for k in range(2600):
        plant.advance(np.full(3, 2.0 if k < 300 else 0.0), sim.dt)
    assert np.all(np.isfinite(plant.y))
    assert np.max(np.abs(plant.qd)) < 1e-90
    q = plant.q
    plant.set_state(q, [1e-100, -5e-324, 1e-310], [0.0, 0.0, 0.0])
    plant.advance([0.0, 0.0, 0.0], sim.dt)
    assert np.all(np.isfinite(plant.y)) and np.max(np.abs(plant.q - q)) < 1e-12


def test_integrating_ahead_and_taking_it_back_is_the_lockstep_schedule(tmp_path):
    """Real time integrates a command from its arrival on to the deadline at once and takes it
    back (snapshot / restore) when another command arrives in the same period. Reference: the
    same piecewise-constant schedule stepped in one go (the lockstep path): the same plant
    state to the bit, the same saturation counts, the event at t = 0.0095 s (which the ahead
    integration crosses and the restore must undo) applied at the same boundary."""
    u1, u2, u3 = np.array([0.5, -0.2, 0.1]), np.array([12.0, 0.3, -0.4]), np.array([-0.6, 0.8, 11.0])
    ref, ahead = Simulation(short_scenario(tmp_path)), Simulation(short_scenario(tmp_path))
    for sim in (ref, ahead):
        sim.start([0.1, 0.6, -1.0])
    assert ref.steps_per_period == 10
    while not ref.finished:
        ref.step_held([(3, u1), (2, u2), (5, u3)])
        ahead.advance_steps(3, u1)                 # up to the first arrival, for good
        snap = ahead.snapshot()
        ahead.advance_steps(7, u2)                 # ahead to the deadline with it (crosses the event)
        ahead.restore(snap)                        # a second command at step 5: back to the arrival
        ahead.advance_steps(2, u2)
        ahead.advance_steps(5, u3)
        assert ahead.k == ref.k and ahead.substep == 0
        np.testing.assert_array_equal(ahead.plant.y, ref.plant.y)
        np.testing.assert_array_equal(ahead.ground_truth(), ref.ground_truth())
    assert ref.k == 20 and ref.voltage_saturations.tolist() == [20, 0, 20]
    np.testing.assert_array_equal(ahead.voltage_saturations, ref.voltage_saturations)
    assert ahead.plant.drives.kv[1] == pytest.approx(1.2 * ref.nominal.kv[1], rel=1e-15)


def test_a_scalar_command_is_every_joints_as_before(tmp_path):
    """Plant.advance with one value for a 3-joint plant: that value on every joint (numpy's
    broadcasting, as np.clip gave before the compiled voltage step), never unread memory; a
    command of the wrong length is an error."""
    a, b = Simulation(short_scenario(tmp_path)), Simulation(short_scenario(tmp_path))
    for sim in (a, b):
        sim.start([0.1, 0.6, -1.0])
    a.plant.advance(2.0, 1e-3)
    b.plant.advance([2.0, 2.0, 2.0], 1e-3)
    np.testing.assert_array_equal(a.plant.y, b.plant.y)
    with pytest.raises(ValueError):
        a.plant.advance([1.0, 2.0], 1e-3)


def test_ground_truth_against_pinocchio_and_eq1(tmp_path):
    """The compiled ground truth (Plant.truth_into): the tool point against Pinocchio's frame
    placement, the loads against eq. 1's friction terms and the arm's inverse dynamics at the
    plant's own acceleration."""
    sim = Simulation(short_scenario(tmp_path))
    sim.start([0.1, 0.6, -1.0])
    for _ in range(3):
        sim.step([2.0, -1.5, 1.0])
    plant, n = sim.plant, sim.n
    gt = sim.ground_truth()
    labels = sim.ground_truth_labels()
    col = {g: [labels.index(f"{g}.{j}") for j in sim.joint_names] for g in ("viscous", "coulomb", "arm_load")}
    arm, d = plant.arm, plant.drives
    q, qd = plant.q, plant.qd
    data = arm.model.createData()
    pin.forwardKinematics(arm.model, data, q)
    pin.updateFramePlacements(arm.model, data)
    np.testing.assert_allclose(gt[1:4], data.oMf[arm._tool_fid].translation, rtol=0, atol=1e-14)
    alpha_dot = d.ip * qd
    assert np.all(np.abs(alpha_dot) > 0.01)            # a moving state: the friction terms are not 0
    np.testing.assert_allclose(gt[col["viscous"]], d.kv * alpha_dot, rtol=1e-14)
    np.testing.assert_allclose(gt[col["coulomb"]], d.Mfr * np.tanh(alpha_dot / plant.width), rtol=1e-14)
    P = arm.inverse_dynamics(q, qd, plant.acceleration())
    np.testing.assert_allclose(gt[col["arm_load"]], P / d.ip, rtol=1e-12, atol=1e-15)
    assert gt[0] == pytest.approx(3 * sim.dt)
    assert n == 3
