"""Tool paths p*(t) of the paper (eqs. 24, 25) and user waypoints, validated from a scenario.

``tool_path(scenario.path, scenario.file)`` returns a :class:`ToolPath`; ``path.positions(t)``
gives p*(t) (m, base frame) for an array of times. Every validation error is a ConfigError
``<scenario file>: path.<key>: <what>``. No rclpy here.
"""
from __future__ import annotations

import numpy as np

from umm_common.config import ConfigError, Section, as_vector


class ToolPath:
    """A tool path: ``positions(t)`` -> (m, 3) array; ``kind`` and ``params`` for the docs."""

    kind = ""

    def positions(self, t) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError


class SinePath(ToolPath):
    """Eq. 24: y = a sin(w x) + y0, z = z0, tool speed V* along the curve from x = x0:
    x' = V* / sqrt(fy'(x)^2 + fz'(x)^2 + 1) (fz' = 0), integrated with RK4 at 0.1 ms."""

    kind = "sine"

    def __init__(self, speed=0.6, x0=0.1, amplitude=0.5, wavenumber=10.0, y_offset=0.05, z=0.01):
        self.speed, self.x0, self.amplitude = float(speed), float(x0), float(amplitude)
        self.wavenumber, self.y_offset, self.z = float(wavenumber), float(y_offset), float(z)
        self._t = np.zeros(1)
        self._x = np.array([self.x0])

    def _xdot(self, x):
        fy = self.amplitude * self.wavenumber * np.cos(self.wavenumber * x)
        return self.speed / np.sqrt(fy * fy + 1.0)

    def _extend(self, t_end: float, h: float = 1e-4) -> None:
        if t_end <= self._t[-1]:
            return
        m = int(np.ceil((t_end - self._t[-1]) / h)) + 1
        xs = np.empty(m + 1)
        xs[0] = self._x[-1]
        f = self._xdot
        for k in range(m):
            x = xs[k]
            k1 = f(x)
            k2 = f(x + 0.5 * h * k1)
            k3 = f(x + 0.5 * h * k2)
            k4 = f(x + h * k3)
            xs[k + 1] = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        ts = self._t[-1] + h * np.arange(m + 1)
        self._t = np.concatenate([self._t, ts[1:]])
        self._x = np.concatenate([self._x, xs[1:]])

    def x_of_t(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        self._extend(float(np.max(t)) if t.size else 0.0)
        # cubic Hermite between RK4 nodes (x' known exactly): error far below 1e-9 m
        k = np.clip(np.searchsorted(self._t, t, side="right") - 1, 0, len(self._t) - 2)
        h = self._t[k + 1] - self._t[k]
        s = (t - self._t[k]) / h
        x0, x1 = self._x[k], self._x[k + 1]
        d0, d1 = self._xdot(x0) * h, self._xdot(x1) * h
        return ((2 * s**3 - 3 * s**2 + 1) * x0 + (s**3 - 2 * s**2 + s) * d0
                + (-2 * s**3 + 3 * s**2) * x1 + (s**3 - s**2) * d1)

    def positions(self, t) -> np.ndarray:
        x = self.x_of_t(t)
        y = self.amplitude * np.sin(self.wavenumber * x) + self.y_offset
        return np.stack([x, y, np.full_like(x, self.z)], axis=1)


class CirclePath(ToolPath):
    """Eq. 25: x = r sin(w t) + cx, y = r cos(w t) + cy, z = cz (paper: r 0.3, w 1.5, c (0.4, 0.4, 0.01))."""

    kind = "circle"

    def __init__(self, center=(0.4, 0.4, 0.01), radius=0.3, rate=1.5):
        self.center = np.asarray(center, dtype=float)
        self.radius, self.rate = float(radius), float(rate)

    def positions(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        c = self.center
        return np.stack([self.radius * np.sin(self.rate * t) + c[0],
                         self.radius * np.cos(self.rate * t) + c[1],
                         np.full_like(t, c[2])], axis=1)


class WaypointPath(ToolPath):
    """Straight segments between waypoints, each with a rest-to-rest quintic (minimum-jerk)
    time scaling whose peak speed is ``speed``: segment time T = 1.875 L / speed. The tool
    stops at every waypoint (bounded acceleration and jerk), then holds the last one."""

    kind = "waypoints"

    def __init__(self, points, speed):
        self.points = np.asarray(points, dtype=float)
        self.speed = float(speed)
        lengths = np.linalg.norm(np.diff(self.points, axis=0), axis=1)
        self.durations = 1.875 * lengths / self.speed
        self.starts = np.concatenate([[0.0], np.cumsum(self.durations)])

    @property
    def duration(self) -> float:
        return float(self.starts[-1])

    def positions(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.clip(np.searchsorted(self.starts, t, side="right") - 1, 0, len(self.durations) - 1)
        s = np.clip((t - self.starts[k]) / self.durations[k], 0.0, 1.0)
        sigma = 10 * s**3 - 15 * s**4 + 6 * s**5
        a, b = self.points[k], self.points[k + 1]
        return a + sigma[:, None] * (b - a)


def tool_path(path: dict, file: str) -> ToolPath:
    """The ToolPath of a scenario's ``path`` section (``type``: sine | circle | waypoints)."""
    s = Section(path, file, "path")
    kind = s.str("type", choices=("sine", "circle", "waypoints"))
    if kind == "sine":
        p = SinePath(speed=s.float("speed", 0.6, min=0.0, strict=True), x0=s.float("x0", 0.1),
                     amplitude=s.float("amplitude", 0.5), wavenumber=s.float("wavenumber", 10.0),
                     y_offset=s.float("y_offset", 0.05), z=s.float("z", 0.01))
    elif kind == "circle":
        p = CirclePath(center=s.vector("center", 3, [0.4, 0.4, 0.01]),
                       radius=s.float("radius", 0.3, min=0.0, strict=True), rate=s.float("rate", 1.5))
    else:
        pts = s.list("points")
        rows = [as_vector(row, file, f"path.points[{i}]", 3) for i, row in enumerate(pts)]
        if len(rows) < 2:
            raise s.error("points", f"needs at least 2 waypoints, got {len(rows)}")
        for i in range(1, len(rows)):
            if np.linalg.norm(rows[i] - rows[i - 1]) < 1e-9:
                raise s.error(f"points[{i}]", "repeats the previous waypoint (zero-length segment)")
        p = WaypointPath(np.array(rows), s.float("speed", min=0.0, strict=True))
    s.done()
    return p


__all__ = ["ToolPath", "SinePath", "CirclePath", "WaypointPath", "tool_path", "ConfigError"]
