"""A sampled joint reference q*(t), qd*(t), qdd*(t): what /reference_trajectory carries.

Consumers (the inverse-dynamics node, the controller) sample it at the stamp of each state.
Between points the three signals are interpolated linearly; before the first point and after
the last one the end point is held with zero velocity and acceleration after the end.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _sample_rows(ts, rows, t, zero_after_end):
    """rows (m, r, n) at time t, interpolated linearly (the same arithmetic as the NumPy it
    replaced); before the first sample the first row; from the last sample on the last row,
    with rows 1: zero after it when ``zero_after_end`` (velocity and acceleration)."""
    m = ts.shape[0]
    if t <= ts[0]:
        return rows[0].copy()
    if t >= ts[m - 1]:
        out = rows[m - 1].copy()
        if zero_after_end and t > ts[m - 1]:
            out[1:, :] = 0.0
        return out
    k = np.searchsorted(ts, t, side="right") - 1
    w = (t - ts[k]) / (ts[k + 1] - ts[k])
    r, n = rows.shape[1], rows.shape[2]
    out = np.empty((r, n))
    for a in range(r):
        for i in range(n):
            out[a, i] = (1 - w) * rows[k, a, i] + w * rows[k + 1, a, i]
    return out


@njit(cache=True)
def _sample_rows_jerk(ts, rows, jerk_rows, t):
    """:func:`_sample_rows` of the state rows (zero after the end) and of the jerk rows (held)
    at t in one call: (r + 1, n)."""
    r, n = rows.shape[1], rows.shape[2]
    out = np.empty((r + 1, n))
    out[:r] = _sample_rows(ts, rows, t, True)
    out[r] = _sample_rows(ts, jerk_rows, t, False)[0]
    return out


@njit(cache=True)
def _sample_ahead(ts, rows, jerk_rows, t, t_ahead):
    """The acceleration row of :func:`_sample_rows` at t, then :func:`_sample_rows_jerk` at
    ``t_ahead``, in one call: (r + 2, n)."""
    r, n = rows.shape[1], rows.shape[2]
    out = np.empty((r + 2, n))
    out[0] = _sample_rows(ts, rows, t, True)[r - 1]
    out[1:] = _sample_rows_jerk(ts, rows, jerk_rows, t_ahead)
    return out


def _finite_time(t) -> float:
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"JointReference: sample time must be finite, got {t}")
    return t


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
        self._rows = np.ascontiguousarray(np.stack([self.q, self.qd, self.qdd], axis=1))   # (m, 3, n)
        self._jerk_rows = None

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

    def _jerk(self) -> np.ndarray:
        """The jerk samples as the compiled sampler's rows (m, 1, n), built once."""
        if self._jerk_rows is None:
            self._jerk_rows = np.ascontiguousarray(self.qddd[:, None, :])
        return self._jerk_rows

    def sample_jerk(self, t: float) -> np.ndarray:
        """q*(3) at time ``t``, interpolated linearly, the end values held outside the samples."""
        return _sample_rows(self.t, self._jerk(), _finite_time(t), False)[0]

    def sample_with_jerk(self, t: float):
        """(q*, qd*, qdd*, q*(3)) at time ``t``: :meth:`sample` and :meth:`sample_jerk` in one call."""
        out = _sample_rows_jerk(self.t, self._rows, self._jerk(), _finite_time(t))
        return out[0], out[1], out[2], out[3]

    def sample_ahead(self, t: float, t_ahead: float):
        """(qdd*(t), q*, qd*, qdd*, q*(3) at ``t_ahead``) in one call: what a delay compensation
        needs (the state predicted with the acceleration now, the reference when the command acts)."""
        out = _sample_ahead(self.t, self._rows, self._jerk(), _finite_time(t), _finite_time(t_ahead))
        return out[0], out[1], out[2], out[3], out[4]

    def sample(self, t: float):
        """(q*, qd*, qdd*) at time ``t`` (s, same clock as the points)."""
        out = _sample_rows(self.t, self._rows, _finite_time(t), True)
        return out[0], out[1], out[2]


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


def warm_up(n: int = 3) -> None:
    """The sampling kernel called once on a throwaway reference (the nodes' configure)."""
    z = np.zeros((3, n))
    ref = JointReference([f"j{i}" for i in range(n)], [0.0, 0.5, 1.0], z, z, z)
    for t in (-1.0, 0.25, 2.0):
        ref.sample(t)
        ref.sample_jerk(t)
        ref.sample_with_jerk(t)
        ref.sample_ahead(t, t + 1e-3)
