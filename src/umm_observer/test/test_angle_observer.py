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


# -- the drive command (use_drive_commands) ---------------------------------------------------
def electrical_run(drive, T=1.0, seed=3, interface="voltage"):
    """A drive of eq. 1 with a known D(t) (D = 0.01 sin(2 pi 2 t) + 0.005 N m rotor) turning
    forward under a speed PI through its command, integrated here (RK4, 50 us, the plant's
    smooth Coulomb tanh(alpha'/0.1)), with the nominal sensors: the angle quantised, its
    difference quotient, 0.4 A white current noise. Returns the samples and the command held
    over the interval before each (the answer to the previous state)."""
    J, R, L, kg, kw, km, kv, Mfr = (float(getattr(drive, k)[0]) for k in ("J", "R", "L", "kg", "kw", "km", "kv", "Mfr"))
    wc = float(drive.current_bandwidth[0])
    h, n = 5e-5, int(round(T / DT))
    a = w = cur = integ = 0.0
    u = 0.0
    rows = []

    def Dfun(t):
        return 0.01 * math.sin(2 * math.pi * 2 * t) + 0.005

    def f(w_, i_, t):
        if interface == "voltage":
            V = kg * u
        else:       # the current loop of the amplifier (docs/sim.md), effort command in N m
            V = L * wc * (u / (drive.ip[0] * km) - i_) + kw * w_ + R * i_
        return (km * i_ - kv * w_ - Mfr * math.tanh(w_ / 0.1) - Dfun(t)) / J, (V - kw * w_ - R * i_) / L

    for k in range(n + 1):
        t = k * DT
        rows.append((t, a, w, cur, u, Dfun(t) + Mfr * (math.tanh(w / 0.1) - np.sign(w))))
        e = 60.0 + 30.0 * math.sin(2 * math.pi * 0.7 * t) - w
        integ += e * DT
        u = 0.05 * e + 0.5 * integ
        if interface == "effort":
            u = drive.ip[0] * km * (kg * u - kw * w) / R
        for s in range(int(round(DT / h))):
            ts = t + s * h
            k1 = f(w, cur, ts)
            k2 = f(w + h / 2 * k1[0], cur + h / 2 * k1[1], ts + h / 2)
            k3 = f(w + h / 2 * k2[0], cur + h / 2 * k2[1], ts + h / 2)
            k4 = f(w + h * k3[0], cur + h * k3[1], ts + h)
            a += h / 6 * ((w) + 2 * (w + h / 2 * k1[0]) + 2 * (w + h / 2 * k2[0]) + (w + h * k3[0]))
            w += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            cur += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    t, a, w, cur, u, D = np.array(rows).T
    assert np.all(w[t > 0.1] > 5.0)         # no reversal: the friction's sign is not in question
    return t, a, w, cur, u, D


def command_observer(drive, t, angle, speed, current, u, use, interface="voltage"):
    obs = AngleObserver(drive, AngleObserverParams(), interface)
    km = drive.km[0]
    est, cur = [], []
    for k in range(len(t)):
        c = np.full(3, u[k]) if (use and k) else None
        est.append(obs.update(DT if k else 0.0, np.full(3, angle[k]), np.full(3, speed[k]),
                              np.full(3, km * current[k]), np.zeros(3), c)[0])
        cur.append(obs.current_estimate[0])
    return np.array(est), np.array(cur)


def steady_current_error_std(drive, q, r):
    """The scalar Kalman filter's steady-state error std of I for I_k = a I_k-1 + b V (a =
    exp(-R dt / L)), model noise q, measurement noise r (A): the Riccati recursion."""
    a = math.exp(-float(drive.R[0]) * DT / float(drive.L[0]))
    P = r * r
    for _ in range(10000):
        Pp = a * a * P + q * q
        P = Pp * r * r / (Pp + r * r)
    return math.sqrt(P)


def test_command_predicts_the_current_and_lowers_the_error(drive):
    """With u the current is eq. 1's electrical solution: the filter's I^ is within a few times
    the scalar Kalman filter's steady-state std of the true current (far below the 0.4 A noise,
    and the 0.04 A bias is rejected), and the estimate's error variance drops by at least half
    the current noise's share (independent sources add in variance: the share measured on the
    same run with the exact angle and the noisy current, without the command)."""
    d = load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"])
    t, a, w, cur, u, D = electrical_run(d)
    rng = np.random.default_rng(5)
    aq = np.round(a / Q) * Q
    wq = np.concatenate([[w[0]], np.diff(aq) / DT])
    noisy = cur + 0.4 * rng.standard_normal(len(t)) + 0.04
    m = t > 0.2
    est0, _ = command_observer(d, t, aq, wq, noisy, u, False)
    est1, cur1 = command_observer(d, t, aq, wq, noisy, u, True)
    est_cur, _ = command_observer(d, t, a, w, noisy, u, False)        # the current's share alone
    theory = steady_current_error_std(d, AngleObserverParams().current_model_noise, 0.4)
    err_I = cur1[m] - cur[m]
    assert np.sqrt(np.mean(err_I ** 2)) < 3.0 * theory + 0.01 and 3.0 * theory < 0.1 * 0.4
    assert abs(np.mean(err_I)) < 0.1 * 0.04          # the measured current's bias is not in I^

    def ms(x):
        return float(np.mean((x[m] - D[m]) ** 2))
    assert ms(est1) < ms(est0) - 0.5 * ms(est_cur)
    assert ms(est_cur) > 0.2 * ms(est0)              # the share is not negligible (the test means something)


def test_current_loop_command(drive):
    """An effort command into the amplifier's current loop (wc from the drives file): I^ follows
    the exact electrical solution as closely, the D^ error is no larger than without it."""
    d = load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"])
    t, a, w, cur, u, D = electrical_run(d, T=0.6, interface="effort")
    rng = np.random.default_rng(6)
    noisy = cur + 0.4 * rng.standard_normal(len(t))
    aq = np.round(a / Q) * Q
    wq = np.concatenate([[w[0]], np.diff(aq) / DT])
    m = t > 0.2
    est0, _ = command_observer(d, t, aq, wq, noisy, u, False, "effort")
    est1, cur1 = command_observer(d, t, aq, wq, noisy, u, True, "effort")
    assert np.sqrt(np.mean((cur1[m] - cur[m]) ** 2)) < 0.05
    assert np.mean((est1[m] - D[m]) ** 2) < np.mean((est0[m] - D[m]) ** 2)


def test_without_a_command_it_is_the_measured_current():
    """command None at every sample: exactly the observer without the option (same numbers)."""
    d = load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"])
    t, a, w, cur, u, D = electrical_run(d, T=0.3)
    e0, _ = command_observer(d, t, a, w, cur, u, False)
    obs = AngleObserver(d)
    e1 = np.array([obs.update(DT if k else 0.0, np.full(3, a[k]), np.full(3, w[k]), np.full(3, d.km[0] * cur[k]),
                              np.zeros(3))[0] for k in range(len(t))])
    assert np.array_equal(e0, e1)


def test_drive_commands_pairing():
    from umm_observer.observer import DriveCommands
    c = DriveCommands()
    assert c.held_before(None) is None and c.missing == 0       # a run's first state: nothing held
    c.add(np.ones(3), 0, 0)                                      # labelled: answers state 0
    c.add(2 * np.ones(3), None, 1)                               # unlabelled: the newest state, 1
    c.add(None, 2, 2)                                            # bad: rejected
    assert np.all(c.held_before(0) == 1.0) and np.all(c.held_before(1) == 2.0)
    assert c.held_before(2) is None and c.missing == 1 and c.rejected == 1
    c.add(np.ones(3), 1, 3)                                      # answers a state already done: stale
    assert c.stale == 1 and c.used == 2


def test_drive_commands_keep_the_newest_in_any_order():
    """Out-of-order commands, a repeated stamp (the later value wins) and the keep bound: the
    pairing depends on the stamps, not on the order they came in."""
    from umm_observer.observer import DriveCommands
    c = DriveCommands(keep=3)
    for s in (5, 1, 4, 2, 3):
        c.add(np.full(3, float(s)), s, None)
    c.add(np.full(3, 40.0), 4, None)                 # the same state answered again: replaces
    assert c.held_before(2) is None and c.missing == 1            # 1 and 2: dropped by keep
    assert np.all(c.held_before(3) == 3.0)
    assert np.all(c.held_before(4) == 40.0) and np.all(c.held_before(5) == 5.0)
    assert c.used == 3 and c.held_before(6) is None
    c.add(np.ones(3), 5, None)                       # a state already done: stale
    assert c.stale == 1
    many = DriveCommands(keep=None)                  # the replay: a whole run first
    for s in range(1, 2001):
        many.add(np.full(3, float(s)), s, None)
    got = [many.held_before(s) for s in range(1, 2001, 2)]
    assert all(np.all(g == float(s)) for g, s in zip(got, range(1, 2001, 2)))
    assert many.used == 1000 and many.missing == 0 and len(many._by_stamp) == 1
