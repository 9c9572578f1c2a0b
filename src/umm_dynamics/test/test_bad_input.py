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
    path = hydro_with(tmp_path, "inertia: [1.4e-3, 0.026, 0.026]", "inertia: [[1.4e-3, 0.1, 0], [0.1, 0.026, 0], [0, 0, 0.026]]")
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
