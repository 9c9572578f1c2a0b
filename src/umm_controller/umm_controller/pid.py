"""The TACD's PID (paper section 5, NOTES.md section 4) with control_toolbox semantics.

u = clamp(ff + kP e + I + kD e', u_min, u_max), I = integral of kI e with conditional
integration (the integral only moves when the output is not saturated, or when the error
drives it back out of saturation) and clamped to [i_min, i_max]. ``compute(e, dt)``:
dt = 0 (below 1 ns) returns the previous command unchanged, dt < 0 raises ValueError, a non-finite
error, error rate or feed-forward returns NaN without touching the state (the caller must
not publish it: the controller node falls back). No rclpy here.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from umm_common.timing import MIN_SAMPLE_INTERVAL


@njit(cache=True)
def _pid_update(kp, ki, kd, i_min, i_max, u_min, u_max, e, ed, ff, dt, integral, command, saturated) -> bool:
    """One step of :meth:`PID.compute` on finite inputs, compiled (the same arithmetic, element by
    element, as the NumPy it replaced): conditional integration, clamp. Updates ``integral``,
    ``command`` and ``saturated`` in place; False (nothing touched) if an input is not finite."""
    n = e.shape[0]
    for i in range(n):
        if not (np.isfinite(e[i]) and np.isfinite(ed[i]) and np.isfinite(ff[i])):
            return False
    for i in range(n):
        trial = min(max(integral[i] + ki[i] * e[i] * dt, i_min[i]), i_max[i])
        u_trial = ff[i] + kp[i] * e[i] + trial + kd[i] * ed[i]
        hold = (u_trial > u_max[i] and e[i] > 0) or (u_trial < u_min[i] and e[i] < 0)
        if not hold:
            integral[i] = trial
        u = ff[i] + kp[i] * e[i] + integral[i] + kd[i] * ed[i]
        saturated[i] = u > u_max[i] or u < u_min[i]
        command[i] = min(max(u, u_min[i]), u_max[i])
    return True


def _vector(x, n: int) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    return a if a.shape == (n,) else np.broadcast_to(a, (n,))


class PID:
    """Vector PID (one per joint); gains and limits scalars or per-joint arrays."""

    def __init__(self, n: int, kp=10.0, ki=0.01, kd=0.4, u_min=None, u_max=None,
                 i_min=None, i_max=None):
        self.n = n
        self.kp, self.ki, self.kd = (np.broadcast_to(np.asarray(g, float), (n,)).copy() for g in (kp, ki, kd))
        inf = np.full(n, math.inf)
        self.u_max = inf.copy() if u_max is None else np.broadcast_to(np.asarray(u_max, float), (n,)).copy()
        self.u_min = -self.u_max if u_min is None else np.broadcast_to(np.asarray(u_min, float), (n,)).copy()
        self.i_max = self.u_max.copy() if i_max is None else np.broadcast_to(np.asarray(i_max, float), (n,)).copy()
        self.i_min = -self.i_max if i_min is None else np.broadcast_to(np.asarray(i_min, float), (n,)).copy()
        if np.any(self.u_min > self.u_max) or np.any(self.i_min > self.i_max):
            raise ValueError("PID: lower limit above upper limit")
        self.reset()

    def reset(self) -> None:
        self.integral = np.zeros(self.n)       # I, in output units (kI already applied)
        self.prev_error = None
        self.command = np.zeros(self.n)
        self.saturated = np.zeros(self.n, dtype=bool)

    def compute(self, error, dt: float, error_dot=None, feedforward=0.0) -> np.ndarray:
        """The command for position error ``error`` (rad) after ``dt`` s; ``error_dot``
        (rad/s) if known, else the backward difference of the error."""
        if dt < 0:
            raise ValueError(f"PID: dt must be >= 0, got {dt}")
        if dt < MIN_SAMPLE_INTERVAL:        # dt = 0 (or a denormal one): nothing new to act on
            return self.command.copy()
        e = _vector(error, self.n)
        ff = _vector(feedforward, self.n)
        if error_dot is None:
            ed = np.zeros(self.n) if self.prev_error is None else (e - self.prev_error) / dt
        else:
            ed = _vector(error_dot, self.n)
        if not _pid_update(self.kp, self.ki, self.kd, self.i_min, self.i_max, self.u_min, self.u_max, e, ed, ff,
                           float(dt), self.integral, self.command, self.saturated):
            return np.full(self.n, np.nan)
        self.prev_error = e.copy()
        return self.command.copy()
