"""Observer convergence against analytic disturbances on one nominal drive (no ROS)."""
import numpy as np
import pytest

from umm_dynamics import load_drives
from umm_observer.observer import (DetectorParams, FaultDetector, ObserverParams, SlidingModeObserver,
                                   diagnosis_params)

DT = 1e-3


@pytest.fixture(scope="module")
def drive():
    # one paper drive; kv = 0 so that with alpha' > 0 the rotor speed has a closed form
    return load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"]).scaled(kv=0.0)


def analytic_run(drive, D_of_t, D_int, params, T=0.5, km_I=0.1, P=2.0):
    """alpha'(t) = a0 + ((km I - Mfr - P/ip) t - int_0^t D) / J exactly (alpha' stays > 0)."""
    obs = SlidingModeObserver(drive, params)
    a0 = 200.0
    c = km_I - drive.Mfr[0] - P / drive.ip[0]
    ts = DT * np.arange(int(round(T / DT)) + 1)
    est = []
    for k, t in enumerate(ts):
        a = a0 + (c * t - D_int(t)) / drive.J[0]
        assert a > 0
        est.append(obs.update(DT if k else 0.0, np.full(3, a), np.full(3, km_I), np.full(3, P))[0])
    return ts, np.array(est)


def lowpass(**kw):
    """The control observer: first-order LPF, phi = 2 g* h (the defaults)."""
    return ObserverParams(**kw)


def diagnosis(**kw):
    return diagnosis_params(ObserverParams(), **kw)


@pytest.mark.parametrize("variant,substeps,tau,tol", [("boundary_layer", 10, 0.001, 0.005),
                                                      ("boundary_layer", 1, 0.001, 0.02),
                                                      ("sign", 200, 0.003, 0.05),
                                                      ("tracking", 10, None, 0.005)])
def test_step_disturbance(drive, variant, substeps, tau, tol):
    D0, t1 = 0.05, 0.1      # N m rotor side, from t1 on
    params = diagnosis() if variant == "tracking" else lowpass(variant=variant, substeps=substeps,
                                                                       filter_tau=tau)
    ts, est = analytic_run(drive, None, lambda t: D0 * max(t - t1, 0.0), params)
    assert np.max(np.abs(est[ts < t1 - 0.01])) < tol * D0 + 1e-12
    settled = ts > t1 + 0.02
    assert np.max(np.abs(est[settled] - D0)) < tol * D0


def test_sine_disturbance(drive):
    A, w = 0.03, 2 * np.pi * 3.0
    ts, est = analytic_run(drive, None, lambda t: A * (1 - np.cos(w * t)) / w, lowpass())
    D = A * np.sin(w * ts)
    m = ts >= 0.05
    nrms = np.sqrt(np.mean((est[m] - D[m]) ** 2)) / np.sqrt(np.mean(D[m] ** 2))
    assert nrms < 0.03     # lag of the 1 ms LPF plus half a sample: ~ w * 1.5 ms = 2.8 %
    # the diagnosis observer: the tracking filter has no lag on a ramp, what is left is the boundary
    # layer's first-order loop (K + g*/phi = 510 1/s, 2 ms): at most w * 2 ms = 3.8 %
    ts, est = analytic_run(drive, None, lambda t: A * (1 - np.cos(w * t)) / w, diagnosis())
    nrms = np.sqrt(np.mean((est[m] - D[m]) ** 2)) / np.sqrt(np.mean(D[m] ** 2))
    assert nrms < 0.038


def test_paper_sign_observer_chatters_at_1khz(drive):
    # the plain discrete eq. 17 at the sample rate: ripple ~ g* dt J = 7e-4 N m per sample, and
    # with a 1 ms filter its estimate of a 0.05 N m step is off by more than 10 %
    ts, est = analytic_run(drive, None, lambda t: 0.05 * max(t - 0.1, 0.0),
                           lowpass(variant="sign", substeps=1, filter_tau=0.001))
    assert np.max(np.abs(est[ts > 0.15] - 0.05)) > 0.005


def test_noise_level_and_matched_bandwidth(drive):
    """White current noise of std s_I on km I: the noise level (first-difference estimate of
    z = J (K e + v)) is linear in the noise (the observer is linear inside its boundary
    layer: twice the noise, twice the level, to the sampling error of 2000 samples), zero
    without noise; the bandwidth follows noise_target^2 / (1.25 sigma^2 dt) within its bounds,
    and the estimate is smoother with a lower target."""
    def run(target, s_I):
        rng = np.random.default_rng(4)
        obs = SlidingModeObserver(drive, diagnosis(noise_target=target))
        a, c = 200.0, 0.1 - drive.Mfr[0] - 2.0 / drive.ip[0]
        est = []
        for k in range(3000):
            mt = 0.1 + drive.km[0] * s_I * rng.standard_normal(3)
            est.append(obs.update(DT if k else 0.0, np.full(3, a + c * k * DT / drive.J[0]), mt, np.full(3, 2.0)))
        return obs, np.std(np.array(est)[1000:], axis=0)
    obs, std_hi = run(0.006, 0.4)
    obs2, _ = run(0.006, 0.8)
    obs0, _ = run(0.006, 0.0)
    np.testing.assert_allclose(obs2.noise_level, 2 * obs.noise_level, rtol=0.02)
    assert np.all(obs0.noise_level < 1e-3 * obs.noise_level) and np.all(obs0.bandwidth == 400.0)
    np.testing.assert_allclose(obs.bandwidth, np.clip(0.006 ** 2 / (1.25 * obs.noise_level ** 2 * DT), 50.0, 400.0))
    obs_lo, std_lo = run(0.0003, 0.4)
    assert np.all(obs_lo.bandwidth == 50.0) and np.all(std_lo < 0.6 * std_hi)


def test_detector_flags_friction_rise_and_not_below_threshold(drive):
    d = load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"])
    det = FaultDetector(d, DetectorParams(method="window"))
    a = np.array([100.0, -50.0, 20.0])
    f = d.kv * a + d.Mfr * np.sign(a)
    for k in range(3000):
        t = k * DT
        rise = np.array([0.2, 0.2, 0.05]) if t >= 2.0 else np.array([0.05, 0.0, 0.05])
        det.update(t, rise * f, a)
    assert np.all(det.level[:2] == FaultDetector.WARN) and det.level[2] == FaultDetector.OK
    # theta crosses 0.1 when 0.05 + 0.15 (1 - exp(-t/0.1)) = 0.1 (joint1): 40.5 ms, + 20 ms hold-off
    lat = det.first_detection[0] - 2.0
    assert lat == pytest.approx(0.1 * np.log(1.5) + 0.020, abs=0.0025)
    lat2 = det.first_detection[1] - 2.0   # from 0: 0.2 (1 - exp(-t/0.1)) = 0.1 -> 69.3 ms + 20 ms
    assert lat2 == pytest.approx(0.1 * np.log(2.0) + 0.020, abs=0.0025)


def test_cusum_at_constant_speed_flags_at_the_first_sample_of_the_rise():
    """D^ = 0 until t_f, then exactly 0.2 f (+20 % friction at constant speed, D^ perfect):
    sigma = sigma_min (the healthy D^ is 0), Tc = dt (no correlation), so one sample of the
    rise adds (rise f / sigma^2)(0.2 f - rise f / 2) = 0.2 f 0.1 f / 1e-6 >> h = ln(600 / 1e-3):
    flagged at t_f exactly; a joint at +5 % (below rise / 2) never is."""
    d = load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"])
    det = FaultDetector(d, DetectorParams())
    a = np.array([100.0, -50.0, 20.0])
    f = d.kv * a + d.Mfr * np.sign(a)
    t_f = 2.0
    for k in range(2500):
        t = k * DT
        det.update(t, (np.array([0.2, 0.2, 0.05]) if k >= 2000 else np.zeros(3)) * f, a)
    np.testing.assert_allclose(det.sigma, 0.001)
    np.testing.assert_allclose(det.tc, DT)
    np.testing.assert_allclose(det.threshold_h, np.log(600.0 / DT))
    assert det.first_detection[:2].tolist() == [t_f, t_f] and np.isnan(det.first_detection[2])
    assert det.level[:2].tolist() == [FaultDetector.WARN] * 2 and det.level[2] == FaultDetector.OK


def test_constant_speed_rise_detected_within_30_ms_through_the_observer(drive):
    """The whole chain on the analytic constant-speed case with perfect measurements: a drive
    held at 100 rad/s whose friction rises 20 % at t = 2 s (its controller supplies the extra
    km I = 0.2 f, the speed stays), the diagnosis observer's D^ into the CUSUM. Reference: the
    true D = 0.2 f from t = 2 s; detection within 30 ms (the issue's target), not before."""
    d = load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"])
    obs = SlidingModeObserver(d, diagnosis())
    det = FaultDetector(d, DetectorParams())
    a = np.array([100.0, -60.0, 30.0])
    f = d.kv * a + d.Mfr * np.sign(a)
    P = np.array([2.0, -1.0, 0.5])
    est = []
    for k in range(2600):
        t = k * DT
        mt = f + P / d.ip + (0.2 * f if k >= 2000 else 0.0)      # km I holding the speed
        D = obs.update(DT if k else 0.0, a, mt, P)
        det.update(t, D, a)
        est.append(D)
    lat = det.first_detection - 2.0
    assert np.all((lat >= 0.0) & (lat <= 0.030)), lat
    np.testing.assert_allclose(est[-1], 0.2 * f, rtol=1e-3)
    np.testing.assert_allclose(det.theta, 0.2, rtol=0.02)
