"""PID against control_toolbox-style behaviour: gains, limits, anti-windup, dt = 0, dt < 0, NaN."""
import numpy as np
import pytest

from umm_controller.pid import PID


def test_paper_gains_unsaturated():
    pid = PID(1, 10.0, 0.01, 0.4, u_max=10.0)
    u = pid.compute(0.1, 0.001, error_dot=0.5)
    assert u[0] == pytest.approx(10 * 0.1 + 0.01 * 0.1 * 0.001 + 0.4 * 0.5)


def test_output_clamped_to_u_max():
    pid = PID(2, 10.0, 0.0, 0.0, u_max=[10.0, 5.0])
    np.testing.assert_allclose(pid.compute([3.0, -3.0], 0.001), [10.0, -5.0])
    assert pid.saturated.all()


def test_derivative_by_backward_difference_when_no_rate_given():
    pid = PID(1, 0.0, 0.0, 2.0)
    pid.compute(0.0, 0.01)
    assert pid.compute(0.1, 0.01)[0] == pytest.approx(2.0 * 10.0)


def test_anti_windup_conditional_integration():
    ki, umax = 100.0, 1.0
    pid = PID(1, 1.0, ki, 0.0, u_max=umax, i_max=1e9)
    for _ in range(1000):           # 1 s saturated at e = 2
        pid.compute(2.0, 0.001)
    # the integral did not grow while saturated: the first step with a negative error leaves saturation
    assert abs(pid.integral[0]) < 0.2 + 1e-12
    u = pid.compute(-0.5, 0.001)
    assert u[0] < umax
    # without anti-windup the integral would be ki * 2 * 1 s = 200 and u would stay at +1 for seconds


def test_integral_clamp():
    pid = PID(1, 0.0, 1.0, 0.0, u_max=10.0, i_max=0.5)
    for _ in range(100):
        pid.compute(1.0, 0.1)
    assert pid.integral[0] == pytest.approx(0.5)


def test_dt_zero_returns_previous_command_and_negative_dt_raises():
    pid = PID(1, 10.0, 1.0, 0.0)
    u1 = pid.compute(0.2, 0.001)
    integ = pid.integral.copy()
    np.testing.assert_array_equal(pid.compute(5.0, 0.0), u1)
    np.testing.assert_array_equal(pid.integral, integ)
    with pytest.raises(ValueError):
        pid.compute(0.1, -0.001)


def test_non_finite_input_gives_nan_and_keeps_state():
    pid = PID(2, 10.0, 1.0, 0.1)
    u1 = pid.compute([0.1, 0.1], 0.001)
    assert np.all(np.isnan(pid.compute([np.nan, 0.1], 0.001)))
    assert np.all(np.isnan(pid.compute([0.1, 0.1], 0.001, error_dot=[np.inf, 0.0])))
    np.testing.assert_array_equal(pid.command, u1)


def test_feedforward_counts_against_the_limit():
    pid = PID(1, 10.0, 1.0, 0.0, u_max=10.0)
    u = pid.compute(0.5, 0.001, feedforward=8.0)
    assert u[0] == pytest.approx(10.0)
    i0 = pid.integral.copy()
    pid.compute(0.5, 0.001, feedforward=8.0)
    np.testing.assert_array_equal(pid.integral, i0)     # saturated by the total: no integration
