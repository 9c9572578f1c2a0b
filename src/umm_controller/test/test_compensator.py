"""The compensator makes the nominal drive follow eq. 20 exactly (no ROS)."""
import numpy as np
import pytest

from umm_dynamics import load_drives
from umm_controller.compensator import AdaptiveCompensator, FilteredDerivative

rng = np.random.default_rng(4)


@pytest.fixture(scope="module")
def drives():
    return load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"])


def test_eq22_cancels_P_and_D_exactly(drives):
    d = drives
    comp = AdaptiveCompensator(d, full=True)
    for _ in range(20):
        a = rng.uniform(5, 300, 3) * rng.choice([-1, 1], 3)       # away from a = 0 (Mc' = 0)
        I = rng.uniform(-20, 20, 3)
        P, Pd = rng.uniform(-30, 30, 3), rng.uniform(-300, 300, 3)
        D, Dd = rng.uniform(-0.1, 0.1, 3), rng.uniform(-5, 5, 3)
        u_hat = rng.uniform(-2, 2, 3)
        add = (d.km * I - d.kv * a - d.Mfr * np.sign(a) - P / d.ip - D) / d.J      # eq. 1
        u = comp.voltage(a, P, D, alpha_ddot=add, load_dot=Pd / d.ip + Dd) + u_hat
        Id = (d.kg * u - d.kw * a - d.R * I) / d.L
        addd = (d.km * Id - d.kv * add - Pd / d.ip - Dd) / d.J
        lhs = d.L * d.J * addd + d.J * d.R * add + d.kw * d.km * a
        np.testing.assert_allclose(lhs, d.kg * d.km * u_hat, rtol=1e-9, atol=1e-9)


def test_eq23_cancels_in_the_L_to_zero_limit(drives):
    d = drives
    comp = AdaptiveCompensator(d, full=False)
    for _ in range(20):
        a = rng.uniform(-300, 300, 3)
        P, D, u_hat = rng.uniform(-30, 30, 3), rng.uniform(-0.1, 0.1, 3), rng.uniform(-2, 2, 3)
        u = comp.voltage(a, P, D) + u_hat
        I = (d.kg * u - d.kw * a) / d.R                  # L I' = 0
        add = (d.km * I - d.kv * a - d.Mfr * np.sign(a) - P / d.ip - D) / d.J
        np.testing.assert_allclose(d.J * d.R * add + d.kw * d.km * a, d.kg * d.km * u_hat, rtol=1e-9, atol=1e-9)


def test_eq22_simulated_drive_follows_eq20(drives):
    """Nominal drive + eq. 22 with exact P', D' and a'' from the state, integrated with RK4,
    against eq. 20 integrated on its own (same u^(t)): the speeds agree."""
    d = drives
    comp = AdaptiveCompensator(d, full=True)

    def P(t):
        return 20 * np.sin(3 * t) + 5

    def Pd(t):
        return 60 * np.cos(3 * t)

    def D(t):
        return 0.02 * np.cos(5 * t)

    def Dd(t):
        return -0.1 * np.sin(5 * t)

    def uh(t):
        return 0.5 + 0.3 * np.sin(2 * t)

    def plant(t, x):
        a, I = x[:3], x[3:]
        add = (d.km * I - d.kv * a - d.Mfr * np.sign(a) - P(t) / d.ip - D(t)) / d.J
        u = comp.voltage(a, P(t), D(t), alpha_ddot=add, load_dot=Pd(t) / d.ip + Dd(t)) + uh(t)
        return np.concatenate([add, (d.kg * u - d.kw * a - d.R * I) / d.L])

    def nominal(t, y):      # eq. 20 as a state space: y = (a, a'')
        a, add = y[:3], y[3:]
        return np.concatenate([add, (d.kg * d.km * uh(t) - d.J * d.R * add - d.kw * d.km * a) / (d.L * d.J)])

    a0 = np.full(3, 100.0)
    I0 = (d.kv * a0 + d.Mfr + P(0) / d.ip + D(0) + d.kw * d.km / d.R * a0 * 0) / d.km
    x = np.concatenate([a0, I0])
    add0 = (d.km * I0 - d.kv * a0 - d.Mfr - P(0) / d.ip - D(0)) / d.J
    y = np.concatenate([a0, add0])
    h = 1e-5
    for k in range(20000):
        t = k * h
        for f, s in ((plant, "x"), (nominal, "y")):
            z = x if s == "x" else y
            k1 = f(t, z)
            k2 = f(t + h / 2, z + h / 2 * k1)
            k3 = f(t + h / 2, z + h / 2 * k2)
            k4 = f(t + h, z + h * k3)
            z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            if s == "x":
                x = z
            else:
                y = z
    assert np.all(x[:3] > 0)
    np.testing.assert_allclose(x[:3], y[:3], rtol=1e-7)


def test_filtered_derivative_of_a_ramp():
    fd = FilteredDerivative(0.002)
    for k in range(200):
        v = fd.update(np.array([3.0 * k * 1e-3]), 1e-3)
    assert v[0] == pytest.approx(3.0, rel=1e-9)
