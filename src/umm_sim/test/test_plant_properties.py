"""Property-based tests (hypothesis) of the simulator's plant step, ``Plant.advance``.

Seeded and bounded (``derandomize=True``, no example database, <= 60 examples per test).

Plant: the paper arm as the simulator's plant (drag and added masses +20 %), the paper's
drives (u_max = 10 V, i_max = 200 A), internal step 1e-4 s, Coulomb width 0.1 rad/s.
Input bounds (repeated in each docstring):

- q: any finite angle, drawn from [-1e6, 1e6] rad plus exact zeros.
- q': |q'_i| <= 100 rad/s (20 x the URDF's velocity limit; explicit RK4 at h = 1e-4 s is
  stable up to ~1e3 rad/s for this arm, where the drag's h * d(qdd)/d(q') reaches ~1), with
  exact zeros, denormals (5e-324, 1e-310), the values that crashed before issue 12 (~1e-84)
  and log-uniform magnitudes from 1e-323.
- I: |I_i| <= i_max.
- u: any finite command |u_i| <= 1e6 V (clipped to u_max), denormals, zeros, and sign
  reversals between consecutive control periods.
- one advance = 1 ms (10 internal steps) or 1e-4 s (one internal step).
"""
import functools
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from umm_dynamics import load_arm, load_drives
from umm_sim.plant import Plant

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", "..", ".."))
CFG = os.path.join(ROOT, "config")

SEEDED = settings(max_examples=60, deadline=None, derandomize=True, database=None,
                  suppress_health_check=[HealthCheck.too_slow])

SPECIAL = [0.0, -0.0, 5e-324, -5e-324, 1e-310, -1e-310, 7.3e-84, -1.26e-81, 1e-160, 1e-20, 1.0, -1.0,
           10.0, -10.0, 10.0000001, 100.0, -100.0, 1e6, -1e6]


def magnitudes(max_abs):
    top = int(math.floor(math.log10(max_abs)))
    return st.builds(lambda s, e, m: float(np.clip(s * m * 10.0 ** e, -max_abs, max_abs)),
                     st.sampled_from([-1.0, 1.0]), st.integers(-323, top), st.floats(1.0, 9.99))


def scalars(max_abs):
    return st.one_of(st.sampled_from([v for v in SPECIAL if abs(v) <= max_abs]), magnitudes(max_abs),
                     st.floats(-max_abs, max_abs, allow_nan=False, allow_infinity=False))


def vectors(n, elements):
    return st.lists(elements, min_size=n, max_size=n).map(lambda v: np.array(v, dtype=float))


def angles():
    return st.one_of(st.floats(-math.pi, math.pi), st.floats(-1e6, 1e6), st.just(0.0))


def commands(n):
    """1-4 command vectors, |u| <= 1e6 V; with probability 1/2 every other one is the first
    one negated (a sign reversal between consecutive control periods)."""
    return st.tuples(st.lists(vectors(n, scalars(1e6)), min_size=1, max_size=4), st.booleans()).map(
        lambda t: [(-1.0) ** k * t[0][0] for k in range(len(t[0]))] if t[1] else t[0])


@functools.lru_cache(maxsize=None)
def arm_and_drives():
    arm = load_arm(os.path.join(CFG, "paper_arm.urdf"), os.path.join(CFG, "paper_arm_hydro.yaml"))
    drives = load_drives(os.path.join(CFG, "paper_drives.yaml"), arm.joint_names)
    return arm.scaled(1.2, 1.2, 1.2), drives


def plant(energy=False):
    arm, drives = arm_and_drives()
    return Plant(arm, drives, energy=energy)


@pytest.mark.parametrize("period", [1e-3, 1e-4])
@SEEDED
@given(q=vectors(3, angles()), qd=vectors(3, scalars(100.0)), cur=vectors(3, scalars(200.0)), us=commands(3))
def test_plant_step_is_finite_and_respects_the_limits(period, q, qd, cur, us):
    """For any finite q, |q'| <= 100 rad/s, |I| <= i_max and finite commands |u| <= 1e6 V
    (denormals, zeros, sign reversals between periods): every advance returns, the state is
    finite, |I| <= i_max after every period, u_applied = clip(u, -u_max, u_max) and the
    voltage flag is |u| > u_max."""
    p = plant()
    p.set_state(q, qd, cur)
    i_max = p.drives.i_max
    u_max = p.drives.u_max
    for u in us:
        u_applied, v_sat, _ = p.advance(u, period)
        assert np.all(np.isfinite(p.y)), (q, qd, cur, u, p.y)
        assert np.all(np.abs(p.current) <= i_max * (1 + 1e-12)), p.current
        np.testing.assert_array_equal(u_applied, np.clip(u, -u_max, u_max))
        np.testing.assert_array_equal(v_sat, np.abs(u) > u_max)


@SEEDED
@given(q=vectors(3, st.floats(-math.pi, math.pi)), qd=vectors(3, scalars(100.0)), cur=vectors(3, scalars(200.0)),
       us=commands(3))
def test_plant_energy_integrals_are_finite_and_losses_non_negative(q, qd, cur, us):
    """With the energy bookkeeping on (still water), for |q| <= pi, |q'| <= 100 rad/s,
    |I| <= i_max and |u| <= 1e6 V: every integral is finite, the copper, friction and drag
    losses never decrease (each rate is R I^2, (kv a + Mc(a)) a, q'.tau_drag >= 0) and the
    balance input = losses + change of stored energy holds to 1e-5 of the energies moved
    (RK4's truncation error at 1e-4 s reaches ~1e-6 of it at 100 rad/s with strong drag)
    (5e-3 once a drive has run into its current limit: the limit is a kink in I' that RK4
    integrates to first order only, as in test_plant's current-limit balance)."""
    p = plant(energy=True)
    p.set_state(q, qd, cur)

    def stored():
        return p.kinetic_energy() + p.potential_energy() + p.magnetic_energy()

    e0 = stored()
    prev = p.energies
    limited = False
    for u in us:
        _, _, lim = p.advance(u, 1e-3)
        limited |= bool(np.any(lim))
        e = p.energies
        assert all(math.isfinite(v) for v in e.values()), e
        for k in ("copper", "friction", "drag"):
            assert e[k] >= prev[k] - 1e-12 * (1.0 + abs(prev[k])), (k, prev[k], e[k])
        prev = e
    moved = abs(e["input"]) + e["copper"] + e["friction"] + e["drag"] + abs(e0) + abs(stored())
    residual = e["input"] - e["copper"] - e["friction"] - e["drag"] - (stored() - e0)
    assert abs(residual) <= (5e-3 if limited else 1e-5) * moved + 1e-9, (residual, limited, e, e0, stored())


@SEEDED
@given(q=vectors(3, angles()), qd=vectors(3, scalars(1e-50)), cur=vectors(3, scalars(1e-50)))
def test_plant_at_rest_with_tiny_velocities_steps_on(q, qd, cur):
    """Issue 12 item 2 as a property: at 0 V with |q'| <= 1e-50 rad/s and |I| <= 1e-50 A
    (denormals and zeros included; the arm coasting to rest) the plant steps on: finite
    state, no exception; the velocities stay those of an arm at rest (|q'| < 1 rad/s after
    5 ms: the paper arm is neutrally buoyant, so only the rounding of gravity - buoyancy
    moves it)."""
    p = plant()
    p.set_state(q, qd, cur)
    for _ in range(5):
        p.advance(np.zeros(3), 1e-3)
        assert np.all(np.isfinite(p.y)), p.y
    assert np.all(np.abs(p.qd) < 1.0), p.qd


@settings(max_examples=30, deadline=None, derandomize=True, database=None)
@given(q=vectors(3, st.floats(-math.pi, math.pi)),
       qd=vectors(3, st.one_of(st.sampled_from([1e4, -1e4, 1e6, -1e6, 1e150, -1e150, 1e300, -1e300,
                                                1.7976931348623157e308]), scalars(100.0))),
       u=vectors(3, scalars(1e6)))
def test_plant_step_never_raises_for_huge_velocities(q, qd, u):
    """Velocities far outside the explicit RK4's stability region (1e4 .. 1.797e308 rad/s,
    mixed with ordinary ones): advance returns without an exception; the state is finite or
    has become nan (it overflows: Simulation then stops the run with a FloatingPointError),
    never a ZeroDivisionError or a ValueError from the Cholesky solve."""
    p = plant()
    p.set_state(q, qd, np.zeros(3))
    for _ in range(3):
        p.advance(u, 1e-3)
    y = p.y
    assert np.all(np.isfinite(y)) or np.any(np.isnan(y))
