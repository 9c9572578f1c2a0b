"""Bad configuration and bad arguments: a clear error naming file, link and field."""
import os
import re

import numpy as np
import pytest

from umm_common.config import ConfigError
from umm_dynamics import load_arm, load_drives

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
URDF = os.path.join(ROOT, "config", "paper_arm.urdf")
HYDRO = os.path.join(ROOT, "config", "paper_arm_hydro.yaml")
DRIVES = os.path.join(ROOT, "config", "paper_drives.yaml")


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


def hydro_with(tmp_path, old, new):
    text = open(HYDRO).read()
    assert old in text
    return write(tmp_path, "hydro.yaml", text.replace(old, new, 1))


def urdf_with(tmp_path, old, new):
    text = open(URDF).read()
    assert old in text
    return write(tmp_path, "arm.urdf", text.replace(old, new, 1))


def expect(exc_info, file, *fragments):
    msg = str(exc_info.value)
    assert msg.startswith(str(file)), msg
    for f in fragments:
        assert f in msg, msg


def test_missing_link_entry(tmp_path):
    text = open(HYDRO).read()
    start = text.index("  link3:")
    path = write(tmp_path, "hydro.yaml", text[:start])
    with pytest.raises(ConfigError) as e:
        load_arm(URDF, path)
    expect(e, path, "links.link3", "missing")


def test_unknown_link(tmp_path):
    path = hydro_with(tmp_path, "  link3:", "  link9:")
    with pytest.raises(ConfigError) as e:
        load_arm(URDF, path)
    expect(e, path, "links.link9", "no link of this name")


def test_negative_radius(tmp_path):
    path = hydro_with(tmp_path, "radius: 0.05, length: 0.5", "radius: -0.05, length: 0.5")
    with pytest.raises(ConfigError) as e:
        load_arm(URDF, path)
    expect(e, path, "links.link2.cylinder.radius", "must be > 0")


def test_negative_added_mass(tmp_path):
    path = hydro_with(tmp_path, "mass: 1.075", "mass: -1.075")
    with pytest.raises(ConfigError) as e:
        load_arm(URDF, path)
    expect(e, path, "links.link2.added_mass.mass", ">= 0")


def test_negative_rigid_mass(tmp_path):
    path = urdf_with(tmp_path, '<mass value="3.925"/>', '<mass value="-3.925"/>')
    with pytest.raises(ConfigError) as e:
        load_arm(path, HYDRO)
    expect(e, path, "link link2", "inertial.mass")


def test_rigid_inertia_not_positive_definite(tmp_path):
    path = urdf_with(tmp_path, 'ixx="5e-3"', 'ixx="-5e-3"')
    with pytest.raises(ConfigError) as e:
        load_arm(path, HYDRO)
    expect(e, path, "link link2", "inertial.inertia", "positive definite")


def test_added_inertia_not_positive_semidefinite(tmp_path):
    path = hydro_with(tmp_path, "inertia: [1.4e-3, 0.026, 0.026]",
                      "inertia: [[1.4e-3, 0.1, 0], [0.1, 0.026, 0], [0, 0, 0.026]]")
    with pytest.raises(ConfigError) as e:
        load_arm(URDF, path)
    expect(e, path, "links.link2.added_mass.inertia", "positive semi-definite")


def test_unknown_key(tmp_path):
    path = hydro_with(tmp_path, "drag: {law: quadratic, coefficient: 0.6,", "drag: {law: quadratic, coeficient: 0.6,")
    with pytest.raises(ConfigError) as e:
        load_arm(URDF, path)
    expect(e, path, "links.link1.drag.coeficient", "unknown key")


def test_unknown_drag_law(tmp_path):
    path = hydro_with(tmp_path, "law: quadratic", "law: cubic")
    with pytest.raises(ConfigError) as e:
        load_arm(URDF, path)
    expect(e, path, "links.link1.drag.law", "must be one of")


def test_missing_files_and_bad_yaml(tmp_path):
    with pytest.raises(ConfigError) as e:
        load_arm(URDF, str(tmp_path / "nope.yaml"))
    expect(e, tmp_path / "nope.yaml", "file not found")
    bad = write(tmp_path, "bad.yaml", "links: [unclosed")
    with pytest.raises(ConfigError) as e:
        load_arm(URDF, bad)
    expect(e, bad, "not valid YAML")


def test_wrong_array_length_for_q():
    arm = load_arm(URDF, HYDRO)
    with pytest.raises(ValueError, match=re.escape("q: expected an array of shape (3,), got shape (2,)")):
        arm.inverse_dynamics([0.0, 0.0], np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="qd: contains non-finite"):
        arm.inverse_dynamics(np.zeros(3), [0.0, np.nan, 0.0], np.zeros(3))


def test_drive_file_errors(tmp_path):
    good = open(DRIVES).read()
    p = write(tmp_path, "d.yaml", good.replace("R: 0.2 ", "R: -0.2 "))
    with pytest.raises(ConfigError) as e:
        load_drives(p)
    expect(e, p, "defaults.R", "must be > 0")
    p = write(tmp_path, "d2.yaml", good.replace("  joint3: {}\n", ""))
    with pytest.raises(ConfigError) as e:
        load_drives(p, ["joint1", "joint2", "joint3"])
    expect(e, p, "joints.joint3", "missing")
    p = write(tmp_path, "d3.yaml", good.replace("  joint3: {}", "  joint3: {kvv: 1.0}"))
    with pytest.raises(ConfigError) as e:
        load_drives(p)
    expect(e, p, "joints.joint3.kvv", "unknown key")


def test_drives_load_in_arm_order():
    arm = load_arm(URDF, HYDRO)
    d = load_drives(DRIVES, arm.joint_names)
    assert list(d.joint_names) == arm.joint_names
    np.testing.assert_allclose(d.ip, 100.0)
    # steady speed at constant command (NOTES.md section 1 / issue 3): (kg km u - R Mfr)/(R kv + kw km)
    np.testing.assert_allclose(d.steady_speed(1.0), (35 * 0.02 - 0.2 * 0.06) / (0.2 * 0.005 + 0.02 * 0.02))


# -- issue 12 item 11: the mass matrix must be positive definite ---------------------------------
def test_zero_rigid_mass_is_rejected(tmp_path):
    path = urdf_with(tmp_path, '<mass value="3.925"/>', '<mass value="0"/>')
    with pytest.raises(ConfigError) as e:
        load_arm(path, HYDRO)
    expect(e, path, "link link2", "inertial.mass", "must be > 0", "joint2")


def test_zero_masses_and_inertias_are_rejected(tmp_path):
    text = re.sub(r'<mass value="[^"]*"/>', '<mass value="0"/>', open(URDF).read())
    text = re.sub(r'(i[xyz]{2})="[^"]*"', r'\1="0"', text)
    path = write(tmp_path, "arm.urdf", text)
    with pytest.raises(ConfigError) as e:
        load_arm(path, HYDRO)
    expect(e, path, "link link1", "inertial.mass", "must be > 0")


def test_moving_link_without_inertial_is_rejected(tmp_path):
    text = re.sub(r'<link name="link3">.*?</link>', '<link name="link3"/>', open(URDF).read(), flags=re.S)
    path = write(tmp_path, "arm.urdf", text)
    with pytest.raises(ConfigError) as e:
        load_arm(path, HYDRO)
    expect(e, path, "link link3", "inertial.mass", "must be > 0")


def test_moving_link_with_singular_inertia_is_rejected(tmp_path):
    # mass > 0 but a rod with no inertia across it: rank-1 rotational inertia
    path = urdf_with(tmp_path, 'ixx="5e-3" ixy="0" ixz="0" iyy="8.4e-2" iyz="0" izz="8.4e-2"',
                     'ixx="5e-3" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"')
    with pytest.raises(ConfigError) as e:
        load_arm(path, HYDRO)
    expect(e, path, "link link2", "inertial.inertia", "positive definite")


def test_massless_link_carrying_a_fixed_massive_link_is_accepted(tmp_path):
    """The body a joint moves is its child link plus the links fixed to it (Pinocchio merges
    them): a massless link3 carrying a massive tool link is a valid body."""
    text = open(URDF).read()
    link3 = re.search(r'<link name="link3">.*?</link>', text, flags=re.S).group(0)
    text = text.replace(link3, '<link name="link3"/>').replace(
        '<link name="tool"/>',
        link3.replace('name="link3"', 'name="tool"').replace('xyz="0.25 0 0"', 'xyz="-0.25 0 0"'))
    path = write(tmp_path, "arm.urdf", text)
    hydro = hydro_with(tmp_path, "  link3:", "  tool:")     # the tool link is now the wet, massive one
    arm = load_arm(path, hydro)
    assert np.linalg.eigvalsh(arm.mass_matrix(np.zeros(3))).min() > 0.0


def test_mass_matrix_that_is_not_positive_definite_is_rejected():
    """The last check of load_arm (after the per-link ones): M(0) with added mass."""
    from umm_dynamics.model import _check_mass_matrix

    class Stub:
        n = 2
        joint_names = ["j1", "j2"]

        def __init__(self, M):
            self.M = np.array(M, dtype=float)

        def mass_matrix(self, q):
            return self.M

    _check_mass_matrix(Stub([[2.0, 1.0], [1.0, 2.0]]), "arm.urdf", "hydro.yaml")
    with pytest.raises(ConfigError, match=r"^arm\.urdf: mass matrix at q = 0 .*hydro\.yaml.*not positive definite"):
        _check_mass_matrix(Stub([[1.0, 2.0], [2.0, 1.0]]), "arm.urdf", "hydro.yaml")
    with pytest.raises(ConfigError, match=r"^arm\.urdf: mass matrix at q = 0 .*not symmetric"):
        _check_mass_matrix(Stub([[2.0, 1.0], [0.0, 2.0]]), "arm.urdf", "hydro.yaml")
    with pytest.raises(ConfigError, match=r"not finite"):
        _check_mass_matrix(Stub([[np.nan, 0.0], [0.0, 1.0]]), "arm.urdf", "hydro.yaml")


# -- issue 12 item 1: tiny and huge velocities ------------------------------------------------------
def test_inverse_dynamics_at_velocities_whose_squares_underflow():
    """q' = 1e-100 raised ZeroDivisionError in the closed-form drag (C*C underflowed to 0 for
    |q'| ~ 1e-82 .. 1e-150); now finite, and the largest finite velocities do not raise."""
    arm = load_arm(URDF, HYDRO)
    q = np.array([0.2, -0.3, 0.4])
    # without gravity and buoyancy (which would swamp 1e-164 N m in their rounding) every term
    # is ~ q'^2: velocity products and quadratic drag
    quiet = arm.with_options(effects={"gravity": False, "buoyancy": False})
    unit = quiet.inverse_dynamics(q, np.ones(3), np.zeros(3))
    for v in (1e-82, 1e-100, 1e-120, 1e-150, 1e-160, 1e-310, 5e-324):
        assert np.all(np.isfinite(arm.inverse_dynamics(q, np.full(3, v), np.zeros(3))))
        P = quiet.inverse_dynamics(q, np.full(3, v), np.zeros(3))
        np.testing.assert_allclose(P, unit * v * v, rtol=1e-9, atol=1e-300)
    assert np.all(np.isfinite(arm.inverse_dynamics(q, np.full(3, 1e150), np.zeros(3))))
    arm.inverse_dynamics(q, np.full(3, 1e300), np.zeros(3))          # overflows to inf/nan, no exception
    arm.with_options(segments=10).inverse_dynamics(q, np.full(3, 1e-100), np.zeros(3))
