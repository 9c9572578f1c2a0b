"""Online identification of the drives' degree of defect (the paper's measure of a defect) and of
the hydrodynamic scale, from the observers' D^. No rclpy here. docs/observer.md.

Per joint, the part of D (eq. 1, rotor side) that a model predicts is linear in two scale
factors (relative to the nominal model, 0 = nominal):

    D = th_f (kv a' + Mc(a')) + th_h P_h / ip + r                       (phi . th + r)

th_f: the drive's friction above nominal, the paper's degree of defect (its fault: kv and Mfr
+20 %, th_f = 0.2; one factor for both: separate viscous and Coulomb factors are nearly
collinear whenever |a'| varies little within the memory, and their wrong split then shows at
the next reversal, where Mc flips and kv a' does not);
th_h: the arm's hydrodynamics above the model (the paper's plant: +0.2 on drag, added mass and
added inertia); r: the rest (the error of P from the tracking error, the plant's smooth
Coulomb law, noise). phi are evaluated on the reference (inversion.ReferenceInversion.regressors,
known in advance and noise-free) and passed through the observer's own low-pass (``filter_tau``)
so that they lag like D^ does. Recursive least squares with exponential forgetting on the
columns normalised by their RMS along the reference (``scales``):

    z = F(phi) / s,  k = P z / (lambda + z' P z),  th_n += k (D^ - z' th_n),  P = (P - k z' P) / lambda

kept stable and bounded: no update before ``start`` (the first 0.5 s: a reference that starts
at speed from rest leaves a transient whose D is tracking error, not a defect), nor while
|a*'| < ``min_speed`` (the Coulomb column jumps at a reversal, where D^ lags most), th
projected onto the box |th| <= ``bound`` after every update, trace(P) held <= ``p_max`` (no
covariance wind-up when the motion does not excite a column).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class IdentificationParams:
    forgetting: float = 0.995      # lambda per sample: memory h / (1 - lambda) = 0.2 s at 1 kHz
    filter_tau: float = 0.001      # s, the observer's LPF (observer_node filter_tau) applied to phi
    min_speed: float = 5.0         # rad/s rotor side (0.05 rad/s at the paper's output shafts)
    bound: float = 1.0             # |th| <= bound (each factor within 0 .. 2 x nominal)
    p0: float = 10.0               # initial covariance of the normalised factors
    p_max: float = 1.0e3           # bound of trace(P) per joint
    start: float = 0.5             # s of reference time before the first update

    def __post_init__(self):
        if not (0.0 < self.forgetting <= 1.0):
            raise ValueError(f"forgetting must be in (0, 1], got {self.forgetting}")
        if not (self.filter_tau >= 0 and self.min_speed >= 0 and self.bound > 0 and self.p0 > 0
                and self.p_max >= self.p0):
            raise ValueError(f"bad identification parameters {self}")


class DefectIdentifier:
    """RLS of D^ on the regressors (module docstring), one 2-parameter estimate per joint.
    ``theta`` (n, 2): th_f, th_h; ``residual``: D^ - F(phi) . th of the last update."""

    def __init__(self, scales, params: IdentificationParams = IdentificationParams()):
        s = np.asarray(scales, dtype=float)
        if s.ndim != 2 or not np.all(np.isfinite(s)) or np.any(s < 0):
            raise ValueError(f"scales must be a finite non-negative (n, k) array, got {s}")
        self.params = params
        self.n, self.k = s.shape
        self.active = s > 1e-12                      # a column that is zero along the reference stays at 0
        self.scales = np.where(self.active, s, 1.0)
        self.theta_n = np.zeros((self.n, self.k))   # normalised factors (th * s)
        self.P = np.repeat(params.p0 * np.eye(self.k)[None], self.n, axis=0)
        self.phi_f = None
        self.residual = np.zeros(self.n)
        self.updates = np.zeros(self.n, dtype=int)

    @property
    def theta(self) -> np.ndarray:
        return self.theta_n / self.scales

    def filtered(self, phi, dt: float) -> np.ndarray:
        """F(phi): the observer's first-order low-pass, initialised at the first sample."""
        phi = np.asarray(phi, dtype=float)
        tau = self.params.filter_tau
        if self.phi_f is None or tau == 0.0:
            self.phi_f = phi.copy()
        elif dt > 0:
            self.phi_f = self.phi_f + (1.0 - np.exp(-dt / tau)) * (phi - self.phi_f)
        return self.phi_f

    def update(self, dt: float, phi, D_hat, speed, t: float = np.inf) -> np.ndarray:
        """One sample: regressors ``phi`` (n, 2) on the reference, the observers' D^ (n,)
        (rotor side), the reference rotor speed (n,) for the dead zone, the reference time t
        (no update before ``start``). Returns theta (n, 2).
        Non-finite D^ is ignored (no update, the filter still runs)."""
        p = self.params
        pf = self.filtered(phi, dt)
        y = np.asarray(D_hat, dtype=float)
        z_all = np.where(self.active, pf / self.scales, 0.0)
        self.residual = y - np.sum(z_all * self.theta_n, axis=1)
        go = (np.abs(np.asarray(speed, float)) >= p.min_speed) & np.isfinite(y) & (t >= p.start)
        if not go.any():
            return self.theta
        z, Pj, th_n = z_all[go], self.P[go], self.theta_n[go]          # all joints at once
        Pz = np.einsum("nij,nj->ni", Pj, z)
        gain = Pz / (p.forgetting + np.sum(z * Pz, axis=1))[:, None]
        err = y[go] - np.sum(z * th_n, axis=1)
        lim = p.bound * self.scales[go]
        self.theta_n[go] = np.where(self.active[go], np.clip(th_n + gain * err[:, None], -lim, lim), 0.0)
        Pj = (Pj - gain[:, :, None] * Pz[:, None, :]) / p.forgetting
        Pj = 0.5 * (Pj + np.swapaxes(Pj, 1, 2))
        tr = np.trace(Pj, axis1=1, axis2=2)
        Pj = Pj * np.minimum(1.0, p.p_max / tr)[:, None, None]
        self.P[go] = Pj
        self.updates[go] += 1
        return self.theta

    def model(self, phi) -> np.ndarray:
        """phi . th (n,): the identified part of D for regressors phi (unfiltered: on the reference now)."""
        return np.sum(np.asarray(phi, float) * self.theta, axis=1)
