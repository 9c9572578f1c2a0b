"""Property-based tests (hypothesis) of the online identification (identification.py).

Seeded and bounded (``derandomize=True``, no example database, <= 40 examples per test).
Input bounds: 3 joints, 3 columns (column 1 shared or not), regressors |phi| <= 1e3 N m with
exact zeros, D^ |D^| <= 1e4 N m or NaN, rotor speed |a*'| <= 1e4 rad/s, dt 0 .. 0.02 s,
20 samples per example, bounds of th 0.1 .. 5.
"""
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from umm_controller.identification import DefectIdentifier, IdentificationParams

SEEDED = settings(max_examples=40, deadline=None, derandomize=True, database=None,
                  suppress_health_check=[HealthCheck.too_slow])
values = st.one_of(st.just(0.0), st.floats(-1e3, 1e3, allow_nan=False))
outputs = st.one_of(st.just(float("nan")), st.floats(-1e4, 1e4, allow_nan=False))


@SEEDED
@given(phi=st.lists(st.lists(values, min_size=9, max_size=9), min_size=20, max_size=20),
       y=st.lists(st.lists(outputs, min_size=3, max_size=3), min_size=20, max_size=20),
       speed=st.lists(st.floats(-1e4, 1e4), min_size=3, max_size=3),
       dt=st.floats(0.0, 0.02), bound=st.floats(0.1, 5.0), shared=st.booleans())
def test_estimate_is_finite_bounded_and_covariance_positive(phi, y, speed, dt, bound, shared):
    """Whatever D^ does, th stays finite and inside the box, P symmetric positive definite with
    its trace bound, the model finite."""
    scales = np.array([[1.0, 0.5, 2.0], [0.3, 0.0, 1.0], [2.0, 1.0, 0.0]])
    p = IdentificationParams(start=0.0)
    ident = DefectIdentifier(scales, p, bounds=[bound, bound, 2 * bound], shared=(1,) if shared else ())
    for f, d in zip(phi, y):
        th = ident.update(dt, np.reshape(f, (3, 3)), np.array(d), np.array(speed))
        assert np.all(np.isfinite(th))
        assert np.all(np.abs(th) <= np.array([bound, bound, 2 * bound]) * (1 + 1e-9))
        assert np.allclose(ident.P, ident.P.T)
        assert np.all(np.linalg.eigvalsh(ident.P) > 0)
        assert np.trace(ident.P) <= p.p_max * ident.n * (1 + 1e-9)
        assert np.all(np.isfinite(ident.model(np.reshape(f, (3, 3)))))
    # a column that is zero along the reference never gets a factor
    assert ident.theta[2, 2] == 0.0
