"""IK round trip on both shipped arms, reach/singularity errors, the paper's paths (no ROS)."""

import numpy as np
import pytest

from umm_common.config import ConfigError
from umm_dynamics import load_arm
from umm_controller.ik import IKError, joint_reference, solve_ik
from umm_controller.paths import CirclePath, SinePath, WaypointPath, tool_path

ARMS = {"paper": ("config/paper_arm.urdf", "config/paper_arm_hydro.yaml"),
        "arm6": ("config/arm6.urdf", "config/arm6_hydro.yaml")}


@pytest.fixture(scope="module", params=sorted(ARMS))
def arm(request):
    urdf, hydro = ARMS[request.param]
    return load_arm(urdf, hydro)


def test_ik_round_trip(arm):
    rng = np.random.default_rng(7)
    done = 0
    for _ in range(40):
        q_true = rng.uniform(-1.5, 1.5, arm.n)
        p = arm.tool_position(q_true)
        if np.linalg.svd(arm.tool_jacobian(q_true), compute_uv=False)[-1] < 0.05:
            continue
        q0 = q_true + rng.uniform(-0.3, 0.3, arm.n)
        q = solve_ik(arm, p, q0, tol=1e-11)
        # independent check: Pinocchio's forward kinematics of the solution
        import pinocchio as pin
        data = arm.model.createData()
        pin.framesForwardKinematics(arm.model, data, q)
        fid = arm.model.getFrameId(arm.tool_frame)
        np.testing.assert_allclose(data.oMf[fid].translation, p, atol=1e-9)
        done += 1
    assert done >= 20


def test_out_of_reach_is_a_clear_error(arm):
    with pytest.raises(IKError, match="not reached"):
        solve_ik(arm, [5.0, 0.0, 0.0], np.full(arm.n, 0.2))


def test_singular_point_is_a_clear_error():
    arm = load_arm(*ARMS["paper"])
    p = arm.tool_position(np.zeros(3))       # fully stretched: elbow singularity
    with pytest.raises(IKError, match="singular|not reached"):
        solve_ik(arm, p, np.array([0.0, 0.0, 0.0]))


def test_sine_path_speed_and_shape():
    path = SinePath()
    t = np.arange(0, 4.0, 1e-3)
    p = path.positions(t)
    speed = np.linalg.norm(np.diff(p, axis=0), axis=1) / 1e-3
    np.testing.assert_allclose(speed, 0.6, rtol=1e-4)
    np.testing.assert_allclose(p[:, 1], 0.5 * np.sin(10 * p[:, 0]) + 0.05, atol=1e-12)
    assert p[0, 0] == pytest.approx(0.1)


def test_circle_path_eq25():
    p = CirclePath().positions(np.array([0.0, 1.0]))
    np.testing.assert_allclose(p[1], [0.3 * np.sin(1.5) + 0.4, 0.3 * np.cos(1.5) + 0.4, 0.01])


def test_waypoints_peak_speed_and_stops():
    path = WaypointPath([[0.5, 0, 0.1], [0.5, 0.3, 0.1], [0.3, 0.3, 0.2]], 0.2)
    t = np.arange(0, path.duration + 0.5, 1e-4)
    p = path.positions(t)
    v = np.linalg.norm(np.diff(p, axis=0), axis=1) / 1e-4
    assert v.max() == pytest.approx(0.2, rel=1e-3)
    np.testing.assert_allclose(path.positions(np.array([path.starts[1]]))[0], [0.5, 0.3, 0.1], atol=1e-12)


def test_path_validation_names_file_and_field():
    with pytest.raises(ConfigError, match=r"s\.yaml: path\.speed: must be > 0"):
        tool_path({"type": "sine", "speed": -1.0}, "s.yaml")
    with pytest.raises(ConfigError, match=r"path\.bogus: unknown key"):
        tool_path({"type": "circle", "bogus": 1}, "s.yaml")
    with pytest.raises(ConfigError, match=r"path\.points\[1\]"):
        tool_path({"type": "waypoints", "speed": 0.1, "points": [[0, 0, 0], [1, 2]]}, "s.yaml")


def test_joint_reference_consistent_with_the_tool_path():
    arm = load_arm(*ARMS["paper"])
    path = CirclePath()
    ref = joint_reference(arm, path, 1.0, 1e-3)
    p = path.positions(ref.t)
    for k in range(0, len(ref.t), 50):
        np.testing.assert_allclose(arm.tool_position(ref.q[k]), p[k], atol=1e-9)
        # tool velocity J q*' equals the analytic circle velocity (eq. 25 differentiated)
        v = arm.tool_jacobian(ref.q[k]) @ ref.qd[k]
        t = ref.t[k]
        v_true = [0.45 * np.cos(1.5 * t), -0.45 * np.sin(1.5 * t), 0.0]
        if 0 < k < len(ref.t) - 1:
            np.testing.assert_allclose(v, v_true, atol=1e-5)
    assert ref.qddd.shape == ref.qdd.shape


def test_joint_reference_on_arm6_waypoints():
    arm = load_arm(*ARMS["arm6"])
    p0 = arm.tool_position(np.array([0.0, 0.4, 0.8, 0.0, 0.5, 0.0]))
    path = WaypointPath([p0, p0 + [0.0, 0.1, 0.0], p0 + [0.05, 0.1, -0.05]], 0.2)
    ref = joint_reference(arm, path, path.duration, 1e-3, seed=[0.0, 0.4, 0.8, 0.0, 0.5, 0.0])
    P = path.positions(ref.t)
    err = max(np.linalg.norm(arm.tool_position(ref.q[k]) - P[k]) for k in range(0, len(ref.t), 25))
    assert err < 1e-9
    assert np.max(np.abs(np.diff(ref.q, axis=0))) < 0.01     # continuous (no branch jumps)
