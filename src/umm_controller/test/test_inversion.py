"""The drive inverted along the reference (inversion.py) against independent references: the
armature circuit of eq. 1 integrated on its own, and the simulator's plant (the coupled arm
through its mass matrix, not the RNE of P*) driven open loop by the inverted command."""
import numpy as np
import pytest

from umm_controller.inversion import ReferenceInversion
from umm_dynamics import load_arm, load_drives
from umm_dynamics.trajectory import JointReference
from umm_sim.plant import Plant

H = 1e-3


@pytest.fixture(scope="module")
def arm():
    return load_arm("config/paper_arm.urdf", "config/paper_arm_hydro.yaml")


@pytest.fixture(scope="module")
def drives(arm):
    return load_drives("config/paper_drives.yaml", arm.joint_names)


def joint_sines(names, duration=1.0, reverse=False):
    """q_j = q0 + c t + A sin(w t): analytic q', q''; with c > A w no reversal (Coulomb = sign)."""
    t = np.arange(0.0, duration + H / 2, H)
    # the paper's range: |q'| <= 1.4 rad/s, |q''| up to 28 rad/s^2, jerk up to 900 rad/s^3
    q0, A, w = np.array([0.1, 0.4, -0.8]), np.array([0.03, 0.02, 0.015]), np.array([20.0, 30.0, 40.0])
    c = np.zeros(3) if reverse else 1.2 * A * w
    q = q0 + np.outer(t, c) + A * np.sin(np.outer(t, w))
    qd = c + A * w * np.cos(np.outer(t, w))
    qdd = -A * w ** 2 * np.sin(np.outer(t, w))
    return JointReference(names, t, q, qd, qdd)


def test_current_is_eq1_solved_on_the_reference(arm, drives):
    """I*(t_k) = (J a'' + kv a' + Mfr sign(a') + P(q*, q*', q*'')/ip) / km with P from the arm."""
    ref = joint_sines(arm.joint_names)
    inv = ReferenceInversion(arm, drives, ref)
    d = drives
    for k in (0, 137, 512, 999):
        a1, a2 = d.ip * ref.qd[k], d.ip * ref.qdd[k]
        P = arm.inverse_dynamics(ref.q[k], ref.qd[k], ref.qdd[k])
        expected = (d.J * a2 + d.kv * a1 + d.Mfr * np.sign(a1) + P / d.ip) / d.km
        np.testing.assert_allclose(inv.current(ref.t[k]), expected, rtol=1e-12)


def test_held_command_takes_the_circuit_to_the_next_current(arm, drives):
    """L I' = kg u - kw a*'(t) - R I integrated by RK4 (a*' linear within the period, as the
    reference interpolates it) from I*(t_k) under u_inv(t_k) ends at I*(t_k+1)."""
    ref = joint_sines(arm.joint_names, reverse=True)     # reversals: the Coulomb steps included
    inv = ReferenceInversion(arm, drives, ref)
    d = drives
    worst = 0.0
    for k in range(0, 990, 7):
        t0 = ref.t[k]
        u = inv.voltage(t0, H)
        current = inv.current(t0)
        n = 200
        s = H / n

        def rate(tau, i):
            a1 = d.ip * ref.sample(t0 + tau)[1]
            return (d.kg * u - d.kw * a1 - d.R * i) / d.L
        for m in range(n):
            tau = m * s
            k1 = rate(tau, current)
            k2 = rate(tau + s / 2, current + s / 2 * k1)
            k3 = rate(tau + s / 2, current + s / 2 * k2)
            k4 = rate(tau + s, current + s * k3)
            current = current + s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        target = inv.current(t0 + H)
        worst = max(worst, float(np.max(np.abs(current - target))))
    assert worst < 1e-9


def _open_loop(arm, drives, ref, command):
    """The simulator's plant (nominal arm and drives, sharp Coulomb law) started on the reference
    with I*(0), driven by command(t) held per period, no feedback: max |q - q*| (rad)."""
    plant = Plant(arm, drives, coulomb_width=1e-6)
    inv = ReferenceInversion(arm, drives, ref)
    plant.set_state(ref.q[0], ref.qd[0], inv.current(0.0))
    worst = 0.0
    for k in range(len(ref.t) - 1):
        plant.advance(command(ref.t[k]), H)
        worst = max(worst, float(np.max(np.abs(plant.q - ref.q[k + 1]))))
    return worst


def test_inverted_drive_moves_the_plant_along_the_reference(arm, drives):
    """Open loop, 1 s of a fast joint motion (q'' up to 28 rad/s^2): the inverted command keeps
    the plant on the reference within 2e-5 rad; without the inductance (the R terms of eq. 23
    on the reference + eq. 20 without L, i.e. the current's lag ignored) it drifts away."""
    ref = joint_sines(arm.joint_names)
    inv = ReferenceInversion(arm, drives, ref)
    d = drives
    inverted = _open_loop(arm, drives, ref, lambda t: inv.voltage(t, H))

    def no_inductance(t):
        a1 = d.ip * ref.sample(t)[1]
        return (d.R * d.km * inv.current(t) + d.kw * d.km * a1) / (d.kg * d.km)
    lagging = _open_loop(arm, drives, ref, no_inductance)
    assert inverted < 2e-5
    assert lagging > 50 * inverted


def test_identified_model_enters_the_current(arm, drives):
    """th = (th_f, th_h): I* grows by (th_f (kv a' + Mc) + th_h P_h/ip) / km, P_h from the arm."""
    ref = joint_sines(arm.joint_names)
    inv = ReferenceInversion(arm, drives, ref)
    d = drives
    th = np.array([[0.2, 0.1], [0.3, -0.2], [0.0, 0.5]])
    k = 421
    a1 = d.ip * ref.qd[k]
    Ph = arm.hydrodynamic_torques(ref.q[k], ref.qd[k], ref.qdd[k])
    extra = (th[:, 0] * (d.kv * a1 + d.Mfr * np.sign(a1)) + th[:, 1] * Ph / d.ip) / d.km
    np.testing.assert_allclose(inv.current(ref.t[k], th) - inv.current(ref.t[k]), extra, rtol=1e-10)


def test_hydrodynamic_torques_are_what_scaling_the_water_adds(arm):
    """P(arm.scaled(1.3, 1.3, 1.3)) - P(arm) = 0.3 hydrodynamic_torques (gravity/buoyancy aside)."""
    rng = np.random.default_rng(3)
    big = arm.scaled(drag=1.3, added_mass=1.3, added_inertia=1.3)
    for _ in range(5):
        q, qd, qdd = rng.uniform(-1, 1, 3), rng.uniform(-2, 2, 3), rng.uniform(-20, 20, 3)
        np.testing.assert_allclose(big.inverse_dynamics(q, qd, qdd) - arm.inverse_dynamics(q, qd, qdd),
                                   0.3 * arm.hydrodynamic_torques(q, qd, qdd), rtol=1e-9, atol=1e-12)


def test_reference_in_another_joint_order(arm, drives):
    """The reference (and drives) may list the joints in another order than the arm."""
    ref = joint_sines(arm.joint_names)
    order = [2, 0, 1]
    names = [arm.joint_names[i] for i in order]
    swapped = JointReference(names, ref.t, ref.q[:, order], ref.qd[:, order], ref.qdd[:, order])
    d2 = load_drives("config/paper_drives.yaml", names)
    a = ReferenceInversion(arm, drives, ref).voltage(0.3, H)
    b = ReferenceInversion(arm, d2, swapped).voltage(0.3, H)
    np.testing.assert_allclose(b, a[order], rtol=1e-12)
    with pytest.raises(ValueError):
        ReferenceInversion(arm, drives, JointReference(["a", "b", "c"], ref.t, ref.q, ref.qd, ref.qdd))


def test_payload_regressor_is_what_a_tool_mass_adds(arm, drives):
    """payload=True: the third column is (P(arm with 1 kg at the tool) - P) / ip on the reference."""
    ref = joint_sines(arm.joint_names)
    inv = ReferenceInversion(arm, drives, ref, payload=True)
    heavy = arm.with_payload(1.0)
    k = 333
    expected = (heavy.inverse_dynamics(ref.q[k], ref.qd[k], ref.qdd[k])
                - arm.inverse_dynamics(ref.q[k], ref.qd[k], ref.qdd[k])) / drives.ip
    np.testing.assert_allclose(inv.regressors(ref.t[k])[:, 2], expected, rtol=1e-9, atol=1e-12)
    assert inv.regressors(ref.t[k]).shape == (3, 3)


def test_controller_reports_the_identified_defect(arm, drives):
    """acd_observer_ff with the arm: after a step the identified factors are there for
    /diagnostics; acd_observer (no inversion) reports none."""
    from umm_controller.control import ControllerParams, TACDController
    ref = joint_sines(arm.joint_names)
    ff = TACDController(drives, ControllerParams(mode="acd_observer_ff"), arm)
    ff.set_reference(ref)
    q, qd, qdd = ref.sample(0.6)
    u = ff.step(H, q, qd, drives.ip * qd, q, qd, qdd, None, np.zeros(3), np.zeros(3), t_ref=0.6)
    assert np.all(np.isfinite(u))
    got = ff.identified(arm.joint_names)
    assert set(got) == {f"friction_defect.{j}" for j in arm.joint_names} | {"hydrodynamic_scale", "payload_kg"}
    plain = TACDController(drives, ControllerParams(mode="acd_observer"), arm)
    plain.set_reference(ref)
    assert plain.identified(arm.joint_names) == {} and plain.inversion is None


def test_absurd_reference_is_refused(arm, drives):
    """A finite but absurd reference (|q'| = 1e200 rad/s) overflows P*: ValueError, which
    controller_node counts as a dropped /reference_trajectory instead of following it."""
    ref = joint_sines(arm.joint_names, duration=0.01)
    bad = JointReference(ref.joint_names, ref.t, ref.q, ref.qd * 1e200, ref.qdd)
    with pytest.raises(ValueError, match="not finite"):
        ReferenceInversion(arm, drives, bad)


def test_current_mode_inversion_moves_the_plant_along_the_reference(arm, drives):
    """An amplifier in current mode (the plant's loop I/I* = wc/(s + wc)): the set-point of
    current_command keeps the open-loop plant on the reference like the voltage inversion;
    the controller in current mode with zero PID gains commands exactly that set-point (the
    conversion at the end of step() does not undo it)."""
    from umm_controller.control import ControllerParams, TACDController
    ref = joint_sines(arm.joint_names)
    inv = ReferenceInversion(arm, drives, ref)
    wc = drives.current_bandwidth
    plant = Plant(arm, drives, coulomb_width=1e-6, command_interface="current")
    plant.set_state(ref.q[0], ref.qd[0], inv.current(0.0))
    worst = 0.0
    for k in range(len(ref.t) - 1):
        plant.advance(inv.current_command(ref.t[k], H, wc), H)
        worst = max(worst, float(np.max(np.abs(plant.q - ref.q[k + 1]))))
    assert worst < 2e-5
    ctl = TACDController(drives, ControllerParams(mode="acd_observer_ff", kp=0.0, ki=0.0, kd=0.0,
                                                  identification=False, command_interface="current"), arm)
    ctl.set_reference(ref)
    q, qd, qdd = ref.sample(0.3)
    cmd = ctl.step(H, q, qd, drives.ip * qd, q, qd, qdd, None, np.zeros(3), np.zeros(3), t_ref=0.3)
    np.testing.assert_allclose(cmd, inv.current_command(0.3, H, wc), rtol=1e-9)


def test_a_refused_reference_time_leaves_no_trace(arm, drives):
    """A step with t_ref = nan is refused (raises) and leaves the identification as it was:
    the next steps equal those of a controller that never saw it (the fast path checks t
    before it touches any state)."""
    from umm_controller.control import ControllerParams, TACDController
    ref = joint_sines(arm.joint_names)
    a, b = (TACDController(drives, ControllerParams(mode="acd_observer_ff"), arm) for _ in range(2))
    for c in (a, b):
        c.set_reference(ref)
    q, qd, qdd = ref.sample(0.6)
    D = np.array([1e-3, -2e-3, 5e-4])
    with pytest.raises((IndexError, ValueError)):
        a.step(H, q, qd, drives.ip * qd, q, qd, qdd, None, np.zeros(3), D, t_ref=float("nan"))
    assert a.identifier.phi_f is None
    for k in range(3):
        t = 0.6 + k * H
        q, qd, qdd = ref.sample(t)
        ua = a.step(H, q, qd, drives.ip * qd, q, qd, qdd, None, np.zeros(3), D, t_ref=t)
        ub = b.step(H, q, qd, drives.ip * qd, q, qd, qdd, None, np.zeros(3), D, t_ref=t)
        assert np.all(np.isfinite(ua))
        np.testing.assert_array_equal(ua, ub)


def test_identification_without_payload_shares_the_hydrodynamic_factor(arm, drives):
    """id_payload false (no payload column) with the default id_shared: the reference is
    accepted (it raised: the shared columns named the missing payload column), th_h is one
    factor for the arm and no payload is reported."""
    from umm_controller.control import ControllerParams, TACDController
    ref = joint_sines(arm.joint_names)
    ctl = TACDController(drives, ControllerParams(mode="acd_observer_ff", id_payload=False), arm)
    ctl.set_reference(ref)
    assert ctl.identifier is not None and ctl.inversion.regressors(0.6).shape == (3, 2)
    D = np.array([2e-3, -1e-3, 5e-4])
    for k in range(400):
        t = 0.6 + k * H
        q, qd, qdd = ref.sample(t)
        u = ctl.step(H, q, qd, drives.ip * qd, q, qd, qdd, None, np.zeros(3), D, t_ref=t)
    assert np.all(np.isfinite(u))
    got = ctl.identified(arm.joint_names)
    assert "hydrodynamic_scale" in got and "payload_kg" not in got
    assert np.ptp(ctl.theta[:, 1]) == 0.0          # one shared factor in every joint's row
