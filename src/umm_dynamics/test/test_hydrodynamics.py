"""umm_dynamics against independent references: Pinocchio, analytic cases, conservation laws."""
import math
import os
import textwrap

import numpy as np
import pinocchio as pin
import pytest

from umm_dynamics import load_arm
from umm_dynamics.hydrodynamics import quadratic_moments

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
CFG = os.path.join(ROOT, "config")
ARMS = [("paper_arm.urdf", "paper_arm_hydro.yaml"), ("arm6.urdf", "arm6_hydro.yaml")]
ALL_OFF = {"added_mass": False, "buoyancy": False, "gravity": False, "drag": False, "roll_drag": False}


def arm_from(urdf, hydro):
    return load_arm(os.path.join(CFG, urdf), os.path.join(CFG, hydro))


def random_states(n, count=20, seed=0):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-math.pi, math.pi, n), rng.normal(0, 1.5, n), rng.normal(0, 3.0, n)


@pytest.fixture(scope="module", params=ARMS, ids=["paper_arm", "arm6"])
def arm(request):
    return arm_from(*request.param)


def test_dry_arm_equals_pinocchio_rnea(arm):
    """All water effects off, gravity on: exactly the rigid-body RNEA of Pinocchio."""
    dry = arm.with_options(effects={**ALL_OFF, "gravity": True})
    data = arm.model.createData()
    for q, qd, qdd in random_states(arm.n):
        ref = pin.rnea(arm.model, data, q, qd, qdd)
        np.testing.assert_allclose(dry.inverse_dynamics(q, qd, qdd), ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(dry.mass_matrix(q), pin.crba(arm.model, data, q), atol=1e-10)


def _augmented_model(arm):
    """A Pinocchio model whose link inertias include the paper-form added mass and inertia."""
    model = arm.model.copy()
    model.gravity = pin.Motion.Zero()
    for h in arm.links:
        fr = model.frames[model.getFrameId(h.link, pin.BODY)]
        assert h.added_form == "paper"
        added = pin.Inertia(h.added_mass, h.center_of_buoyancy, h.added_inertia)
        model.inertias[fr.parentJoint] += fr.placement.act(added)
    return model


def test_added_mass_equals_rnea_on_augmented_model():
    arm = arm_from(*ARMS[0])
    wet = arm.with_options(effects={**ALL_OFF, "added_mass": True})
    aug = _augmented_model(arm)
    data = aug.createData()
    for q, qd, qdd in random_states(arm.n, seed=1):
        np.testing.assert_allclose(wet.inverse_dynamics(q, qd, qdd), pin.rnea(aug, data, q, qd, qdd),
                                   rtol=0, atol=1e-10)
        np.testing.assert_allclose(wet.mass_matrix(q), pin.crba(aug, data, q), atol=1e-10)


def test_anisotropic_added_mass_conserves_energy(arm):
    """Kirchhoff added mass (the 6x6 form, with Munk moments) does no work of its own:
    qd . tau = d/dt (1/2 qd' M(q) qd) = qd' M qdd + 1/2 qd' (dM/dt) qd."""
    wet = arm.with_options(effects={**ALL_OFF, "added_mass": True})
    for q, qd, qdd in random_states(arm.n, count=10, seed=2):
        h = 1e-6
        dM = (wet.mass_matrix(q + h * qd) - wet.mass_matrix(q - h * qd)) / (2 * h)
        power = qd @ wet.inverse_dynamics(q, qd, qdd)
        expected = qd @ wet.mass_matrix(q) @ qdd + 0.5 * qd @ dM @ qd
        assert power == pytest.approx(expected, rel=1e-6, abs=1e-8)


def test_diagonal6_isotropic_equals_paper_form(tmp_path):
    """The 6x6 form with equal translational masses is the paper's scalar form."""
    hydro = open(os.path.join(CFG, "paper_arm_hydro.yaml")).read()
    iso = hydro
    for m, (a, b, c) in (("0.1", ("1.5e-4", "1.5e-4", "1.0e-4")), ("1.075", ("1.4e-3", "0.026", "0.026"))):
        iso = iso.replace(f"{{form: paper, mass: {m}, inertia: [{a}, {b}, {c}]}}",
                          f"{{form: diagonal6, diagonal: [{m}, {m}, {m}, {a}, {b}, {c}]}}")
    assert iso != hydro
    p = tmp_path / "iso.yaml"
    p.write_text(iso)
    a = arm_from(*ARMS[0])
    b = load_arm(os.path.join(CFG, "paper_arm.urdf"), str(p))
    for q, qd, qdd in random_states(3, count=5, seed=3):
        np.testing.assert_allclose(a.inverse_dynamics(q, qd, qdd), b.inverse_dynamics(q, qd, qdd), atol=1e-12)


SINGLE_LINK_URDF = """<?xml version="1.0"?>
<robot name="one">
  <link name="base"/>
  <joint name="j" type="revolute"><parent link="base"/><child link="rod"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/><limit lower="-10" upper="10" effort="1" velocity="1"/></joint>
  <link name="rod"><inertial><origin xyz="{half} 0 0"/><mass value="{m}"/>
    <inertia ixx="1e-3" iyy="0.02" izz="0.02" ixy="0" ixz="0" iyz="0"/></inertial></link>
</robot>
"""


def single_link(tmp_path, law="quadratic", coef=0.6, l=0.5, r=0.05, m=3.0, volume=None, segments="closed_form",
                roll=0.0, effects=None, joint_axis="0 0 1"):
    urdf = tmp_path / "one.urdf"
    urdf.write_text(SINGLE_LINK_URDF.format(half=l / 2, m=m).replace('axis xyz="0 0 1"', f'axis xyz="{joint_axis}"'))
    eff = effects or {"added_mass": False, "buoyancy": False, "gravity": False, "drag": True, "roll_drag": True}
    vol = f"volume: {volume}, " if volume is not None else ""
    hydro = tmp_path / "one.yaml"
    hydro.write_text(textwrap.dedent(f"""
        water: {{density: 1000.0}}
        effects: {{{', '.join(f'{k}: {str(v).lower()}' for k, v in eff.items())}}}
        links:
          rod:
            cylinder: {{radius: {r}, length: {l}, axis: [1.0, 0.0, 0.0]}}
            buoyancy: {{{vol}center: [{l / 2}, 0.0, 0.0]}}
            added_mass: {{form: none}}
            drag: {{law: {law}, coefficient: {coef}, roll_coefficient: {roll}, segments: {segments}}}
        """))
    return load_arm(str(urdf), str(hydro))


def test_spinning_link_quadratic_drag_analytic(tmp_path):
    """One link spinning at w about its joint: P = rho k r w^2 l^4 / 4 (per-length force
    0.5 rho k (2r) v^2 with v = w s)."""
    rho, k, r, l = 1000.0, 0.6, 0.05, 0.5
    arm = single_link(tmp_path, coef=k, l=l, r=r)
    for w in (0.3, 1.0, -2.5):
        P = arm.inverse_dynamics([0.4], [w], [0.0])[0]
        assert P == pytest.approx(math.copysign(rho * k * r * w * w * l ** 4 / 4, w), rel=1e-12)


def test_spinning_link_linear_drag_analytic(tmp_path):
    """Linear law c v per length: P = c w l^3 / 3."""
    c, l = 7.5, 0.5
    arm = single_link(tmp_path, law="linear", coef=c, l=l)
    for w in (0.3, -1.7):
        assert arm.inverse_dynamics([0.0], [w], [0.0])[0] == pytest.approx(c * w * l ** 3 / 3, rel=1e-12)


def test_roll_drag_analytic(tmp_path):
    """Spinning about its own axis: M_L = pi rho kL r^4 l w|w| (NOTES.md section 2)."""
    rho, kL, r, l = 1000.0, 0.12, 0.05, 0.5
    arm = single_link(tmp_path, roll=kL, joint_axis="1 0 0")
    for w in (2.0, -0.7):
        P = arm.inverse_dynamics([0.0], [w], [0.0])[0]
        assert P == pytest.approx(math.pi * rho * kL * r ** 4 * l * w * abs(w), rel=1e-12)


def test_current_on_resting_link(tmp_path):
    """A resting link in a uniform current U normal to it: the joint holds
    integral s * 0.5 rho k 2r U^2 ds = rho k r U^2 l^2 / 2 against the water."""
    rho, k, r, l, U = 1000.0, 0.6, 0.05, 0.5, 0.3
    arm = single_link(tmp_path, coef=k, l=l, r=r).with_options(current=[0.0, U, 0.0])
    P = arm.inverse_dynamics([0.0], [0.0], [0.0])[0]
    # the water pushes the rod toward +y, a positive moment about +z; the joint must hold -that
    assert P == pytest.approx(-rho * k * r * U ** 2 * l ** 2 / 2, rel=1e-12)


def test_buoyancy_not_neutral_matches_pinocchio_gravity(tmp_path):
    """V != m/rho, centre of buoyancy = centre of mass: gravity plus buoyancy is Pinocchio's
    generalized gravity of a body of mass m - rho V."""
    m, V, l = 3.0, 2.0e-3, 0.5
    eff = {"added_mass": False, "buoyancy": True, "gravity": True, "drag": False, "roll_drag": False}
    arm = single_link(tmp_path, m=m, volume=V, effects=eff, joint_axis="0 1 0")
    model = arm.model.copy()
    model.inertias[1] = pin.Inertia(m - 1000.0 * V, np.array([l / 2, 0, 0]), np.diag([1e-3, 0.02, 0.02]))
    data = model.createData()
    for q in (0.0, 0.7, -2.0):
        ref = pin.computeGeneralizedGravity(model, data, np.array([q]))
        np.testing.assert_allclose(arm.inverse_dynamics([q], [0.0], [0.0]), ref, atol=1e-12)


def test_paper_arm_neutral_buoyancy_cancels_gravity():
    arm = arm_from(*ARMS[0])
    for q, qd, qdd in random_states(3, count=5):
        parts = arm.breakdown(q, qd, qdd)
        np.testing.assert_allclose(parts["gravity"] + parts["buoyancy"], 0.0, atol=1e-12)
        np.testing.assert_allclose(sum(parts.values()), arm.inverse_dynamics(q, qd, qdd), atol=1e-12)


def test_segments_converge_to_closed_form_as_one_over_n_squared(arm):
    rng = np.random.default_rng(4)
    q, qd = rng.uniform(-2, 2, arm.n), rng.normal(0, 1.5, arm.n)
    zero = np.zeros(arm.n)
    exact = arm.with_options(segments=0).breakdown(q, qd, zero)["drag"]
    errors = []
    for N in (8, 16, 32, 64):
        errors.append(np.max(np.abs(arm.with_options(segments=N).breakdown(q, qd, zero)["drag"] - exact)))
    ratios = [errors[i] / errors[i + 1] for i in range(len(errors) - 1)]
    assert errors[-1] < 1e-3 * np.max(np.abs(exact))
    for ratio in ratios:
        assert 3.5 < ratio < 4.5, (errors, ratios)


def test_quadratic_moments_against_quadrature_including_degenerate_cases():
    rng = np.random.default_rng(5)
    cases = [(rng.normal(size=3), rng.normal(size=3), 0.7) for _ in range(20)]
    a = rng.normal(size=3)
    cases += [(a, -2.0 * a, 1.0),          # v_n passes through zero inside the link (kink)
              (a, 1e-5 * rng.normal(size=3), 0.5),  # nearly pure translation
              (np.zeros(3), a, 0.5),       # pure rotation about the joint
              (a, np.zeros(3), 0.5)]
    x, w = np.polynomial.legendre.leggauss(200)
    for a, b, l in cases:
        # composite Gauss-Legendre on 50 panels: accurate to ~1e-12 even with the kink
        ref = np.zeros(3)
        edges = np.linspace(0.0, l, 51)
        for lo, hi in zip(edges[:-1], edges[1:]):
            s = 0.5 * (hi - lo) * x + 0.5 * (hi + lo)
            f = np.linalg.norm(a[None, :] + s[:, None] * b[None, :], axis=1)
            for m in range(3):
                ref[m] += 0.5 * (hi - lo) * np.sum(w * f * s ** m)
        got = np.array(quadratic_moments(a, b, l))
        np.testing.assert_allclose(got, ref, rtol=1e-8, atol=1e-12)


def test_drag_only_dissipates(arm):
    for q, qd, _ in random_states(arm.n, count=50, seed=6):
        parts = arm.breakdown(q, qd, np.zeros(arm.n))
        assert qd @ parts["drag"] > 0.0
        assert qd @ parts["roll_drag"] >= 0.0


def test_forward_inverts_inverse_dynamics(arm):
    for q, qd, qdd in random_states(arm.n, seed=7):
        tau = arm.inverse_dynamics(q, qd, qdd)
        np.testing.assert_allclose(arm.forward_dynamics(q, qd, tau), qdd, rtol=1e-9, atol=1e-9)


def test_tool_position_matches_pinocchio(arm):
    data = arm.model.createData()
    fid = arm.model.getFrameId(arm.tool_frame)
    for q, _, _ in random_states(arm.n, count=5, seed=8):
        pin.framesForwardKinematics(arm.model, data, q)
        np.testing.assert_allclose(arm.tool_position(q), data.oMf[fid].translation, atol=1e-12)
        h = 1e-7
        num = np.column_stack([(arm.tool_position(q + h * e) - arm.tool_position(q - h * e)) / (2 * h)
                               for e in np.eye(arm.n)])
        np.testing.assert_allclose(arm.tool_jacobian(q), num, atol=1e-6)


def test_paper_arm_zero_configuration():
    arm = arm_from(*ARMS[0])
    assert arm.joint_names == ["joint1", "joint2", "joint3"]
    np.testing.assert_allclose(arm.tool_position(np.zeros(3)), [1.0, 0.0, 0.05], atol=1e-15)


def test_scaled_plant_scales_drag_and_added_mass():
    arm = arm_from(*ARMS[0])
    plant = arm.scaled(drag=1.2, added_mass=1.2, added_inertia=1.2)
    for q, qd, qdd in random_states(3, count=5, seed=9):
        a, b = arm.breakdown(q, qd, qdd), plant.breakdown(q, qd, qdd)
        np.testing.assert_allclose(b["drag"], 1.2 * a["drag"], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(b["added_mass"], 1.2 * a["added_mass"], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(b["rigid_body"], a["rigid_body"], rtol=1e-12, atol=1e-14)


def test_payload_is_a_point_mass_at_the_tool():
    """Payload m at the tool of the paper arm at rest, links horizontal: joint 2 holds m g l."""
    arm = arm_from(*ARMS[0])
    loaded = arm.with_payload(2.0)
    dP = loaded.inverse_dynamics(np.zeros(3), np.zeros(3), np.zeros(3)) - arm.inverse_dynamics(
        np.zeros(3), np.zeros(3), np.zeros(3))
    g = 9.81
    # joint axes +y, tool at +x: gravity (-z) on the payload gives a moment -(x) x (-z)... sign from Pinocchio
    model = arm.model.copy()
    fr = model.frames[model.getFrameId("tool")]
    model.inertias[fr.parentJoint] += fr.placement.act(pin.Inertia(2.0, np.zeros(3), np.zeros((3, 3))))
    model_dry = arm.model
    ref = pin.computeGeneralizedGravity(model, model.createData(), np.zeros(3)) - pin.computeGeneralizedGravity(
        model_dry, model_dry.createData(), np.zeros(3))
    np.testing.assert_allclose(dP, ref, atol=1e-12)
    assert abs(dP[1]) == pytest.approx(2.0 * g * 1.0, rel=1e-3)
