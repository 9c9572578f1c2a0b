"""Adaptive compensator of the drive (paper eqs. 22, 23; NOTES.md section 4). No rclpy here.

It makes the real drive behave like the nominal unloaded drive of eq. 20
(L J alpha''' + J R alpha'' + kw km alpha' = kg km u^), u^ from the TACD:

    eq. 23 (default, L neglected):
        u = [kv R a' + R (P/ip + D^ + Mc(a'))] / (kg km) + u^
    eq. 22 (full):
        u = [kv L a'' + kv R a' + L (P'/ip + D^') + R (P/ip + D^ + Mc(a'))] / (kg km) + u^

a' = measured rotor speed. In eq. 22, a'', P' and D^' are filtered backward differences of
the sampled a', P, D^: y_k = (tau y_{k-1} + x_k - x_{k-1}) / (tau + dt), i.e. s/(tau s + 1)
discretised by backward Euler (tau = 0: the plain finite difference).
"""
from __future__ import annotations

import numpy as np

from umm_common.timing import MIN_SAMPLE_INTERVAL


class FilteredDerivative:
    """x' of a sampled signal: backward Euler of s / (tau s + 1); 0 at the first sample."""

    def __init__(self, tau: float = 0.0):
        if tau < 0:
            raise ValueError(f"tau must be >= 0, got {tau}")
        self.tau = float(tau)
        self.prev = None
        self.value = None

    def update(self, x, dt: float) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self.prev is None or not dt > MIN_SAMPLE_INTERVAL:
            if self.prev is None:
                self.value = np.zeros_like(x)
            self.prev = x.copy()
            return self.value.copy()
        self.value = (self.tau * self.value + (x - self.prev)) / (self.tau + dt)
        self.prev = x.copy()
        return self.value.copy()


class AdaptiveCompensator:
    """u - u^ of eq. 23 (``full=False``) or eq. 22 (``full=True``) for the nominal ``drives``."""

    def __init__(self, drives, full: bool = False, derivative_tau: float = 0.002,
                 estimate_derivative: bool = False):
        self.drives = drives
        self.full = bool(full)
        self.estimate_derivative = bool(estimate_derivative)
        self.d_alpha = FilteredDerivative(derivative_tau)
        self.d_load = FilteredDerivative(derivative_tau)

    def reset(self) -> None:
        self.d_alpha = FilteredDerivative(self.d_alpha.tau)
        self.d_load = FilteredDerivative(self.d_load.tau)

    def voltage(self, alpha_dot, P, D_hat=0.0, dt: float = 0.0, alpha_ddot=None, load_dot=None) -> np.ndarray:
        """Compensating command (V) for rotor speed ``alpha_dot``, output-shaft P (N m) and
        rotor-side D^ (N m). For eq. 22, ``alpha_ddot`` and ``load_dot`` (= P'/ip + D^') may be
        given exactly (then D^' is included); otherwise they are differentiated from the samples (needs dt > 0)."""
        d = self.drives
        a = np.asarray(alpha_dot, dtype=float)
        load = np.asarray(P, dtype=float) / d.ip + np.asarray(D_hat, dtype=float)
        u = (d.kv * d.R * a + d.R * (load + d.coulomb(a))) / (d.kg * d.km)
        if self.full:
            add = self.d_alpha.update(a, dt) if alpha_ddot is None else np.asarray(alpha_ddot, float)
            # D^' only if asked: differentiating the observer's output closes a fast loop
            # through the current (docs/controller.md); by default L P'/ip only
            diffed = load if self.estimate_derivative else np.asarray(P, dtype=float) / d.ip
            ldot = self.d_load.update(diffed, dt) if load_dot is None else np.asarray(load_dot, float)
            u = u + (d.kv * d.L * add + d.L * ldot) / (d.kg * d.km)
        return u
