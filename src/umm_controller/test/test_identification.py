"""Online identification of the degree of defect (identification.py) on synthetic signals whose
scale factors are known: recovered, tracked after a step, bounded, and idle without excitation."""
import numpy as np
import pytest

from umm_controller.identification import DefectIdentifier, IdentificationParams

H = 1e-3


def synthetic(T=3.0, seed=0):
    """Two joints; regressors like the paper's: friction kv a' + Mfr sign(a') and a hydrodynamic
    torque that follows a different frequency (rotor side, N m); a' crosses zero."""
    t = np.arange(0.0, T, H)
    a = np.stack([300 * np.sin(2.1 * t) + 50 * np.sin(9 * t), 200 * np.sin(3.3 * t + 1)], axis=1)
    friction = 0.005 * a + 0.06 * np.sign(a)
    hydro = np.stack([0.02 * np.sin(13 * t) + 0.01 * np.cos(5 * t), 0.015 * np.cos(11 * t)], axis=1)
    phi = np.stack([friction, hydro], axis=2)                  # (m, n, 2)
    return t, a, phi


def run(ident, t, a, phi, theta_of_t, noise=0.0, seed=1):
    rng = np.random.default_rng(seed)
    lp = np.zeros_like(phi[0])
    out = []
    k = 1.0 - np.exp(-H / ident.params.filter_tau) if ident.params.filter_tau > 0 else 1.0
    for i in range(len(t)):
        lp = phi[i] if i == 0 else lp + k * (phi[i] - lp)    # D^ lags like the observer's LPF
        D_hat = np.sum(lp * theta_of_t(t[i]), axis=1) + noise * rng.standard_normal(phi.shape[1])
        out.append(ident.update(H, phi[i], D_hat, a[i], t[i]).copy())
    return np.array(out)


def test_known_scale_factors_are_recovered():
    t, a, phi = synthetic()
    truth = np.array([[0.2, 0.2], [-0.1, 0.35]])
    ident = DefectIdentifier(np.sqrt(np.mean(phi ** 2, axis=0)), IdentificationParams(start=0.0))
    th = run(ident, t, a, phi, lambda _t: truth)
    np.testing.assert_allclose(th[-1], truth, atol=1e-3)    # the prior th = 0 decays as lambda^N


def test_a_step_of_the_friction_is_tracked_and_noise_averaged():
    """th_f 0 -> 0.2 at t = 1.5 s (the paper's fault), D^ with noise: exponential forgetting
    tracks with its memory h / (1 - lambda) (0.2 s) as time constant: 1 s after the step the
    error is below 0.045 (0.2 e^-1.5, what a memory of up to 0.67 s would leave)."""
    t, a, phi = synthetic()

    def truth(tt):
        return np.array([[0.2 if tt >= 1.5 else 0.0, 0.2], [0.2 if tt >= 1.5 else 0.0, 0.2]])
    ident = DefectIdentifier(np.sqrt(np.mean(phi ** 2, axis=0)), IdentificationParams(start=0.0))
    th = run(ident, t, a, phi, truth, noise=0.1 * 0.2 * 1.0)
    k = int(round(2.5 / H))
    np.testing.assert_allclose(th[k, :, 0], [0.2, 0.2], atol=0.045)
    assert np.all(np.abs(th[int(1.49 / H), :, 0]) < 0.03)      # before the step: no defect


def test_estimate_stays_in_the_box_and_covariance_bounded():
    """Absurd D^ (a factor of 50) is projected onto |th| <= bound; 2 s without excitation
    (phi = 0, a' above the dead zone) leave trace(P) <= p_max."""
    t, a, phi = synthetic(T=1.0)
    p = IdentificationParams(start=0.0, bound=0.5)
    ident = DefectIdentifier(np.sqrt(np.mean(phi ** 2, axis=0)), p)
    th = run(ident, t, a, phi, lambda _t: np.full((2, 2), 50.0))
    assert np.all(np.abs(th) <= 0.5 + 1e-12)
    for _ in range(2000):
        ident.update(H, np.zeros((2, 2)), np.zeros(2), np.full(2, 100.0))
    assert np.trace(ident.P) <= p.p_max * ident.n * (1 + 1e-9)     # p_max per joint's factors


def test_no_update_before_start_or_at_low_speed_or_nan():
    t, a, phi = synthetic(T=0.5)
    ident = DefectIdentifier(np.sqrt(np.mean(phi ** 2, axis=0)), IdentificationParams(start=1.0))
    run(ident, t, a, phi, lambda _t: np.full((2, 2), 0.3))
    assert np.all(ident.theta == 0.0)
    ident = DefectIdentifier(np.ones((2, 2)), IdentificationParams(start=0.0, min_speed=5.0))
    ident.update(H, np.ones((2, 2)), np.array([1.0, np.nan]), np.array([4.9, 100.0]))
    assert np.all(ident.theta == 0.0) and np.all(ident.updates == 0)


@pytest.mark.parametrize("bad", [dict(forgetting=0.0), dict(forgetting=1.5), dict(bound=0.0), dict(p0=-1.0)])
def test_bad_parameters_are_refused(bad):
    with pytest.raises(ValueError):
        IdentificationParams(**bad)


def test_shared_factor_recovered_from_all_joints():
    """A column shared by the joints (one hydrodynamic scale, one payload) is recovered from
    three joints' D^ together, each joint keeping its own friction factor; a joint whose
    hydrodynamic column is zero along the reference contributes only its friction."""
    t, a, phi2 = synthetic()
    a3 = np.concatenate([a, a[:, :1] * 0.7 + 20.0], axis=1)
    phi = np.concatenate([phi2, phi2[:, :1] * np.array([1.0, 0.0])], axis=1)     # joint 3: no hydro column
    truth = np.array([[0.1, 0.3], [0.25, 0.3], [-0.2, 0.3]])
    scales = np.sqrt(np.mean(phi ** 2, axis=0))
    ident = DefectIdentifier(scales, IdentificationParams(start=0.0), shared=(1,))
    th = run(ident, t, a3, phi, lambda _t: truth)
    assert ident.m == 3 + 1                      # three friction factors and one shared
    np.testing.assert_allclose(th[-1], truth, atol=2e-3)
    with pytest.raises(ValueError):
        DefectIdentifier(scales, shared=(2,))
