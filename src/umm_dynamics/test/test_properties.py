"""Property-based tests (hypothesis) of the arm kernels: inverse dynamics, mass matrix, the
closed-form drag moments, forward dynamics and the Cholesky solve.

Seeded and bounded (``derandomize=True``, no example database, <= 80 examples per test), so
every run checks the same inputs and the file takes a few seconds once numba's cache is warm.

Input bounds (the documented domain of each property, repeated in each docstring):

- q: any finite angle; drawn from [-1e6, 1e6] rad plus 1e300 (revolute joints only: the
  kernel uses cos/sin of q).
- q': |q'_i| <= 1e6 rad/s, with exact zeros (both signs), denormals (5e-324, 1e-310), the
  values that underflowed before issue 12 (1e-82 .. 1e-160) and log-uniform magnitudes from
  1e-323 up; separately the largest finite velocities (1e150, 1e300, 1.797e308).
- q'': |q''_i| <= 1e6 rad/s^2, same special values.
"""
import functools
import math
import os
import tempfile

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from umm_dynamics import hydrodynamics as hd
from umm_dynamics import load_arm

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
CFG = os.path.join(ROOT, "config")

SEEDED = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                  suppress_health_check=[HealthCheck.too_slow])

# ---------------------------------------------------------------- strategies
SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 1e-310, -1e-310, 2.2250738585072014e-308, 1e-300, 1e-160,
           -1e-150, 1e-100, -1e-82, 1e-20, 1.0, -1.0, 1e3, 1e6, -1e6]


def magnitudes(max_abs):
    """Signed log-uniform magnitudes 1e-323 .. max_abs (hits every exponent range)."""
    top = int(math.floor(math.log10(max_abs)))
    return st.builds(lambda s, e, m: min(s * m * 10.0 ** e, max_abs) if s > 0 else max(s * m * 10.0 ** e, -max_abs),
                     st.sampled_from([-1.0, 1.0]), st.integers(-323, top), st.floats(1.0, 9.99))


def scalars(max_abs=1e6):
    """Finite scalars in [-max_abs, max_abs]: special values, log-uniform magnitudes, uniform."""
    return st.one_of(st.sampled_from([v for v in SPECIAL if abs(v) <= max_abs]), magnitudes(max_abs),
                     st.floats(-max_abs, max_abs, allow_nan=False, allow_infinity=False))


def vectors(n, elements):
    return st.lists(elements, min_size=n, max_size=n).map(lambda v: np.array(v, dtype=float))


def angles():
    return st.one_of(st.floats(-math.pi, math.pi), st.floats(-1e6, 1e6), st.sampled_from([0.0, 1e300, -1e300]))


# ---------------------------------------------------------------- arms
@functools.lru_cache(maxsize=None)
def arm(name):
    """The arms under test: the paper's (closed form, N segments, linear law, with a water
    current, the simulator's +20 % plant) and the 6-joint arm (closed form, segments)."""
    paper = load_arm(os.path.join(CFG, "paper_arm.urdf"), os.path.join(CFG, "paper_arm_hydro.yaml"))
    arm6 = load_arm(os.path.join(CFG, "arm6.urdf"), os.path.join(CFG, "arm6_hydro.yaml"))
    if name == "paper":
        return paper
    if name == "paper_segments":
        return paper.with_options(segments=10)
    if name == "paper_plant":
        return paper.scaled(1.2, 1.2, 1.2)
    if name == "paper_current":
        return paper.with_options(current=[0.3, -0.2, 0.1])
    if name == "paper_linear":
        text = open(os.path.join(CFG, "paper_arm_hydro.yaml")).read()
        linear = text.replace("law: quadratic, coefficient: 0.6", "law: linear, coefficient: 5.0")
        assert linear != text
        d = tempfile.mkdtemp(prefix="umm_props_")
        p = os.path.join(d, "linear.yaml")
        with open(p, "w") as f:
            f.write(linear)
        return load_arm(os.path.join(CFG, "paper_arm.urdf"), p)
    if name == "arm6":
        return arm6
    if name == "arm6_segments":
        return arm6.with_options(segments=7)
    raise KeyError(name)


ARMS = ["paper", "paper_segments", "paper_plant", "paper_current", "paper_linear", "arm6", "arm6_segments"]
STILL_WATER = [a for a in ARMS if a != "paper_current"]


def state(n, v_max=1e6, a_max=1e6):
    return st.tuples(vectors(n, angles()), vectors(n, scalars(v_max)), vectors(n, scalars(a_max)))


def n_of(name):
    return 6 if name.startswith("arm6") else 3


# ---------------------------------------------------------------- inverse dynamics
@pytest.mark.parametrize("name", ARMS)
@SEEDED
@given(data=st.data())
def test_inverse_dynamics_is_finite(name, data):
    """P = inverse_dynamics(q, q', q'') is finite (no exception) for every finite q, |q'| <= 1e6
    rad/s and |q''| <= 1e6 rad/s^2, denormals and exact zeros included (issue 12: the
    closed-form drag divided by C*C, which underflowed to 0 for |q'| ~ 1e-82 .. 1e-150)."""
    a = arm(name)
    q, qd, qdd = data.draw(state(a.n))
    P = a.inverse_dynamics(q, qd, qdd)
    assert P.shape == (a.n,) and np.all(np.isfinite(P)), (q, qd, qdd, P)


@pytest.mark.parametrize("name", ARMS)
@SEEDED
@given(data=st.data())
def test_inverse_dynamics_scales_exactly_for_tiny_velocities(name, data):
    """At q'' = 0 and zero gravity, buoyancy and current, P(q, q') is homogeneous of degree 2
    in q' (velocity products and quadratic drag) or 1 and 2 (linear drag): for q' =
    2^-k q'_0 with a power-of-two scale, the quadratic-law torque is exactly 4^-k P(q, q'_0)
    as long as nothing underflows. Checks the small-velocity branch against the ordinary one.
    Bounds: |q'_0| in [1e-3, 10] rad/s, k in [50, 450]."""
    if name in ("paper_linear", "paper_current"):
        return
    a = arm(name).with_options(effects={"gravity": False, "buoyancy": False})
    q = data.draw(vectors(a.n, st.floats(-math.pi, math.pi)))
    qd0 = data.draw(vectors(a.n, st.one_of(st.floats(1e-3, 10.0), st.floats(-10.0, -1e-3))))
    k = data.draw(st.integers(50, 450))
    P0 = a.inverse_dynamics(q, qd0, np.zeros(a.n))
    P = a.inverse_dynamics(q, np.ldexp(qd0, -k), np.zeros(a.n))
    expect = np.ldexp(P0, -2 * k)
    assert np.all(np.isfinite(P))
    # exact but for rounding inside the RNEA sums (not in the drag moments, which scale exactly)
    np.testing.assert_allclose(P, expect, rtol=1e-12, atol=np.ldexp(1e-12 * np.max(np.abs(P0)), -2 * k))


@pytest.mark.parametrize("name", ["paper", "paper_segments", "paper_plant", "arm6", "arm6_segments"])
@settings(max_examples=30, deadline=None, derandomize=True, database=None)
@given(data=st.data())
def test_inverse_dynamics_largest_velocities_do_not_raise(name, data):
    """The largest finite velocities (1e150, 1e300, 1.797e308, any sign, mixed with ordinary
    ones): no exception; finite while every |q'| <= 1e150 (the true torque is ~1e301 at most
    for these arms); inf/nan only beyond, where the true value (~q'^2) overflows."""
    a = arm(name)
    big = st.sampled_from([1e150, -1e150, 1e300, -1e300, 1.7976931348623157e308, -1.7976931348623157e308])
    q = data.draw(vectors(a.n, st.floats(-math.pi, math.pi)))
    qd = data.draw(vectors(a.n, st.one_of(big, scalars(1e3))))
    qdd = data.draw(vectors(a.n, scalars(1e3)))
    P = a.inverse_dynamics(q, qd, qdd)
    if np.max(np.abs(qd)) <= 1e150:
        assert np.all(np.isfinite(P)), (qd, P)


def test_inverse_dynamics_regression_issue12_values():
    """Issue 12 item 1: q' = 1e-100 on every joint raised ZeroDivisionError; the torque is the
    q'^2 scaling of the one at q' = 1 (zero gravity/buoyancy)."""
    a = arm("paper")
    q = np.array([0.3, -0.4, 0.9])
    P = a.inverse_dynamics(q, np.full(3, 1e-100), np.zeros(3))
    assert np.all(np.isfinite(P))
    quiet = a.with_options(effects={"gravity": False, "buoyancy": False})
    for v in (1e-82, 1e-100, 1e-150, 1e-160, 5e-324, 1e150):
        P = quiet.inverse_dynamics(q, np.full(3, v), np.zeros(3))
        assert np.all(np.isfinite(P))
    P1 = quiet.inverse_dynamics(q, np.ones(3), np.zeros(3))
    for e in (-272, -332, -498):   # 2^-272 ~ 1.3e-82, 2^-498 ~ 1.2e-150
        np.testing.assert_allclose(quiet.inverse_dynamics(q, np.full(3, 2.0 ** e), np.zeros(3)),
                                   P1 * 2.0 ** (2 * e), rtol=1e-12)
    np.testing.assert_allclose(quiet.inverse_dynamics(q, np.full(3, 2.0 ** 500), np.zeros(3)),
                               P1 * 2.0 ** 1000, rtol=1e-12)


# ---------------------------------------------------------------- static torque and drag power
@pytest.mark.parametrize("name", STILL_WATER)
@SEEDED
@given(data=st.data())
def test_static_torque_is_independent_of_the_drag_law(name, data):
    """inverse_dynamics(q, 0, 0) with drag on equals the static torque (gravity plus buoyancy)
    exactly: the same with drag and roll drag off, with N segments instead of the closed form,
    and the sum of breakdown's gravity and buoyancy parts (to rounding). Any finite q."""
    a = arm(name)
    q = data.draw(vectors(a.n, angles()))
    z = np.zeros(a.n)
    P = a.inverse_dynamics(q, z, z)
    dry = a.with_options(effects={"drag": False, "roll_drag": False}).inverse_dynamics(q, z, z)
    np.testing.assert_array_equal(P, dry)
    np.testing.assert_array_equal(P, a.with_options(segments=5).inverse_dynamics(q, z, z))
    np.testing.assert_array_equal(P, a.with_options(segments=0).inverse_dynamics(q, z, z))
    parts = a.breakdown(q, z, z)
    np.testing.assert_allclose(P, parts["gravity"] + parts["buoyancy"], rtol=1e-12,
                               atol=1e-12 * (np.max(np.abs(parts["gravity"])) + np.max(np.abs(parts["buoyancy"]))))
    for k in ("drag", "roll_drag", "rigid_body", "added_mass"):
        assert np.all(parts[k] == 0.0), (k, parts[k])


@pytest.mark.parametrize("name", STILL_WATER)
@SEEDED
@given(data=st.data())
def test_drag_only_dissipates(name, data):
    """In still water the joints spend non-negative power against drag: q' . P_drag >= 0
    (strip theory: the power is c * integral |v_n|^3 ds; roll drag c |w_a|^3), for every
    finite q and |q'| <= 1e6 rad/s, to rounding."""
    a = arm(name)
    q = data.draw(vectors(a.n, angles()))
    qd = data.draw(vectors(a.n, scalars(1e6)))
    parts = a.breakdown(q, qd, np.zeros(a.n))
    tau = parts["drag"] + parts["roll_drag"]
    assert np.all(np.isfinite(tau))
    terms = qd * tau
    assert np.sum(terms) >= -1e-12 * np.sum(np.abs(terms)), (qd, tau)


# ---------------------------------------------------------------- mass matrix
@pytest.mark.parametrize("name", ["paper", "paper_plant", "arm6"])
@SEEDED
@given(data=st.data())
def test_mass_matrix_is_symmetric_positive_definite(name, data):
    """M(q) (rigid plus added mass) is finite, symmetric to rounding and positive definite
    (Cholesky succeeds, smallest eigenvalue > 0) for every finite q; without added mass it is
    Pinocchio's CRBA to 1e-10."""
    a = arm(name)
    q = data.draw(vectors(a.n, angles()))
    M = a.mass_matrix(q)
    assert np.all(np.isfinite(M))
    scale = np.max(np.abs(M))
    assert np.max(np.abs(M - M.T)) <= 1e-12 * scale
    np.linalg.cholesky(0.5 * (M + M.T))
    assert np.linalg.eigvalsh(0.5 * (M + M.T)).min() > 0.0
    if np.max(np.abs(q)) < 1e6:
        dry = a.with_options(effects={"added_mass": False})
        Mp = pin.crba(dry.model, dry.data, q)
        Mp = np.triu(Mp) + np.triu(Mp, 1).T
        np.testing.assert_allclose(dry.mass_matrix(q), Mp, atol=1e-10 * scale)
        # added mass only adds: M - M_dry is positive semi-definite
        assert np.linalg.eigvalsh(M - dry.mass_matrix(q)).min() >= -1e-12 * scale


@pytest.mark.parametrize("name", ["paper", "arm6"])
@SEEDED
@given(data=st.data())
def test_forward_dynamics_inverts_inverse_dynamics(name, data):
    """qdd = forward_dynamics(q, q', tau) is finite and inverse_dynamics(q, q', qdd) = tau to
    1e-9 relative (plus 1e-12 N m absolute), for |q| <= pi, |q'| <= 10 rad/s (tiny and denormal
    included) and |tau| <= 100 N m."""
    a = arm(name)
    q = data.draw(vectors(a.n, st.floats(-math.pi, math.pi)))
    qd = data.draw(vectors(a.n, scalars(10.0)))
    tau = data.draw(vectors(a.n, scalars(100.0)))
    qdd = a.forward_dynamics(q, qd, tau)
    assert np.all(np.isfinite(qdd))
    back = a.inverse_dynamics(q, qd, qdd)
    ref = np.max(np.abs(tau)) + np.max(np.abs(a.bias_torques(q, qd)))
    # + 1e-12 N m: gravity and buoyancy of the neutrally buoyant paper arm cancel to ~1e-15 N m of
    # rounding (weights ~10 N m), which a tiny tau cannot be compared below
    np.testing.assert_allclose(back, tau, rtol=0, atol=1e-9 * ref + 1e-12)


# ---------------------------------------------------------------- the closed-form moments
def _moments(a, b, l):
    return np.array(hd.quadratic_moments(np.asarray(a, float), np.asarray(b, float), float(l)))


def _norm(v):
    """|v| without under- or overflow of the squares (np.linalg.norm loses digits below 1e-154)."""
    m = np.max(np.abs(v))
    return 0.0 if m == 0.0 else m * float(np.linalg.norm(v / m))


@settings(max_examples=80, deadline=None, derandomize=True, database=None)
@given(a=vectors(3, scalars(1e6)), b=vectors(3, scalars(1e6)), l=st.floats(0.01, 2.0),
       k=st.integers(-1000, 1000))
def test_quadratic_moments_total_bounded_and_homogeneous(a, b, l, k):
    """G_m = int_0^l s^m |a + b s| ds (m = 0, 1, 2) for any finite a, b (|a_i|, |b_i| <= 1e6,
    denormals and zeros included) and 0.01 <= l <= 2 m: finite, non-negative, between
    |int (a + b s) s^m ds| and int (|a| + |b| s) s^m ds, Cauchy-Schwarz G1^2 <= G0 G2, and
    positively homogeneous: G(2^k a, 2^k b) = 2^k G(a, b) exactly (up to the last bit where
    the result itself is denormal), |k| <= 1000, while 2^k max(|a|, |b| l) stays finite."""
    g = _moments(a, b, l)
    assert np.all(np.isfinite(g)) and np.all(g >= 0.0), (a, b, l, g)
    na, nb = _norm(a), _norm(b)
    pw = np.array([1, 2, 3], float)
    upper = na * l ** pw / pw + nb * l ** (pw + 1) / (pw + 1)
    lower = np.array([_norm(a * l ** p / p + b * l ** (p + 1) / (p + 1)) for p in pw])
    rel, tiny = 1e-9, 1e-300     # tiny: room for results in the denormal range
    assert np.all(g <= upper * (1 + rel) + tiny), (g, upper)
    assert np.all(g >= lower * (1 - rel) - tiny), (g, lower)
    # Cauchy-Schwarz, on the normalised moments (the products of tiny moments underflow)
    if g[0] > 0.0 and g[2] > 0.0:
        assert (g[1] / g[0]) <= (g[2] / g[1] if g[1] > 0 else math.inf) * (1 + 1e-9) + 1e-300
    m = max(np.max(np.abs(a)), np.max(np.abs(b)) * l)
    if m == 0.0:
        assert np.all(g == 0.0)
        return
    if not np.isfinite(m * 2.0 ** min(k, 1000)) or np.ldexp(m, k) > 1e300:
        return
    gk = _moments(np.ldexp(a, k), np.ldexp(b, k), l)
    expect = np.ldexp(g, k)
    assert np.all(np.isfinite(gk))
    # exact where neither side is in the denormal range (scaling by 2^k commutes with rounding)
    normal = (np.abs(expect) >= 2.2250738585072014e-308 * 2 ** 60) & (np.abs(g) >= 2.2250738585072014e-308 * 2 ** 60)
    np.testing.assert_array_equal(gk[normal], expect[normal])
    np.testing.assert_allclose(gk, expect, rtol=1e-12, atol=4.9e-324 * 2 ** 60)


def test_quadratic_moments_limits():
    """a = b = 0 gives 0; b = 0 gives |a| l^(m+1)/(m+1); a = 0 gives |b| l^(m+2)/(m+2); the
    largest finite inputs give inf (the true value overflows), never an exception."""
    l = 0.5
    assert _moments([0, 0, 0], [0, 0, 0], l).tolist() == [0.0, 0.0, 0.0]
    for s in (5e-324, 1e-310, 1e-160, 1e-100, 1.0, 1e100, 1e300):
        a = np.array([3.0, -4.0, 0.0]) * s / 5.0
        s = _norm(a)     # (the denormal a is not exactly s (0.6, -0.8))
        atol = 1e-322 if s < 1e-300 else 0.0
        np.testing.assert_allclose(_moments(a, [0, 0, 0], l), s * np.array([l, l ** 2 / 2, l ** 3 / 3]),
                                   rtol=1e-12, atol=atol)
        np.testing.assert_allclose(_moments([0, 0, 0], a, l), s * np.array([l ** 2 / 2, l ** 3 / 3, l ** 4 / 4]),
                                   rtol=1e-12, atol=atol)
    g = _moments([1.7976931348623157e308] * 3, [1.7976931348623157e308] * 3, 2.0)
    assert not np.any(np.isnan(g[:1])) and np.all(np.isinf(g) | (g > 1e300))


# ---------------------------------------------------------------- the Cholesky solve
@settings(max_examples=60, deadline=None, derandomize=True, database=None)
@given(n=st.integers(1, 6), seed=st.integers(0, 2 ** 32 - 1), scale=st.sampled_from([1e-150, 1e-3, 1.0, 1e3, 1e150]))
def test_solve_spd(n, seed, scale):
    """x = solve_spd(M, b) solves M x = b to 1e-9 for symmetric positive definite M (condition
    <= ~1e3, entries scaled by 1e-150 .. 1e150); a finite M that is not positive definite raises
    ValueError; a non-finite M (only from a state that has already overflowed) gives nan, no
    exception."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    M = scale * (A @ A.T + n * np.eye(n))
    b = rng.normal(size=n)
    x = hd.solve_spd(M, b)
    np.testing.assert_allclose(M @ x, b, atol=1e-9 * np.max(np.abs(b)))
    bad = M.copy()
    bad[n - 1, n - 1] = -scale
    with pytest.raises(ValueError, match="not positive definite"):
        hd.solve_spd(bad, b)
    nan = M.copy()
    nan[rng.integers(n), 0] = math.nan
    nan[0, :] = nan[:, 0]
    assert np.all(np.isnan(hd.solve_spd(nan, b)))
