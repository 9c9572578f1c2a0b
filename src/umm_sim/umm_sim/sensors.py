"""The drive stack's sensors: what a real drive makes of the plant state (docs/sim.md, "Sensors").
No rclpy here; :class:`umm_sim.simulation.Simulation` calls :meth:`SensorModel.measure` once per
published state.

Per joint, in this order (scenario ``sensors``, values x ``scale``):

- angle: q + position noise (output rad), quantised to 2 pi / counts of the shaft the encoder
  sits on (``encoder_at``: rotor -> alpha = ip q quantised, output -> q quantised);
- velocity: ``measured`` = the drive's own estimate, alpha' + velocity noise (rotor rad/s);
  ``difference`` = (alpha_m[k] - alpha_m[k']) / ((k - k') T) of the published (quantised) rotor
  angle since the previous measured state k' (0 at the first state, the arm starts at rest);
- current: I + bias + current noise (A);
- latency: the state published at step k is the one measured at step k - latency (the first
  one before that), stamped k: the consumer does not know the delay.

One numpy Generator seeded with ``seed``, 3 n standard normal draws per measured state, always
(so a seed gives the same numbers whatever the stds), except for an exact model (no noise,
bias, quantisation or differencing), which returns the state as it is. Never applied to the plant state.
"""
from __future__ import annotations

import math
from collections import deque

import numpy as np


class SensorModel:
    """Seeded sensor model of n drives (``sensors``: umm_scenario.scenario.Sensors)."""

    def __init__(self, sensors, n: int, ip=None, control_period: float = 0.001):
        self.spec = s = sensors
        self.n = n
        self.ip = np.ones(n) if ip is None else np.broadcast_to(np.asarray(ip, float), (n,)).copy()
        self.dt = float(control_period)
        self.rng = np.random.default_rng(s.seed)
        k = 0.0 if s.ideal else s.scale
        self.position_noise = k * s.position_noise
        self.velocity_noise = k * s.velocity_noise
        self.current_noise = k * s.current_noise
        self.current_bias = k * s.current_bias
        #: angle quantum of the encoder's shaft (rad), 0 = exact
        self.resolution = k * 2.0 * math.pi / s.encoder_counts if s.encoder_counts > 0 and k > 0 else 0.0
        self.difference = s.velocity == "difference" and k > 0
        self.latency = int(s.latency)
        #: no noise, bias, quantisation or differencing: a sample is the true state (no draws)
        self.exact = not (self.position_noise > 0 or self.velocity_noise > 0 or self.current_noise > 0
                          or np.any(self.current_bias != 0) or self.resolution > 0 or self.difference)
        self._prev = None                               # (k, alpha_m) of the last measured state
        self._queue = deque(maxlen=self.latency + 1)    # (k, measurement) in measuring order

    def reset(self) -> None:
        """A new run: no previous angle, nothing in the latency queue (the Generator runs on)."""
        self._prev = None
        self._queue.clear()

    def quantise(self, q):
        """Output angle (rad) as the encoder reads it (q, already with its noise)."""
        if self.resolution <= 0.0:
            return q
        if self.spec.encoder_at == "rotor":
            return np.round(self.ip * q / self.resolution) * self.resolution / self.ip
        return np.round(q / self.resolution) * self.resolution

    def sample(self, k: int, q, alpha_dot, current):
        """(q, alpha', I) measured at step k (no latency)."""
        if self.exact:
            return np.array(q, float), np.array(alpha_dot, float), np.array(current, float)
        z = self.rng.standard_normal(3 * self.n)
        n = self.n
        qm = self.quantise(np.asarray(q, float) + self.position_noise * z[0:n])
        if self.difference:
            if self._prev is None or k <= self._prev[0]:
                am = np.zeros(n)
            else:
                am = self.ip * (qm - self._prev[1]) / ((k - self._prev[0]) * self.dt)
            self._prev = (k, qm)
        else:
            am = np.asarray(alpha_dot, float) + self.velocity_noise * z[n:2 * n]
        Im = np.asarray(current, float) + self.current_bias + self.current_noise * z[2 * n:]
        return qm, am, Im

    def measure(self, q, alpha_dot, current, k: int | None = None):
        """(q, alpha', I) published at step k: the sample of step k - latency."""
        if k is None:
            k = (self._queue[-1][0] + 1) if self._queue else 0
        self._queue.append((k, self.sample(k, q, alpha_dot, current)))
        due = [m for kk, m in self._queue if kk <= k - self.latency]
        return due[-1] if due else self._queue[0][1]     # not that old yet: the first measurement
