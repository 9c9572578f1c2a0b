"""Property-based tests (hypothesis) of the controller cores: the adaptive compensator
(eqs. 22, 23), its filtered derivative, and the TACD's PID.

Seeded and bounded (``derandomize=True``, no example database, <= 60 examples per test).
Drives: the paper's nominal drives. Input bounds (repeated in each docstring):

- dt: 0 (first sample: no derivative yet / PID returns the previous command) or 1e-5 .. 0.02 s
  (the controller runs at 1 kHz);
- alpha': rotor speed |alpha'| <= 1e6 rad/s; P: |P| <= 1e5 N m; D^: |D^| <= 1e4 N m;
- PID: error |e| <= 1e3 rad, error rate |e'| <= 1e6 rad/s (or the backward difference),
  feed-forward |ff| <= 1e3 V, gains kp, ki in [0, 100], kd in [0, 10], u_max 10 V or none;
- every value with exact zeros (both signs), denormals (5e-324, 1e-310), log-uniform
  magnitudes from 1e-323, and sign reversals between consecutive samples.
"""
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from umm_controller.compensator import AdaptiveCompensator, FilteredDerivative
from umm_controller.pid import PID
from umm_dynamics import load_drives

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
DRIVES = os.path.join(ROOT, "config", "paper_drives.yaml")
N = 3

SEEDED = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                  suppress_health_check=[HealthCheck.too_slow])

SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 1e-310, -1e-310, 1e-160, 1e-84, 1.0, -1.0, 1e3, -1e3, 1e6, -1e6]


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


def flipped(samples, flip, index):
    """Every other sample's ``index`` entry replaced by the first one's, negated (sign reversals)."""
    if not flip:
        return samples
    first = samples[0][index]
    return [s[:index] + ((-1.0) ** k * first,) + s[index + 1:] for k, s in enumerate(samples)]


def drives():
    return load_drives(DRIVES, ["joint1", "joint2", "joint3"])


# ---------------------------------------------------------------- compensator
COMPENSATORS = {
    "eq23": dict(full=False),
    "eq22": dict(full=True),
    "eq22_no_filter": dict(full=True, derivative_tau=0.0),
    "eq22_with_estimate_derivative": dict(full=True, estimate_derivative=True),
}


@pytest.mark.parametrize("name", list(COMPENSATORS))
@SEEDED
@given(samples=st.lists(st.tuples(sample_intervals(), vectors(scalars(1e6)), vectors(scalars(1e5)),
                                  vectors(scalars(1e4))), min_size=1, max_size=8),
       flip=st.booleans())
def test_compensator_voltage_is_finite(name, samples, flip):
    """AdaptiveCompensator.voltage(alpha', P, D^, dt) is finite for dt = 0 or 1e-5 .. 0.02 s,
    |alpha'| <= 1e6 rad/s, |P| <= 1e5 N m, |D^| <= 1e4 N m (denormals, zeros, sign reversals
    of alpha' between samples), for eq. 23 and eq. 22 (with and without the derivative filter
    and the D^' term)."""
    comp = AdaptiveCompensator(drives(), **COMPENSATORS[name])
    for dt, a, P, D in flipped(samples, flip, 1):
        u = comp.voltage(a, P, D, dt)
        assert u.shape == (N,) and np.all(np.isfinite(u)), (dt, a, P, D, u)


@SEEDED
@given(a=vectors(scalars(1e6)), P=vectors(scalars(1e5)), D=vectors(scalars(1e4)))
def test_compensator_eq23_is_odd_and_affine_in_the_load(a, P, D):
    """Physics of eq. 23, u = [kv R a' + R (P/ip + D^ + Mc(a'))] / (kg km): exactly odd,
    u(-a', -P, -D^) = -u(a', P, D^), and affine in the load: u(a', P, D^) - u(a', 0, 0) =
    R (P/ip + D^) / (kg km) to rounding, for the bounds above."""
    d = drives()
    comp = AdaptiveCompensator(d)
    u = comp.voltage(a, P, D)
    assert np.all(np.isfinite(u))
    np.testing.assert_array_equal(comp.voltage(-a, -P, -D), -u)
    u0 = comp.voltage(a, np.zeros(N), np.zeros(N))
    load = d.R * (P / d.ip + D) / (d.kg * d.km)
    scale = np.abs(u0) + np.abs(load) + np.abs(u)
    np.testing.assert_allclose(u - u0, load, rtol=0, atol=1e-12 * np.max(scale) + 1e-300)


@pytest.mark.parametrize("tau", [0.0, 0.002])
@SEEDED
@given(x0=vectors(scalars(1e6)), slope=vectors(scalars(1e3)), dt=st.floats(1e-5, 0.02), steps=st.integers(1, 30))
def test_filtered_derivative_of_a_ramp(tau, x0, slope, dt, steps):
    """FilteredDerivative on x_k = x0 + slope k dt (|x0| <= 1e6, |slope| <= 1e3 per s,
    dt 1e-5 .. 0.02 s): finite, between 0 and the slope (monotone step response of
    s / (tau s + 1)), and the slope itself for tau = 0 (to the rounding of x0)."""
    f = FilteredDerivative(tau)
    f.update(x0, 0.0)
    for k in range(1, steps + 1):
        y = f.update(x0 + slope * (k * dt), dt)
        assert np.all(np.isfinite(y))
    # rounding of the samples x_k (relative, and the denormal spacing 5e-324) over dt
    tol = 1e-12 * np.abs(slope) + (4e-16 * (np.abs(x0) + np.abs(slope) * steps * dt) + 2e-323) / dt
    assert np.all(np.abs(y) <= np.abs(slope) + tol)
    assert np.all(y * slope >= -tol * np.abs(slope))
    if tau == 0.0:
        np.testing.assert_array_less(np.abs(y - slope), tol + 1e-300)


# ---------------------------------------------------------------- PID
@SEEDED
@given(gains=st.tuples(st.floats(0.0, 100.0), st.floats(0.0, 100.0), st.floats(0.0, 10.0)),
       limited=st.booleans(),
       samples=st.lists(st.tuples(sample_intervals(), vectors(scalars(1e3)),
                                  st.one_of(st.none(), vectors(scalars(1e6))), vectors(scalars(1e3))),
                        min_size=1, max_size=10),
       flip=st.booleans())
def test_pid_is_finite_and_within_its_limits(gains, limited, samples, flip):
    """PID.compute(e, dt, e', ff) is finite for dt = 0 or 1e-5 .. 0.02 s, |e| <= 1e3 rad,
    |e'| <= 1e6 rad/s or the backward difference, |ff| <= 1e3 V, kp, ki in [0, 100], kd in
    [0, 10] (denormals, zeros, sign reversals of e between samples); with u_max = 10 V and
    the integral clamp 1 V: |u| <= 10 V and |I| <= 1 V; dt = 0 returns the previous command."""
    kp, ki, kd = gains
    pid = PID(N, kp, ki, kd, u_max=10.0, i_max=1.0) if limited else PID(N, kp, ki, kd)
    prev = np.zeros(N)
    for dt, e, ed, ff in flipped(samples, flip, 1):
        u = pid.compute(e, dt, error_dot=ed, feedforward=ff)
        assert u.shape == (N,) and np.all(np.isfinite(u)), (dt, e, ed, ff, u)
        if dt == 0.0:
            np.testing.assert_array_equal(u, prev)
        if limited:
            assert np.all(np.abs(u) <= 10.0) and np.all(np.abs(pid.integral) <= 1.0), (u, pid.integral)
        prev = u


# ---------------------------------------------------------------- found by the properties
# regression (issue 12): found by the properties (issue 12): a denormal dt (with tau = 0 / the
# backward difference) overflows the derivative to inf; the PID then returns NaN, the eq. 22
# compensator +-inf; fixed by
# umm_common.timing.MIN_SAMPLE_INTERVAL (a dt below 1 ns is treated like dt = 0)
def test_denormal_sample_interval_gives_finite_commands():
    """Outside the bounds above (dt >= 1e-5 s): dt = 5e-324 s. Regression test of the fix."""
    pid = PID(N, 10.0, 0.01, 0.4, u_max=10.0)
    pid.compute(np.zeros(N), 1e-3)
    comp = AdaptiveCompensator(drives(), full=True, derivative_tau=0.0)
    comp.voltage(np.zeros(N), np.zeros(N), 0.0, 1e-3)
    with np.errstate(all="ignore"):
        u_pid = pid.compute(np.ones(N), 5e-324)
        u_comp = comp.voltage(np.ones(N), np.zeros(N), 0.0, 5e-324)
    assert np.all(np.isfinite(u_pid)) and np.all(np.isfinite(u_comp)), (u_pid, u_comp)
