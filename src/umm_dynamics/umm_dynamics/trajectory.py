"""A sampled joint reference q*(t), qd*(t), qdd*(t): what /reference_trajectory carries.

Consumers (the inverse-dynamics node, the controller) sample it at the stamp of each state.
Between points the three signals are interpolated linearly; before the first point and after
the last one the end point is held with zero velocity and acceleration after the end.
"""
from __future__ import annotations

import numpy as np


class JointReference:
    """Joint reference samples: ``t`` (m,), ``q``, ``qd``, ``qdd`` (m, n)."""

    def __init__(self, joint_names, t, q, qd, qdd):
        self.joint_names = list(joint_names)
        self.t = np.asarray(t, dtype=float)
        self.q = np.asarray(q, dtype=float)
        self.qd = np.asarray(qd, dtype=float)
        self.qdd = np.asarray(qdd, dtype=float)
        m, n = len(self.t), len(self.joint_names)
        for name, arr in (("q", self.q), ("qd", self.qd), ("qdd", self.qdd)):
            if arr.shape != (m, n):
                raise ValueError(f"JointReference.{name}: expected shape ({m}, {n}), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"JointReference.{name}: non-finite values")
        if m == 0:
            raise ValueError("JointReference: no points")
        if m > 1 and not np.all(np.diff(self.t) > 0):
            raise ValueError("JointReference.t: times must be strictly increasing")

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    def sample(self, t: float):
        """(q*, qd*, qdd*) at time ``t`` (s, same clock as the points)."""
        ts = self.t
        if t <= ts[0]:
            return self.q[0].copy(), self.qd[0].copy(), self.qdd[0].copy()
        if t >= ts[-1]:
            z = np.zeros_like(self.q[-1])
            return self.q[-1].copy(), (self.qd[-1].copy() if t == ts[-1] else z), (
                self.qdd[-1].copy() if t == ts[-1] else z.copy())
        k = int(np.searchsorted(ts, t, side="right")) - 1
        w = (t - ts[k]) / (ts[k + 1] - ts[k])
        return ((1 - w) * self.q[k] + w * self.q[k + 1],
                (1 - w) * self.qd[k] + w * self.qd[k + 1],
                (1 - w) * self.qdd[k] + w * self.qdd[k + 1])
