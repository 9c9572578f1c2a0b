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
        self._qddd = None

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def qddd(self) -> np.ndarray:
        """The jerk q*(3) by central differences of the q*'' samples (feed-forward), computed once."""
        if self._qddd is None:
            self._qddd = (np.zeros_like(self.qdd) if len(self.t) < 3
                          else np.gradient(self.qdd, self.t, axis=0, edge_order=2))
        return self._qddd

    def sample_jerk(self, t: float) -> np.ndarray:
        """q*(3) at time ``t``, interpolated linearly, the end values held outside the samples."""
        ts, j = self.t, self.qddd
        if t <= ts[0]:
            return j[0].copy()
        if t >= ts[-1]:
            return j[-1].copy()
        k = int(np.searchsorted(ts, t, side="right")) - 1
        w = (t - ts[k]) / (ts[k + 1] - ts[k])
        return (1 - w) * j[k] + w * j[k + 1]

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


class AnchoredReference:
    """The reference a node follows, on the clock of the states.

    A reference whose message is stamped 0 is relative: its t = 0 is the first state of the
    run (the JointTrajectory convention "start now"), i.e. sim time 0 in lockstep and the
    wall-clock stamp of the first state in real time. A reference with an absolute stamp is
    sampled as it is. ``anchor(stamp)`` with every state; ``new_run()`` when the states'
    time base restarts."""

    def __init__(self):
        self.reference = None
        self.relative = True
        self.origin_ns = None

    @property
    def ready(self) -> bool:
        return self.reference is not None

    def set(self, reference: JointReference, relative: bool) -> None:
        self.reference = reference
        self.relative = bool(relative)

    def new_run(self) -> None:
        self.origin_ns = None

    def anchor(self, stamp_ns: int) -> None:
        if self.origin_ns is None:
            self.origin_ns = int(stamp_ns)

    def time(self, stamp_ns: int) -> float:
        """Reference time (s) of a state stamp."""
        if self.relative:
            return (stamp_ns - (self.origin_ns if self.origin_ns is not None else stamp_ns)) * 1e-9
        return stamp_ns * 1e-9

    def sample(self, stamp_ns: int):
        return self.reference.sample(self.time(stamp_ns))
