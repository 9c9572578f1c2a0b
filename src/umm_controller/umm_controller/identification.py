"""Online identification of the drives' degree of defect (the paper's measure of a defect) and of
the hydrodynamic scale, from the observers' D^. No rclpy here. docs/observer.md.

Per joint, the part of D (eq. 1, rotor side) that a model predicts is linear in scale factors
(relative to the nominal model, 0 = nominal):

    D = th_f (kv a' + Mc(a')) + th_h P_h / ip [+ m P_m / ip] + r          (phi . th + r)

th_f: the drive's friction above nominal, the paper's degree of defect (its fault: kv and Mfr
+20 %, th_f = 0.2; one factor for both: separate viscous and Coulomb factors are nearly
collinear whenever |a'| varies little within the memory, and their wrong split then shows at
the next reversal, where Mc flips and kv a' does not);
th_h: the arm's hydrodynamics above the model (the paper's plant: +0.2 on drag, added mass and
added inertia); m: an unknown payload at the tool, kg (P_m: the torque of 1 kg there); th_h
and m are properties of the arm, one value for all joints (``shared``); r: the rest (the error
of P from the tracking error, the plant's smooth Coulomb law, noise). phi are evaluated on
the reference (inversion.ReferenceInversion.regressors, known in advance and noise-free) and
passed through the observer's own low-pass (``filter_tau``) so that they lag like D^ does.
Recursive least squares with exponential forgetting on the columns normalised by their RMS
along the reference (``scales``), all joints' equations of a sample in one update (Z: n rows,
one column per factor):

    K = P Z' (lambda I + Z P Z')^-1,  th_n += K (D^ - Z th_n),  P = (P - K Z P) / lambda

kept stable and bounded: no update before ``start`` (the first 0.5 s: a reference that starts
at speed from rest leaves a transient whose D is tracking error, not a defect), nor while
|a*'| < ``min_speed`` (the Coulomb column jumps at a reversal, where D^ lags most), th
projected onto the box |th| <= ``bounds`` after every update, trace(P) held <= ``p_max`` per
joint (no covariance wind-up when the motion does not excite a column).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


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


@njit(cache=True)
def _rls_update(pf, y, speed, t, scales, idx, active, theta_n, P, limits, min_speed, start, lam, cap,
                residual, updates) -> bool:
    """One sample of the RLS of the class docstring, compiled (per sample the NumPy version built
    Z, S and K with a dozen small array calls, ~95 us at n = 3): Z from the filtered regressors
    ``pf``, the residual (written into ``residual``), then for the rows that may learn ``go`` the
    gain through a Cholesky solve of the SPD S = lam I + Z P Z', the bounded update of
    ``theta_n`` and ``P`` (in place). Returns False when no row may learn."""
    n, k = pf.shape
    m = theta_n.shape[0]
    Z = np.zeros((n, m))
    for i in range(n):
        for c in range(k):
            j = idx[i, c]
            if active[j]:
                Z[i, j] += pf[i, c] / scales[j]
    rows = np.empty(n, dtype=np.int64)
    g = 0
    for i in range(n):
        zt = 0.0
        for j in range(m):
            zt += Z[i, j] * theta_n[j]
        residual[i] = y[i] - zt
        if abs(speed[i]) >= min_speed and np.isfinite(y[i]) and t >= start:
            rows[g] = i
            g += 1
    if g == 0:
        return False
    ZP = np.zeros((g, m))                  # Zg P
    for a in range(g):
        for j in range(m):
            acc = 0.0
            for l in range(m):
                acc += Z[rows[a], l] * P[l, j]
            ZP[a, j] = acc
    S = np.zeros((g, g))                   # lam I + Zg P Zg'
    for a in range(g):
        for b in range(g):
            acc = 0.0
            for l in range(m):
                acc += ZP[a, l] * Z[rows[b], l]
            S[a, b] = acc + (lam if a == b else 0.0)
    L = np.zeros((g, g))                   # S = L L'
    for a in range(g):
        for b in range(a + 1):
            acc = S[a, b]
            for l in range(b):
                acc -= L[a, l] * L[b, l]
            if a == b:
                L[a, a] = np.sqrt(acc) if acc > 0.0 else 1e-300
            else:
                L[a, b] = acc / L[b, b]
    X = np.zeros((g, m))                   # S^-1 Zg P, column by column
    for j in range(m):
        for a in range(g):
            acc = ZP[a, j]
            for l in range(a):
                acc -= L[a, l] * X[l, j]
            X[a, j] = acc / L[a, a]
        for a in range(g - 1, -1, -1):
            acc = X[a, j]
            for l in range(a + 1, g):
                acc -= L[l, a] * X[l, j]
            X[a, j] = acc / L[a, a]
    e = np.empty(g)                        # innovation y - Zg th
    for a in range(g):
        e[a] = residual[rows[a]]
    for j in range(m):                     # th += K e, K = X'
        acc = theta_n[j]
        for a in range(g):
            acc += X[a, j] * e[a]
        if not active[j]:
            acc = 0.0
        elif acc > limits[j]:
            acc = limits[j]
        elif acc < -limits[j]:
            acc = -limits[j]
        theta_n[j] = acc
    Pn = np.empty((m, m))                  # (P - K Zg P) / lam, symmetrised
    for a in range(m):
        for b in range(m):
            acc = P[a, b]
            for l in range(g):
                acc -= X[l, a] * ZP[l, b]
            Pn[a, b] = acc / lam
    tr = 0.0
    for a in range(m):
        for b in range(m):
            P[a, b] = 0.5 * (Pn[a, b] + Pn[b, a])
        tr += P[a, a]
    if tr > cap:
        f = cap / tr
        for a in range(m):
            for b in range(m):
                P[a, b] *= f
    for a in range(g):
        updates[rows[a]] += 1
    return True


class DefectIdentifier:
    """RLS of D^ on the regressors (module docstring). ``theta`` (n, k): the factors per joint
    and column; ``residual``: D^ - F(phi) . th of the last update. A column listed in
    ``shared`` has one factor for all joints (a property of the arm, not of a drive: the
    hydrodynamic scale, a payload), identified from every joint's D^ at once (multi-output RLS:
    all joints' equations of a sample in one update, so a joint that hardly sees a column is
    covered by the others); the other columns have one factor per joint (the drives' friction)."""

    def __init__(self, scales, params: IdentificationParams = IdentificationParams(), bounds=None, shared=()):
        """``scales`` (n, k): the columns' RMS along the reference; ``bounds`` (k,): |th| limit
        per column (default ``params.bound`` for every column); ``shared``: column indices."""
        s = np.asarray(scales, dtype=float)
        if s.ndim != 2 or not np.all(np.isfinite(s)) or np.any(s < 0):
            raise ValueError(f"scales must be a finite non-negative (n, k) array, got {s}")
        self.params = params
        self.n, self.k = n, k = s.shape
        b = np.full(k, params.bound) if bounds is None else np.asarray(bounds, dtype=float)
        if b.shape != (k,) or not np.all(b > 0):
            raise ValueError(f"bounds must be {k} values > 0, got {bounds}")
        if any(not 0 <= c < k for c in shared):
            raise ValueError(f"shared columns must be in 0..{k - 1}, got {shared}")
        idx = np.empty((n, k), dtype=int)
        sp, bp, m = [], [], 0
        for c in range(k):
            if c in shared:
                idx[:, c] = m
                sp.append(np.sqrt(np.mean(s[:, c] ** 2)))
                bp.append(b[c])
                m += 1
            else:
                idx[:, c] = m + np.arange(n)
                sp.extend(s[:, c])
                bp.extend([b[c]] * n)
                m += n
        self.idx, self.m = idx, m
        sp = np.asarray(sp)
        self.active = sp > 1e-12                # a parameter whose column is zero along the reference stays 0
        self.scales = np.where(self.active, sp, 1.0)
        self.limits = np.asarray(bp) * self.scales
        self.theta_n = np.zeros(m)              # normalised factors (th * scale)
        self.P = params.p0 * np.eye(m)
        self._rows = np.repeat(np.arange(n), k)
        self.phi_f = None
        self.residual = np.zeros(n)
        self.updates = np.zeros(n, dtype=int)

    @property
    def theta(self) -> np.ndarray:
        return (self.theta_n / self.scales)[self.idx]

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
        """One sample: regressors ``phi`` (n, k) on the reference, the observers' D^ (n,)
        (rotor side), the reference rotor speed (n,) for the dead zone, the reference time t
        (no update before ``start``). Returns theta (n, k).
        Non-finite D^ is ignored (no update, the filter still runs)."""
        p = self.params
        pf = self.filtered(phi, dt)
        self.residual = np.empty(self.n)
        speed = np.asarray(speed, dtype=float)
        if speed.shape != (self.n,):                     # a scalar (or broadcastable) speed
            speed = np.ascontiguousarray(np.broadcast_to(speed, (self.n,)))
        _rls_update(pf, np.asarray(D_hat, dtype=float), speed, float(t), self.scales,
                    self.idx, self.active, self.theta_n, self.P, self.limits, p.min_speed, p.start, p.forgetting,
                    p.p_max * self.m / self.k, self.residual, self.updates)
        return self.theta

    def model(self, phi) -> np.ndarray:
        """phi . th (n,): the identified part of D for regressors phi (unfiltered: on the reference now)."""
        return np.sum(np.asarray(phi, float) * self.theta, axis=1)


def warm_up(n: int = 3) -> None:
    """The RLS kernel called once (control.warm_up): shared and per-joint columns, learning rows."""
    ident = DefectIdentifier(np.ones((n, 3)), shared=(1, 2))
    for _ in range(2):
        ident.update(1e-3, np.ones((n, 3)), np.ones(n), np.full(n, 10.0), t=1.0)
