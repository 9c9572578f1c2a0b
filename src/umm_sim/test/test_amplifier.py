"""The amplifier in current mode (command_interface current / effort) against analytic cases:
the current loop's first-order response, the armature-voltage limit, and the one conversion
Drives.command_from_voltage (docs/controller.md "Command interfaces")."""
import math

import numpy as np
import pytest
import yaml

from umm_common.config import ConfigError
from umm_dynamics import load_drives
from umm_sim.plant import Plant

from test_plant import DRIVES, one_joint


def test_current_loop_is_first_order_with_its_bandwidth(tmp_path):
    """Rotor held by a huge inertia (q' ~ 0): I(t) = I* (1 - exp(-wc t)), whatever R and L
    (to RK4's truncation at wc h = 0.3: (wc h)^5 / 120 ~ 2e-5 per step)."""
    arm, drives = one_joint(tmp_path, inertia=1e9)
    wc = float(drives.current_bandwidth[0])
    plant = Plant(arm, drives, command_interface="current")
    plant.set_state([0.0], [0.0], [0.0])
    for k in range(1, 11):
        plant.advance([5.0], 1e-4)
        t = k * 1e-4
        assert plant.current[0] == pytest.approx(5.0 * (1.0 - math.exp(-wc * t)), rel=2e-4)


def test_effort_command_is_the_output_torque_of_the_current(tmp_path):
    """effort tau* -> I* = tau* / (ip km); settled, the motor delivers km I* ip at the output."""
    arm, drives = one_joint(tmp_path, inertia=1e9)
    plant = Plant(arm, drives, command_interface="effort")
    plant.set_state([0.0], [0.0], [0.0])
    tau = 3.0
    plant.advance([tau], 0.01)        # 30 time constants of the 3000 rad/s loop
    assert float(drives.ip[0] * drives.km[0] * plant.current[0]) == pytest.approx(tau, rel=1e-9)


def test_current_loop_is_limited_by_the_armature_voltage(tmp_path):
    """A set-point the armature cannot reach quickly: V = kg u_max, I' = (kg u_max - R I) / L
    at rest, flagged as voltage-limited; the set-point itself is limited to i_max."""
    arm, drives = one_joint(tmp_path, inertia=1e9)
    d = drives.scaled(u_max=0.01)         # 0.35 V at the armature
    plant = Plant(arm, d, command_interface="current")
    plant.set_state([0.0], [0.0], [0.0])
    applied, v_sat, i_sat = plant.advance([150.0], 1e-3)
    V, R, L = float(d.kg[0] * d.u_max[0]), float(d.R[0]), float(d.L[0])
    assert plant.current[0] == pytest.approx(V / R * (1.0 - math.exp(-R / L * 1e-3)), rel=1e-6)
    assert v_sat[0] and not i_sat[0] and applied[0] == 150.0
    applied, v_sat, _ = plant.advance([1e6], 1e-4)
    assert applied[0] == pytest.approx(float(d.i_max[0])) and v_sat[0]


def test_command_from_voltage_is_the_current_the_nominal_armature_settles_at(tmp_path):
    """I* = (kg u - kw alpha') / R: eq. 1 with L I' = 0; effort = ip km I*; voltage unchanged."""
    drives = load_drives(DRIVES)
    u, a = np.array([0.5, -0.2, 0.0]), np.array([10.0, -30.0, 5.0])
    current = drives.command_from_voltage("current", u, a)
    np.testing.assert_allclose(drives.R * current + drives.kw * a, drives.kg * u, rtol=1e-12)
    np.testing.assert_allclose(drives.command_from_voltage("effort", u, a), drives.ip * drives.km * current)
    np.testing.assert_array_equal(drives.command_from_voltage("voltage", u, a), u)
    big = drives.command_from_voltage("current", np.full(3, 1e3), np.zeros(3))
    np.testing.assert_array_equal(big, drives.i_max)


def test_joint_state_effort_meaning_round_trips(tmp_path):
    """torque: effort = ip km I; current: effort = I; rotor_state gives km I back either way."""
    data = yaml.safe_load(open(DRIVES))
    data["joints"]["joint2"] = {"joint_state_effort": "current"}
    f = tmp_path / "d.yaml"
    f.write_text(yaml.safe_dump(data))
    d = load_drives(str(f))
    current = np.array([2.0, 3.0, -4.0])
    effort = d.joint_effort(current)
    np.testing.assert_allclose(effort, [d.ip[0] * d.km[0] * 2.0, 3.0, d.ip[2] * d.km[2] * -4.0])
    _alpha, km_i = d.rotor_state(np.zeros(3), effort)
    np.testing.assert_allclose(km_i, d.km * current)


@pytest.mark.parametrize("field, value, match", [
    ("current_bandwidth", -5.0, "current_bandwidth"),
    ("current_bandwidth", 0.0, "current_bandwidth"),
    ("joint_state_effort", "amps", "joint_state_effort"),
])
def test_bad_drive_interface_keys_name_the_field(tmp_path, field, value, match):
    data = yaml.safe_load(open(DRIVES))
    data["joints"]["joint3"] = {field: value}
    f = tmp_path / "bad.yaml"
    f.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=rf"bad.yaml: joints.joint3.{match}"):
        load_drives(str(f))


def test_current_mode_without_current_loop_is_refused(tmp_path):
    data = yaml.safe_load(open(DRIVES))
    del data["defaults"]["current_bandwidth"]
    f = tmp_path / "no_loop.yaml"
    f.write_text(yaml.safe_dump(data))
    d = load_drives(str(f))
    with pytest.raises(ConfigError, match="current_bandwidth for joint1, joint2, joint3"):
        d.check_interface("current", "params.yaml", "command_interface")
    d.check_interface("voltage", "params.yaml", "command_interface")
