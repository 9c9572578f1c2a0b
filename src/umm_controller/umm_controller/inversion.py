"""The whole drive inverted along the reference (paper eq. 22 on q*, q*', q*''; eq. 1). No rclpy.

Along the reference every load of eq. 1 is known in advance, hence the current the drive
needs (eq. 1 solved for I, a* = ip q*):

    I*(t) = [J a*'' + (1 + th_f) (kv a*' + Mc(a*')) + (P* + th_h P*_h) / ip] / km

P* = arm.inverse_dynamics(q*, q*', q*'') and P*_h its hydrodynamic part (added mass, added
inertia, drag), evaluated once on every sample of the reference (the controller gets the
whole reference at once); th = the identified degree of defect (identification.py, 0 = the
nominal model). The armature circuit L I' = kg u - kw a' - R I under a command held over one
control period h (zero-order hold, what the drive gets) goes from I*(t) to I*(t + h) when

    kg u_inv(t) = R [I*(t + h) - e^{-h/T} I*(t)] / (1 - e^{-h/T}) + kw [(1 - w) a*'(t) + w a*'(t + h)]

(T = L/R; w = 1 - (T/h) (1 - e^{-h/T} (1 + h/T)) / (1 - e^{-h/T}), 0.508 at h/T = 0.1, weighs the
back-EMF as the circuit does, exact for a*' linear within the period, as the reference
interpolates it). For h -> 0 this is eq. 22 on the reference,
kg km u = L J a*''' + J R a*'' + kw km a*' (eq. 20) + kv L a*'' + kv R a*' + L (P*'/ip + Mc')
+ R (P*/ip + Mc): the L P*'/ip term comes from the exact difference of P* at t and t + h on
the reference, nothing is differentiated from measurements. A Coulomb flip at a reversal of a*
is a step of I* between two samples: the held command makes it within the period that ends at
the first sample past the reversal, i.e. the flip is anticipated by the electrical lag (one
extra 0.34 V for one period with the paper's drives: 2 Mfr L / (km kg h)). ``coulomb_width``
> 0 (rad/s, rotor side) smooths the flip to Mfr tanh(a*'/width) instead. An amplifier in
current mode (command_interface current | effort) is inverted the same way through its own
current loop (``current_command``).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def _interp(rows, k0, k1, w, i):
    return rows[k0, i] if w == 0.0 else (1.0 - w) * rows[k0, i] + w * rows[k1, i]


@njit(cache=True, inline="always")
def _find_row(ts, t):
    """Rows (k0, k1) and weight of the reference time t (not NaN) among the times ``ts``: before
    the first, the first row; after the last, past the end (m, m); else the bracketing rows."""
    m = ts.shape[0]
    if t <= ts[0]:
        return 0, 0, 0.0
    if t > ts[m - 1]:
        return m, m, 0.0
    if t == ts[m - 1]:
        return m - 1, m - 1, 0.0
    k = np.searchsorted(ts, t, side="right") - 1
    return k, k + 1, (t - ts[k]) / (ts[k + 1] - ts[k])


@njit(cache=True)
def _held_voltage(cur, phi, a1, ka0, ka1, wa, kb0, kb1, wb, theta, has_theta, km, R, kw, kg, x, h):
    """:meth:`ReferenceInversion.voltage` compiled (the same arithmetic as the NumPy it replaced):
    rows (ka0, ka1, wa) at t and (kb0, kb1, wb) at t + h."""
    n = cur.shape[1]
    out = np.empty(n)
    for i in range(n):
        i0 = _interp(cur, ka0, ka1, wa, i)
        i1 = _interp(cur, kb0, kb1, wb, i)
        if has_theta:
            s0 = 0.0
            s1 = 0.0
            for c in range(theta.shape[1]):
                s0 += theta[i, c] * _interp(phi[:, :, c], ka0, ka1, wa, i)
                s1 += theta[i, c] * _interp(phi[:, :, c], kb0, kb1, wb, i)
            i0 = i0 + s0 / km[i]
            i1 = i1 + s1 / km[i]
        xh = h * x[i]
        decay = np.exp(-xh)
        w = 1.0 - (1.0 - decay * (1.0 + xh)) / (xh * (1.0 - decay))
        a_eff = (1.0 - w) * _interp(a1, ka0, ka1, wa, i) + w * _interp(a1, kb0, kb1, wb, i)
        out[i] = (R[i] * (i1 - decay * i0) / (1.0 - decay) + kw[i] * a_eff) / kg[i]
    return out

#: columns of the identification's regressor (rotor side, N m): kv a*' + Mc(a*'), P*_h / ip and,
#: with ``payload``, P*_m / ip: the torque a 1 kg point mass at the tool adds along the reference
REGRESSORS = ("friction", "hydrodynamic", "payload")


class ReferenceInversion:
    """The drive command that makes the nominal (or identified) drives and arm follow the
    reference exactly; see the module docstring. ``joint_names`` is the reference's (and
    the drives') joint order, the arm's may differ. Everything that depends on the reference
    only is computed once on its samples (``rows``); a step interpolates linearly between two
    rows (exact at the samples, the lockstep case)."""

    def __init__(self, arm, drives, reference, coulomb_width: float = 0.0, payload: bool = False):
        if coulomb_width < 0:
            raise ValueError(f"coulomb_width must be >= 0, got {coulomb_width}")
        self.drives = d = drives
        self.coulomb_width = float(coulomb_width)
        names = list(reference.joint_names)
        if sorted(names) != sorted(arm.joint_names):
            raise ValueError(f"reference joints {names} are not the arm's {list(arm.joint_names)}")
        to_arm = [names.index(j) for j in arm.joint_names]       # arm order <- reference order
        from_arm = [list(arm.joint_names).index(j) for j in names]
        self.t = np.asarray(reference.t, dtype=float)
        m, n = len(self.t), len(names)
        P = np.empty((m, n))
        Ph = np.empty((m, n))
        Pm = np.empty((m, n))
        loaded = arm.with_payload(1.0 + arm.payload[0], arm.payload[1], arm.payload[2]) if payload else None
        for k in range(m):
            q, qd, qdd = (np.ascontiguousarray(a[k][to_arm]) for a in (reference.q, reference.qd, reference.qdd))
            P[k] = arm.inverse_dynamics(q, qd, qdd)[from_arm]
            Ph[k] = arm.hydrodynamic_torques(q, qd, qdd)[from_arm]
            if payload:
                Pm[k] = loaded.inverse_dynamics(q, qd, qdd)[from_arm] - P[k]
        z = np.zeros(n)
        q_end = np.ascontiguousarray(reference.q[-1][to_arm])
        P_rest = arm.inverse_dynamics(q_end, z, z)[from_arm]
        Pm_rest = (loaded.inverse_dynamics(q_end, z, z)[from_arm] - P_rest) if payload else z
        if not (np.all(np.isfinite(P)) and np.all(np.isfinite(Ph)) and (not payload or np.all(np.isfinite(Pm)))):
            raise ValueError("the arm's inverse dynamics is not finite along the reference")
        self.P, self.Ph = P, Ph
        a1, a2 = d.ip * reference.qd, d.ip * reference.qdd
        friction = d.kv * a1 + d.coulomb(a1, coulomb_width)
        # rows: rotor speed a*', nominal I*, the R-terms' load kv a*' + Mc + P*/ip, regressors;
        # one more row for after the end (the arm at rest at the last point, P* = P(q_end, 0, 0))
        self._a1 = np.vstack([a1, z])
        self._current = np.vstack([(d.J * a2 + friction + P / d.ip) / d.km, P_rest / d.ip / d.km])
        self._static = np.vstack([friction + P / d.ip, P_rest / d.ip])
        cols = [friction, Ph / d.ip] + ([Pm / d.ip] if payload else [])
        rest = np.stack([z, z] + ([Pm_rest / d.ip] if payload else []), axis=1)[None]
        self._phi = np.concatenate([np.stack(cols, axis=2), rest])
        #: per joint, the RMS of each regressor column along the reference (scales of the identification)
        self.scales = np.sqrt(np.mean(self._phi[:-1] ** 2, axis=0))
        self._x = drives.R / drives.L      # 1/T, the armature's rate
        self._no_theta = np.zeros((n, self._phi.shape[2]))
        self._cache = {}

    def _row(self, t: float):
        """(k0, k1, w): rows and weight of t; before the start the first row, after the end the rest
        row. The last two times are remembered (a step asks for t and t + h several times)."""
        cache = self._cache
        if t in cache:
            return cache[t]
        if len(cache) > 3:
            cache.clear()
        cache[t] = found = self._find(t)
        return found

    def _find(self, t: float):
        if t != t:
            raise ValueError("reference time is not a number")
        return _find_row(self.t, float(t))

    def _at(self, rows, t: float):
        k0, k1, w = self._row(t)
        if w == 0.0:
            return rows[k0]
        return (1.0 - w) * rows[k0] + w * rows[k1]

    # ------------------------------------------------------------------ along the reference
    def regressors(self, t: float) -> np.ndarray:
        """(n, 2) (with ``payload`` (n, 3)) columns REGRESSORS at reference time t (rotor side,
        N m, nominal values)."""
        return self._at(self._phi, t).copy()

    def current(self, t: float, theta=None) -> np.ndarray:
        """I*(t) (A): eq. 1 solved for the current along the reference, model scaled by 1 + theta."""
        i = self._at(self._current, t)
        if theta is not None:
            i = i + np.sum(np.asarray(theta, float) * self._at(self._phi, t), axis=1) / self.drives.km
        return i.copy() if theta is None else i

    def voltage(self, t: float, h: float, theta=None) -> np.ndarray:
        """u_inv(t) (V): the command held over [t, t + h] that takes the current from I*(t) to
        I*(t + h) (module docstring). h <= 0: the continuous limit is not defined; raises."""
        if not h > 0:
            raise ValueError(f"control period must be > 0, got {h}")
        d = self.drives
        ka0, ka1, wa = self._row(t)
        kb0, kb1, wb = self._row(t + h)
        th = self._no_theta if theta is None else np.asarray(theta, dtype=float)
        return _held_voltage(self._current, self._phi, self._a1, ka0, ka1, wa, kb0, kb1, wb, th, theta is not None,
                             d.km, d.R, d.kw, d.kg, self._x, float(h))

    def current_command(self, t: float, h: float, bandwidth, theta=None) -> np.ndarray:
        """I_cmd(t) (A) for an amplifier in current mode whose loop is I/I_cmd = wc / (s + wc)
        (``bandwidth`` wc, rad/s per drive), held over [t, t + h]: the continuous inversion
        I* + I*'/wc at the period's middle, [I*(t) + I*(t + h)] / 2 + [I*(t + h) - I*(t)] / (wc h).
        The loop settles within the period (wc h = 3 with the paper's drives), so what moves
        the arm is the period's mean current: for a ramp of I* this command makes it exactly the
        mean of I*, where aiming at I*(t + h) at the period's end (as ``voltage`` does through
        the slow armature, T = 10 h) would overshoot it by 0.18 h I*' (the torque early)."""
        if not h > 0:
            raise ValueError(f"control period must be > 0, got {h}")
        i0, i1 = self.current(t, theta), self.current(t + h, theta)
        return 0.5 * (i0 + i1) + (i1 - i0) / (np.asarray(bandwidth, dtype=float) * h)

    def static_voltage(self, t: float, theta=None) -> np.ndarray:
        """The R terms of eq. 23 on the reference: [kv R a*' + R (P*/ip + Mc(a*') + th . phi)] / (kg km)
        (V), what the measured eq. 23 replaces in the feedback form (control.py)."""
        d = self.drives
        load = self._at(self._static, t)
        if theta is not None:
            load = load + np.sum(np.asarray(theta, float) * self._at(self._phi, t), axis=1)
        return d.R * load / (d.kg * d.km)


def warm_up(drives) -> None:
    """The held-voltage kernel called once, with and without identified factors, and the row
    search the general path calls from Python (control.warm_up: loading a kernel from the cache
    takes ~0.2 s, which the first degraded-mode state of a run would otherwise pay)."""
    n = drives.n
    _find_row(np.array([0.0, 1.0]), 0.5)
    rows = np.zeros((2, n))
    for theta, has in ((np.zeros((n, 3)), True), (np.zeros((n, 2)), False)):
        _held_voltage(rows, np.zeros((2, n, theta.shape[1])), rows, 0, 1, 0.5, 0, 1, 0.5, theta, has,
                      drives.km, drives.R, drives.kw, drives.kg, drives.R / drives.L, 1e-3)
