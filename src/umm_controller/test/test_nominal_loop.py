"""The nominal loop (eq. 20 + the paper's PID, nominal_loop.py) against its analytic ramp error."""
import numpy as np

from umm_controller.nominal_loop import nominal_loop
from umm_dynamics import load_drives
from umm_dynamics.trajectory import JointReference


def test_ramp_leaves_the_analytic_steady_error():
    """q* = c t: at steady state ip kw km c = kg km (kP E + kI int E), so E = ip kw c / (kg kP)
    = 5.714 mrad per rad/s with the paper's drives and gains (kI moves it by ~0.1 % in 1 s)."""
    d = load_drives("config/paper_drives.yaml", ["joint1", "joint2", "joint3"])
    t = np.arange(0.0, 1.0 + 5e-4, 1e-3)
    c = np.array([0.5, 1.0, -1.5])
    ref = JointReference(d.joint_names, t, np.outer(t, c), np.tile(c, (len(t), 1)), np.zeros((len(t), 3)))
    _t, q = nominal_loop(d, ref, 10.0, 0.01, 0.4)
    expected = d.ip * d.kw * c / (d.kg * 10.0)
    np.testing.assert_allclose(ref.q[-1] - q[-1], expected, rtol=3e-3)
