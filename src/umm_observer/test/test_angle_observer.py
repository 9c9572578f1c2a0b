"""The diagnosis observer on the angle (AngleObserver, ObserverBank's default) against analytic
drive trajectories (no ROS): references are the closed-form D, the injected noise and the
encoder's own angle, never the observer's output."""
import math

import numpy as np
import pytest

from umm_dynamics import load_drives
from umm_observer.observer import AngleObserver, AngleObserverParams, DetectorParams, FaultDetector, ObserverBank

DT = 1e-3
COUNTS = 4096                         # rotor encoder of the nominal sensors (docs/sim.md)
Q = 2 * math.pi / COUNTS


@pytest.fixture(scope="module")
def drive():
    # kv = 0: with alpha' > 0 the rotor angle has a closed form
    return load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"]).scaled(kv=0.0)


def trajectory(drive, D_int, D_int2, T=0.5, km_I=0.1, P=2.0, a0=200.0):
    """(t, alpha, alpha') of J alpha'' = km I - Mfr - P/ip - D(t), exactly: alpha' = a0 + (c t -
    int D) / J, alpha = a0 t + (c t^2 / 2 - int int D) / J (alpha' stays > 0)."""
    c = km_I - drive.Mfr[0] - P / drive.ip[0]
    ts = DT * np.arange(int(round(T / DT)) + 1)
    speed = a0 + (c * ts - np.array([D_int(t) for t in ts])) / drive.J[0]
    angle = a0 * ts + (0.5 * c * ts ** 2 - np.array([D_int2(t) for t in ts])) / drive.J[0]
    assert np.all(speed > 0)
    return ts, angle, speed


def run(drive, ts, angle, speed, km_I=0.1, P=2.0, params=AngleObserverParams(), current=None):
    obs = AngleObserver(drive, params)
    out, noise = [], []
    for k in range(len(ts)):
        m = np.full(3, km_I) if current is None else current[k]
        out.append(obs.update(DT if k else 0.0, np.full(3, angle[k]), np.full(3, speed[k]), m, np.full(3, P)))
        noise.append(obs.estimate_noise)
    return np.array(out), obs, np.array(noise)


def test_step_disturbance_exact_angle(drive):
    D0, t1 = 0.05, 0.1
    ts, ang, spd = trajectory(drive, lambda t: D0 * max(t - t1, 0.0), lambda t: 0.5 * D0 * max(t - t1, 0.0) ** 2)
    est, obs, _ = run(drive, ts, ang, spd)
    assert np.max(np.abs(est[ts < t1 - 0.005])) < 1e-3 * D0
    assert np.max(np.abs(est[ts > t1 + 0.03] - D0)) < 0.005 * D0
    # exact measurements: the current's second difference is 0, the filter at its widest
    assert np.all(obs.noise_scale == obs.params.scale_min)


def test_sine_disturbance_exact_angle(drive):
    A, w = 0.03, 2 * np.pi * 3.0
    ts, ang, spd = trajectory(drive, lambda t: A * (1 - math.cos(w * t)) / w,
                              lambda t: A * (t - math.sin(w * t) / w) / w)
    est, _, _ = run(drive, ts, ang, spd)
    D = A * np.sin(w * ts)
    m = ts >= 0.05
    nrms = np.sqrt(np.mean((est[m, 0] - D[m]) ** 2)) / np.sqrt(np.mean(D[m] ** 2))
    assert nrms < 0.01        # D is a d-chain the filter tracks (ramps without lag); at 3 Hz a few per mille


def nominal_step(drive, D0, t1, km_I, T, seed):
    """The analytic step of D (D0 from t1) as the nominal sensors see it: the angle quantised to
    Q, its difference quotient as speed, 0.4 A of white current noise (seeded)."""
    ts, ang, spd = trajectory(drive, lambda t: D0 * max(t - t1, 0.0), lambda t: 0.5 * D0 * max(t - t1, 0.0) ** 2,
                              T=T, km_I=km_I)
    rng = np.random.default_rng(seed)
    angle_q = np.round(ang / Q) * Q
    speed_q = np.concatenate([[spd[0]], np.diff(angle_q) / DT])
    current = km_I + drive.km[0] * 0.4 * rng.standard_normal((len(ts), 3))
    return ts, angle_q, speed_q, current


def test_quantised_angle_and_noisy_current(drive):
    """The nominal sensors on the analytic step: angle quantised to 4096 counts per rotor turn,
    0.4 A white current noise. The measured noise scale is the injected std over the design's
    (0.4 A); the error after the step is within the std the filter reports, and far below what
    differentiating the encoder twice would give (quantum / dt^2 J = 0.15 N m)."""
    D0, t1 = 0.05, 0.1
    km_I = 0.13                                   # the speed constant after the step
    ts, angle_q, speed_q, current = nominal_step(drive, D0, t1, km_I, T=1.5, seed=3)
    est, obs, noise = run(drive, ts, angle_q, speed_q, km_I=km_I, current=current)
    np.testing.assert_allclose(obs.noise_scale, 1.0, rtol=0.1)
    late = ts > 0.6
    err = est[late] - D0
    assert np.all(np.abs(err.mean(axis=0)) < 0.1 * D0)
    std = err.std(axis=0)
    assert np.all(std < 2.0 * noise[late].mean(axis=0)) and np.all(std > 0.5 * noise[late].mean(axis=0))
    assert np.all(std < 0.2 * D0)


def test_models_switch_at_a_step(drive):
    """The IMM's slow model carries a constant D and the fast one the step: with the nominal
    sensors on the analytic step, the slow model's probability is high before the step, drops
    within a few ms of it and is back once D is constant again."""
    D0, t1, km_I = 0.05, 0.5, 0.13
    ts, angle_q, speed_q, current = nominal_step(drive, D0, t1, km_I, T=1.0, seed=5)
    obs = AngleObserver(drive)
    slow = []
    for k in range(len(ts)):
        obs.update(DT if k else 0.0, np.full(3, angle_q[k]), np.full(3, speed_q[k]), current[k], np.full(3, 2.0))
        slow.append(obs.slow_probability)
    slow = np.array(slow)
    assert np.all(slow[(ts > 0.3) & (ts < t1)].mean(axis=0) > 0.7)
    assert np.all(slow[(ts >= t1) & (ts < t1 + 0.02)].min(axis=0) < 0.2)
    assert np.all(slow[ts > t1 + 0.3].mean(axis=0) > 0.7)


def test_angle_from_the_differenced_speed_is_the_encoder_angle(drive):
    """ObserverBank without an angle integrates the speed: with a differenced encoder speed that
    is the encoder's angle again (up to rounding), so both give the same estimate."""
    ts, ang, spd = trajectory(drive, lambda t: 0.02 * t, lambda t: 0.01 * t * t)
    angle_q = np.round(ang / Q) * Q
    speed_q = np.concatenate([[0.0], np.diff(angle_q) / DT])
    with_angle, without = ObserverBank(drive), ObserverBank(drive)
    for k in range(len(ts)):
        args = (int(round(ts[k] * 1e9)), np.full(3, speed_q[k]), np.full(3, 0.1), np.full(3, 2.0))
        a = with_angle.step(*args, alpha=np.full(3, angle_q[k] - angle_q[0]))
        b = without.step(*args)
    np.testing.assert_allclose(a.ip_D_diagnosis, b.ip_D_diagnosis, rtol=1e-6, atol=1e-9)


def test_constant_speed_rise_detected_within_30_ms_through_the_bank():
    """The whole default chain (ObserverBank: angle observer, CUSUM) on the analytic
    constant-speed case with perfect measurements: drives held at constant speed whose friction
    rises 20 % at t = 2 s (the controller supplies the extra km I = 0.2 f). Reference: the true
    D = 0.2 f from t = 2 s; detection within 30 ms (the issue's target), never before."""
    d = load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"])
    bank = ObserverBank(d, detector=DetectorParams())
    a = np.array([100.0, -60.0, 30.0])
    f = d.kv * a + d.Mfr * np.sign(a)
    P = np.array([2.0, -1.0, 0.5])
    for k in range(2600):
        mt = f + P / d.ip + (0.2 * f if k >= 2000 else 0.0)
        r = bank.step(k * 1_000_000, a, mt, P, alpha=a * k * DT)
        if k < 2000:
            assert np.all(r.levels == FaultDetector.OK)
    lat = bank.detector.first_detection - 2.0
    assert np.all((lat >= 0.0) & (lat <= 0.030)), lat
    np.testing.assert_allclose(r.ip_D_diagnosis, d.ip * 0.2 * f, rtol=1e-3)


def test_bad_parameters():
    with pytest.raises(ValueError):
        AngleObserverParams(angle_resolution=0.0)
    with pytest.raises(ValueError):
        AngleObserverParams(scale_min=2.0, scale_max=1.0)
    with pytest.raises(ValueError):
        AngleObserverParams(jerk_intensities=(1e9, -1.0))
    with pytest.raises(ValueError):
        ObserverBank(load_drives("config/paper_drives.yaml", ["joint1"]), diagnosis_observer="kalman")
