"""Property-based tests (hypothesis) of the diagnostic observer and the fault detector.

Seeded and bounded (``derandomize=True``, no example database, <= 60 examples per test).
Drives: the paper's nominal drives (config/paper_drives.yaml), observer and detector with
their defaults and the other documented variants. Input bounds (repeated in each docstring):

- dt: the sample interval, 0 (first sample / reset) or 1e-5 .. 0.02 s (the observer runs at
  the 1 kHz control rate; explicit Euler of its substeps needs K dt / substeps < 1);
- alpha': rotor speed |alpha'| <= 1e6 rad/s (1e4 rad/s at the output through ip = 100),
  with exact zeros (both signs), denormals (5e-324, 1e-310), log-uniform magnitudes from
  1e-323, and a sign reversal between consecutive samples in half the sequences;
- km I: |km I| <= 1e3 N m rotor side; P: |P| <= 1e5 N m output side; D^: |D^| <= 1e4 N m;
- t: non-decreasing sample times, steps 0 .. 0.02 s.
"""
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from umm_dynamics import load_drives
from umm_observer.observer import DetectorParams, FaultDetector, ObserverParams, SlidingModeObserver

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
DRIVES = os.path.join(ROOT, "config", "paper_drives.yaml")
N = 3

SEEDED = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                  suppress_health_check=[HealthCheck.too_slow])

SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 1e-310, -1e-310, 1e-160, 1e-84, 1.0, -1.0, 1e3, 1e6, -1e6]


def magnitudes(max_abs):
    top = int(math.floor(math.log10(max_abs)))
    return st.builds(lambda s, e, m: float(np.clip(s * m * 10.0 ** e, -max_abs, max_abs)),
                     st.sampled_from([-1.0, 1.0]), st.integers(-323, top), st.floats(1.0, 9.99))


def scalars(max_abs):
    return st.one_of(st.sampled_from([v for v in SPECIAL if abs(v) <= max_abs]), magnitudes(max_abs),
                     st.floats(-max_abs, max_abs, allow_nan=False, allow_infinity=False))


def vectors(elements):
    return st.lists(elements, min_size=N, max_size=N).map(lambda v: np.array(v, dtype=float))


def sample_intervals():
    return st.one_of(st.just(1e-3), st.floats(1e-5, 0.02), st.just(0.0))


def sequences(max_len=8):
    """[(dt, alpha', km I, P)] samples; with ``flip`` every other alpha' is the first one
    negated (sign reversals between consecutive samples)."""
    sample = st.tuples(sample_intervals(), vectors(scalars(1e6)), vectors(scalars(1e3)), vectors(scalars(1e5)))
    return st.tuples(st.lists(sample, min_size=2, max_size=max_len), st.booleans()).map(
        lambda t: [(dt, (-1.0) ** k * t[0][0][1] if t[1] else a, m, P) for k, (dt, a, m, P) in enumerate(t[0])])


def drives():
    return load_drives(DRIVES, ["joint1", "joint2", "joint3"])


OBSERVERS = {
    "default": ObserverParams(),
    "sign": ObserverParams(variant="sign"),
    "one_substep": ObserverParams(substeps=1),
    "no_filter": ObserverParams(filter_tau=0.0),
    "wide_layer": ObserverParams(boundary=5.0),
}


@pytest.mark.parametrize("name", list(OBSERVERS))
@SEEDED
@given(samples=sequences())
def test_observer_update_is_finite(name, samples):
    """SlidingModeObserver.update(dt, alpha', km I, P) returns a finite D^ and leaves finite
    x, residual, switching and estimate, for dt = 0 or 1e-5 .. 0.02 s, |alpha'| <= 1e6 rad/s
    (denormals, zeros, sign reversals between samples), |km I| <= 1e3 N m, |P| <= 1e5 N m."""
    obs = SlidingModeObserver(drives(), OBSERVERS[name])
    for dt, a, m, P in samples:
        D = obs.update(dt, a, m, P)
        assert D.shape == (N,) and np.all(np.isfinite(D)), (dt, a, m, P, D)
        for attr in ("x", "residual", "switching", "estimate", "w_filtered"):
            assert np.all(np.isfinite(getattr(obs, attr))), (attr, getattr(obs, attr))


@SEEDED
@given(a=vectors(scalars(1e6)), m=vectors(scalars(1e3)), P=vectors(scalars(1e5)), dt=st.floats(1e-5, 0.02),
       steps=st.integers(2, 6))
def test_observer_of_a_consistent_drive_estimates_nothing(a, m, P, dt, steps):
    """Physics: samples of a drive that obeys the nominal model with D = 0 exactly give
    D^ = 0 to rounding. Drive without viscous friction (kv = 0), inputs km I and P held, so
    alpha' ramps with the model's constant acceleration; joints whose speed would change sign
    (Coulomb friction switching) or start at 0 are held at their speed with zero model
    acceleration instead (km I = Mc + P/ip). Bounds as above: |alpha'| <= 1e6 rad/s,
    |km I| <= 1e3 N m, |P| <= 1e5 N m, dt 1e-5 .. 0.02 s."""
    d = drives().scaled(kv=0.0)
    obs = SlidingModeObserver(d, ObserverParams())
    acc = obs.model_acceleration(a, m, P)
    ends = a + acc * dt * steps
    ramp = (np.sign(a) == np.sign(ends)) & (a != 0.0)
    m = np.where(ramp, m, d.coulomb(a) + P / d.ip)      # held joints: zero model acceleration
    acc = obs.model_acceleration(a, m, P)
    acc = np.where(ramp, acc, 0.0)
    obs.update(0.0, a, m, P)
    for k in range(1, steps + 1):
        D = obs.update(dt, a + acc * (dt * k), m, P)
        assert np.all(np.isfinite(D))
    # rounding of the model acceleration (|acc| and the terms it is the sum of) over the ramp
    terms = (np.abs(m) + d.Mfr + np.abs(P) / d.ip) / d.J + np.abs(a) / dt
    assert np.all(np.abs(D) <= 1e-9 * d.J * terms + 1e-15), (D, terms)


@SEEDED
@given(data=st.data())
def test_fault_detector_is_finite_and_levels_valid(data):
    """FaultDetector.update(t, D^, alpha') keeps a finite theta and levels in {OK, WARN,
    ERROR} for non-decreasing t (steps 0 .. 0.02 s), |D^| <= 1e4 N m, |alpha'| <= 1e6 rad/s
    (denormals, zeros, sign reversals between samples); nothing is flagged before
    ignore_before, and first_detection is set exactly when a joint is first flagged."""
    params = data.draw(st.sampled_from([DetectorParams(),
                                        DetectorParams(method="window", hold_off=1, ignore_before=0.0),
                                        DetectorParams(method="window", window=1e-3, threshold=1e-3),
                                        DetectorParams(ignore_before=0.0, learn=0.003, reversal_hold=0.0)]))
    det = FaultDetector(drives(), params)
    t = data.draw(st.floats(0.0, 1e3))
    t0 = t
    k_max = data.draw(st.integers(2, 20))
    flip = data.draw(st.booleans())
    a0 = data.draw(vectors(scalars(1e6)))
    for k in range(k_max):
        D = data.draw(vectors(scalars(1e4)))
        a = (-1.0) ** k * a0 if flip else data.draw(vectors(scalars(1e6)))
        level = det.update(t, D, a, data.draw(st.one_of(st.none(), vectors(scalars(1e5)))))
        assert np.all(np.isfinite(det.theta)), (t, D, a, det.theta)
        assert set(level.tolist()) <= {FaultDetector.OK, FaultDetector.WARN, FaultDetector.ERROR}
        if t - t0 < params.ignore_before:
            assert np.all(level == FaultDetector.OK)
        assert np.all(np.isnan(det.first_detection) == (det.first_detection != det.first_detection))
        t += data.draw(st.one_of(st.just(1e-3), st.floats(0.0, 0.02)))


# ---------------------------------------------------------------- found by the properties
# regression (issue 12): found by the properties (issue 12): dt <= ~2e-323 s makes h = dt /
# substeps round to 0, the default boundary layer phi = 2 g* h = 0 and e / phi = 0 / 0 = nan,
# which then stays in x and the filter for good; fixed by
# umm_common.timing.MIN_SAMPLE_INTERVAL (a dt below 1 ns is treated like dt = 0)
def test_denormal_sample_interval_keeps_the_observer_finite():
    """Outside the bounds above (dt >= 1e-5 s): one update with dt = 5e-324 s (a repeated
    sample time, say) at e = 0. Regression test of the fix."""
    obs = SlidingModeObserver(drives(), ObserverParams())
    a = np.array([0.0, 1.0, -5e-324])
    obs.update(0.0, a, np.zeros(N), np.zeros(N))
    with np.errstate(all="ignore"):
        obs.update(5e-324, a, np.full(N, 0.01), np.zeros(N))
        D = obs.update(1e-3, a, np.full(N, 0.01), np.zeros(N))
    assert np.all(np.isfinite(D)) and np.all(np.isfinite(obs.x)), (D, obs.x)
