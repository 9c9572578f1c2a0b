"""The floor of the paper's structure: the TACD's PID on the nominal drive of eq. 20. No rclpy.

With an exact compensator (eq. 22 with the true P and D) every drive behaves like eq. 20,
L J a''' + J R a'' + kw km a' = kg km u^, u^ = PID(q* - q): what is left of the tool error is
this linear loop's response to the reference, whatever the observers do. ``nominal_loop``
simulates it per joint (the PID of pid.py sampled every ``dt``, the drive between samples by
RK4 on J a'' = km I, L I' = kg u - kw a' - R I), for the bound of acd / acd_observer.
"""
from __future__ import annotations

import numpy as np

from .pid import PID


def nominal_loop(drives, reference, kp: float, ki: float, kd: float, dt: float = 1e-3, substeps: int = 10):
    """(t, q) of the nominal loop (eq. 20 + PID) following ``reference`` (JointReference) from
    rest at q*(0) (the plant's start in the paper's runs); arrays (m,), (m, n)."""
    d = drives
    n = d.n
    pid = PID(n, kp, ki, kd, u_max=d.u_max, i_max=np.minimum(1.0, d.u_max))
    t = reference.t
    a = d.ip * reference.q[0].copy()
    w = np.zeros(n)              # rotor speed
    current = np.zeros(n)
    qs = np.empty((len(t), n))
    h = dt / substeps

    def rates(w_, i_, u_):
        return d.km * i_ / d.J, (d.kg * u_ - d.kw * w_ - d.R * i_) / d.L

    for k, tk in enumerate(t):
        qs[k] = a / d.ip
        q_ref, qd_ref, _ = reference.sample(tk)
        u = pid.compute(q_ref - a / d.ip, dt, qd_ref - w / d.ip)
        for _ in range(substeps):
            k1w, k1i = rates(w, current, u)
            k2w, k2i = rates(w + h / 2 * k1w, current + h / 2 * k1i, u)
            k3w, k3i = rates(w + h / 2 * k2w, current + h / 2 * k2i, u)
            k4w, k4i = rates(w + h * k3w, current + h * k3i, u)
            a = a + h / 6 * (w + 2 * (w + h / 2 * k1w) + 2 * (w + h / 2 * k2w) + (w + h * k3w))
            w = w + h / 6 * (k1w + 2 * k2w + 2 * k3w + k4w)
            current = current + h / 6 * (k1i + 2 * k2i + 2 * k3i + k4i)
    return t, qs
