"""Per-drive diagnostic sliding-mode observers of the unmodelled rotor torque D (paper eq. 17).

Sign-consistent form (NOTES.md section 3), one observer per drive, vectorised over the
joints, on the *nominal* drive model (``umm_dynamics.drive.Drives``), e = alpha' - x::

    x'  = (km I - kv alpha' - Mc(alpha') - P/ip) / J + K e + v       (eq. 17)
    v   = g* sign(e)                          variant "sign" (the paper's)
        = g* sat(e / phi)                     variant "boundary_layer"
    e'  = -D/J - K e - v   ->  on the sliding surface K e + v = -D/J
    D^  = -J LPF(K e + v)                     (rotor side, N m; the paper filters v, and
                                               K e = 0 on the surface; filtering K e + v also
                                               removes the K/(K + g*/phi) bias of the layer)

Discretisation: between two samples (1 ms apart) the observer ODE is integrated with
``substeps`` explicit Euler steps, the inputs (alpha', km I, P) linearly interpolated between
the two samples (first-order hold: the update for sample k runs once sample k is in, so this
is causal). The LPF is first order with time constant ``filter_tau``, applied to the mean of
K e + v over the sample interval. No rclpy here.

The diagnosis observer (ObserverBank's default, ``AngleObserver``) runs on the measured angle
instead: an interacting multiple model of two Kalman filters on (alpha, alpha', d, d') with eq. 1
as their process model (docs/observer.md, "Noise: the diagnosis observer on the angle").
"""
from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace

import numpy as np
from numba import njit

from umm_common.config import all_finite
from umm_common.timing import MIN_SAMPLE_INTERVAL
from umm_dynamics.drive import (AMP_CURRENT, AMP_VOLTAGE, COMMAND_INTERFACES, _rotor_acceleration_flat,
                                amplifier_voltage, armature_current_rate, coulomb_torque)

VARIANTS = ("sign", "boundary_layer")
#: the speed the nominal friction kv alpha' + Mc(alpha') of eq. 17 is evaluated at
FRICTION_SPEEDS = ("measured", "estimate")
ESTIMATE_FILTERS = ("lowpass", "tracking")
#: samples after a (re)start not used for the noise estimate (the observer's own convergence)
NOISE_SKIP = 20


#: indices of SlidingModeObserver's per-call constants (``_smo_step``'s ``c``, built once per
#: (params, dt)): substeps N, h = dt / N, K, g*, phi, sign variant (1/0), friction at the
#: estimate (1/0), lam = exp(-dt / noise_window), sqrt(pi) / 2, tracking filter (1/0),
#: noise_target, bandwidth_min, bandwidth_max, 1 / filter_tau, dt / (2 filter_tau), the lowpass's
#: 1 - exp(-dt / filter_tau), dt
_C_N, _C_H, _C_K, _C_G, _C_PHI, _C_SIGN, _C_AT_EST, _C_LAM, _C_HSP, _C_TRACK, _C_TARGET, _C_BWMIN, _C_BWMAX, \
    _C_INV_TAU, _C_HALF_GAIN, _C_KLP, _C_DT = range(17)


@njit(cache=True)
def _model_acceleration(drv, a, m, P, at_estimate, out):
    """SlidingModeObserver.model_acceleration per drive (``drv`` rows J, kv, Mfr, ip): the drive
    model's own per-step kernel (``Drives.rotor_acceleration``), and with ``at_estimate`` the
    friction added back as NumPy did."""
    _rotor_acceleration_flat(drv[0], drv[1], drv[2], drv[3], m, a, P, out)
    if at_estimate:
        for i in range(out.shape[0]):
            out[i] = out[i] + (drv[1, i] * a[i] + coulomb_torque(drv[2, i], a[i], 0.0)) / drv[0, i]


@njit(cache=True)
def _smo_step(a0, a1, m0, m1, P0, P1, f0, f1, f_given, x0, drv, c, noise_on, st, x, residual, switching):
    """One sample of SlidingModeObserver.update after its restart check, compiled: the model
    accelerations f0 (``f_given`` bit 1: given in ``f0``) and f1 (bit 2: given in ``f1``, else
    written there) of eq. 1, the ``N`` explicit Euler substeps of eq. 17 between the two samples
    (inputs first-order held), then the noise level, the bandwidth and the estimate filter
    (``st`` rows in place: 0 w_filtered, 1 rate, 2 mad, 3 prev_w, 4 noise_level, 5 bandwidth,
    6 estimate_noise, 7 estimate). ``drv`` rows J, kv, Mfr, ip, kv / J, Mfr / J; ``c`` the
    constants (_C_*). Writes x (at the new sample), residual e = a1 - x and switching = mean
    K e + v; returns whether D^ is finite. The same arithmetic in the same order as the NumPy expressions it replaced
    (bit-identical)."""
    n = x0.shape[0]
    at_estimate = c[_C_AT_EST] > 0.5
    if not (f_given & 1):
        _model_acceleration(drv, a0, m0, P0, at_estimate, f0)
    if not (f_given & 2):
        _model_acceleration(drv, a1, m1, P1, at_estimate, f1)
    N = int(c[_C_N])
    h = c[_C_H]
    K = c[_C_K]
    g_star = c[_C_G]
    phi = c[_C_PHI]
    sign_variant = c[_C_SIGN] > 0.5
    # eq. 17's substeps (at_estimate: f0, f1 exclude the friction, evaluated at the estimate x)
    for i in range(n):
        x[i] = x0[i]
    w_sum = np.zeros(n)
    for j in range(N):
        s = j / N
        cc = s + 0.5 / N
        for i in range(n):
            e = (a0[i] + s * (a1[i] - a0[i])) - x[i]
            if sign_variant:
                v = g_star * (1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0))
            else:
                r = e / phi
                v = g_star * (-1.0 if r < -1.0 else (1.0 if r > 1.0 else r))
            w = K * e + v
            f = f0[i] + cc * (f1[i] - f0[i])
            if at_estimate:
                f = f - (drv[4, i] * x[i] + coulomb_torque(drv[5, i], x[i], 0.0))
            x[i] = x[i] + h * (f + w)
            w_sum[i] += w
    for i in range(n):
        residual[i] = a1[i] - x[i]
        switching[i] = w_sum[i] / N
    # the noise level of z = J (K e + v), the filter's bandwidth and the noise it leaves
    dt = c[_C_DT]
    lam = c[_C_LAM]
    tracking = c[_C_TRACK] > 0.5
    noise_target = c[_C_TARGET]
    bw_min = c[_C_BWMIN]
    bw_max = c[_C_BWMAX]
    wc_max = 0.0
    for i in range(n):
        jw = drv[0, i] * switching[i]
        if noise_on:
            diff = abs(jw - st[3, i])
            if np.isfinite(diff):
                st[2, i] = lam * st[2, i] + (1.0 - lam) * diff
            st[4, i] = c[_C_HSP] * st[2, i]
        st[3, i] = jw
        if tracking:
            sigma2 = max(st[4, i] ** 2, 1e-300)
            bw = noise_target ** 2 / (1.25 * sigma2 * dt)
            bw = bw_min if bw < bw_min else (bw_max if bw > bw_max else bw)
            st[5, i] = bw
            gain = 1.25 * bw * dt
        else:
            st[5, i] = c[_C_INV_TAU]
            gain = c[_C_HALF_GAIN]
        st[6, i] = st[4, i] * np.sqrt(min(gain, 1.0))
        if st[5, i] > wc_max:
            wc_max = st[5, i]
    # the estimate filter
    if tracking:
        n_sub = max(1, int(np.ceil(wc_max * dt / 0.5)))    # explicit Euler, wc h <= 0.5: stable at any dt
        hf = dt / n_sub
        for _ in range(n_sub):
            for i in range(n):
                wc = st[5, i]
                r = switching[i] - st[0, i]
                st[1, i] = st[1, i] + hf * wc * wc * r
                st[0, i] = st[0, i] + hf * (st[1, i] + 2.0 * wc * r)
    else:
        k_lowpass = c[_C_KLP]
        for i in range(n):
            st[0, i] = st[0, i] + k_lowpass * (switching[i] - st[0, i])
    finite = True
    for i in range(n):
        st[7, i] = -drv[0, i] * st[0, i]
        finite = finite and np.isfinite(st[7, i])
    return finite


#: FaultDetector's kernel modes: the per-sample part only (start-up, CUSUM learning), then the
#: CUSUM and the levels, then the window test and the levels
_DET_PRE, _DET_CUSUM, _DET_WINDOW = 0, 1, 2
#: indices of FaultDetector's per-call constants (``_detector_step``'s ``c``, built once per
#: (params, dt)): lam = exp(-dt / window), rise, reversal_hold, threshold, 0.8 threshold,
#: hold_off, error_factor threshold
_D_LAM, _D_RISE, _D_HOLD, _D_THR, _D_THR_LOW, _D_HOLD_OFF, _D_ERR = range(7)


@njit(cache=True)
def _detector_step(mode, t, dt, y, a, P, use_P, st, drv, c, learnt, stats, level, new, first_detection, counts, f,
                   ok):
    """FaultDetector.update after its phase is known, compiled (the same arithmetic as the NumPy
    it replaced). The per-sample part: ``st`` rows (in place) 0 num, 1 den, 2 theta, 3 lag2,
    4 sign, 5 reversal_t, 6 P_prev, 7 has_P_prev (1.0 / 0.0); writes f = kv alpha' + Mc(alpha')
    and ok. ``drv`` rows kv, Mfr, ip, lag_weight L/R; ``c`` the constants (_D_*). Then by
    ``mode`` (_DET_*) the CUSUM (``learnt`` rows sigma, Tc, h; ``stats`` rows statistic,
    clear statistic, in place) or the window test (``counts`` rows samples above, below, in
    place), and the new levels in ``new`` (``level`` on entry; ``first_detection`` in place)."""
    n = a.shape[0]
    kv, Mfr, ip, lag_coef = drv[0], drv[1], drv[2], drv[3]
    lam = c[_D_LAM]
    for i in range(n):
        if use_P:
            if st[7, i] > 0.5 and dt > 0:
                lag = lag_coef[i] * ((P[i] - st[6, i]) / (ip[i] * dt))
                if np.isfinite(lag):
                    st[3, i] = lag * lag
            st[6, i] = P[i]
            st[7, i] = 1.0
        fi = kv[i] * a[i] + coulomb_torque(Mfr[i], a[i], 0.0)
        f[i] = fi
        fd = fi * y[i]
        ff = fi * fi
        good = np.isfinite(fd) and np.isfinite(ff)
        ok[i] = good
        if good:
            st[0, i] = lam * st[0, i] + fd
            st[1, i] = lam * st[1, i] + ff
        st[2, i] = st[0, i] / max(st[1, i], 1e-300) if st[1, i] > 0 else 0.0
        ai = a[i]
        sg = 1.0 if ai > 0 else (-1.0 if ai < 0 else (0.0 if ai == 0 else np.nan))
        prev = st[4, i]
        if sg != prev and prev != 0 and sg != 0:
            st[5, i] = t
        if sg != 0:
            st[4, i] = sg
    if mode == _DET_PRE:
        return
    for i in range(n):
        if mode == _DET_CUSUM:
            # Page's CUSUM of the log-likelihood ratio, both ways (DetectorParams)
            nu = c[_D_RISE]
            y_ok = y[i] if (ok[i] and np.isfinite(y[i])) else 0.0
            evidence = ok[i] and (t - st[5, i] >= c[_D_HOLD]) and dt > 0
            sigma2 = learnt[0, i] ** 2 + st[3, i]
            s = (nu * f[i] / sigma2) * (y_ok - 0.5 * nu * f[i]) * (dt / learnt[1, i])
            if not (evidence and np.isfinite(s)):
                s = 0.0
            stats[0, i] = max(0.0, stats[0, i] + s)
            stats[1, i] = max(0.0, stats[1, i] - s)
            raise_ = level[i] == 0 and stats[0, i] > learnt[2, i]
            clear = level[i] > 0 and stats[1, i] > learnt[2, i]
            if raise_:
                stats[1, i] = 0.0
            if clear:
                stats[0, i] = 0.0
        else:
            counts[0, i] = counts[0, i] + 1 if st[2, i] > c[_D_THR] else 0
            counts[1, i] = counts[1, i] + 1 if st[2, i] < c[_D_THR_LOW] else 0
            raise_ = level[i] == 0 and counts[0, i] >= c[_D_HOLD_OFF]
            clear = level[i] > 0 and counts[1, i] >= c[_D_HOLD_OFF]
        # the levels: WARN on a raise, OK on a clear, ERROR while flagged with theta above
        if raise_:
            new[i] = 1
        if clear:
            new[i] = 0
        if new[i] > 0:
            new[i] = 2 if st[2, i] > c[_D_ERR] else 1
        if raise_ and np.isnan(first_detection[i]):
            first_detection[i] = t


@dataclass(frozen=True)
class ObserverParams:
    """Observer tuning (same on every joint). Paper: K = 10, g* = 7000, no filter constant.

    ``estimate_filter``: ``lowpass`` = first order, ``filter_tau`` (the former default);
    ``tracking`` = the type-2 filter D^' = v + 2 wc (z - D^), v' = wc^2 (z - D^) on
    z = -J (K e + v): no lag on a ramp of D, its bandwidth wc matched to the measured noise
    (docs/observer.md, "Noise"): wc = noise_target^2 / (1.25 sigma_w^2 dt) within
    [bandwidth_min, bandwidth_max], sigma_w the estimated std of the per-sample noise of z
    (``noise_window`` s of forgetting), 1.25 wc dt the filter's noise gain, so that the noise
    left on D^ is about ``noise_target`` (rotor N m)."""

    K: float = 10.0                # 1/s
    g_star: float = 7000.0         # rad/s^2
    filter_tau: float = 0.001      # s, LPF on the injection (estimate_filter: lowpass)
    variant: str = "boundary_layer"
    substeps: int = 10             # internal Euler steps per sample
    boundary: float = 0.0          # rad/s, phi of the boundary layer; 0 = 2 g* h
    friction_at: str = "measured"  # measured | estimate: the speed of the nominal friction
    estimate_filter: str = "lowpass"    # lowpass | tracking
    noise_target: float = 0.006    # rotor N m, std of the noise allowed on D^ (0.1 Mfr of the paper drives)
    bandwidth_min: float = 50.0    # rad/s
    bandwidth_max: float = 400.0   # rad/s
    noise_window: float = 0.5      # s, forgetting of the noise estimate

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if self.friction_at not in FRICTION_SPEEDS:
            raise ValueError(f"friction_at must be one of {FRICTION_SPEEDS}, got {self.friction_at!r}")
        if self.estimate_filter not in ESTIMATE_FILTERS:
            raise ValueError(f"estimate_filter must be one of {ESTIMATE_FILTERS}, got {self.estimate_filter!r}")
        if not (self.K >= 0 and self.g_star > 0 and self.filter_tau >= 0 and self.substeps >= 1
                and self.boundary >= 0 and self.noise_target > 0 and 0 < self.bandwidth_min <= self.bandwidth_max
                and self.noise_window > 0):
            raise ValueError(f"bad observer parameters {self}")


#: the diagnosis observer (docs/observer.md, "Noise"): the same eq. 17 on the same inputs, a
#: boundary layer of g*/phi = 500 1/s and the tracking filter matched to the measured noise. The
#: control estimate (ObserverParams defaults) stays fast: the compensator's loop through the
#: arm does not tolerate the narrower filter (measured: 11.5 mm on the circle with the nominal
#: sensors in acd_observer, against 2.9 mm).
DIAGNOSIS = dict(boundary=14.0, estimate_filter="tracking")


def diagnosis_params(params: ObserverParams, **changes) -> ObserverParams:
    """The diagnosis observer's parameters: ``params`` (gains, substeps, noise settings) with
    the DIAGNOSIS boundary layer and filter, then ``changes``."""
    return replace(params, **{**DIAGNOSIS, **changes})


class SlidingModeObserver:
    """n sliding-mode observers (eq. 17), one per drive of ``drives`` (nominal parameters).

    ``update(dt, alpha_dot, motor_torque, P)`` with the samples of one step (rotor speed
    rad/s, km I rotor-side N m, P output-shaft N m) returns D^ (rotor side, N m).
    After an update: ``residual`` = e at the sample (rad/s), ``switching`` = mean K e + v
    over the interval (rad/s^2, unfiltered), ``estimate`` = D^, ``noise_level`` = the
    estimated std of the per-sample noise of J (K e + v) (rotor N m), ``bandwidth`` = the
    filter's wc in force (rad/s; lowpass: 1/filter_tau), ``estimate_noise`` = the noise std it
    leaves on D^ (rotor N m).
    """

    #: rows of the state array the compiled kernel updates in place (_smo_step)
    _ROWS = ("w_filtered", "_rate", "_mad", "_prev_w", "noise_level", "bandwidth", "estimate_noise", "estimate")

    def __init__(self, drives, params: ObserverParams = ObserverParams()):
        self.drives = drives
        self.params = params
        n = drives.n
        self.x = np.zeros(n)
        self._st = np.zeros((len(self._ROWS), n))
        self.residual = np.zeros(n)
        self.switching = np.zeros(n)
        self._samples = 0
        self._has_prev_w = False
        self._prev = None   # (alpha_dot, motor_torque, P) of the previous sample
        self._f_prev = None  # (params, model acceleration) at the previous sample
        d = drives
        self._drive = tuple(np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), (n,)))
                            for v in (d.J, d.kv, d.Mfr, d.ip))
        self._per_J = (self._drive[1] / self._drive[0], self._drive[2] / self._drive[0])   # kv / J, Mfr / J
        #: the kernel's drive rows: J, kv, Mfr, ip, kv / J, Mfr / J
        self._drv = np.ascontiguousarray(np.stack(self._drive + self._per_J))
        #: the model acceleration in the kernel (the drives' per-step case of rotor_acceleration),
        #: else by model_acceleration
        self._flat = all(np.shape(v) == (n,) for v in (d.J, d.kv, d.Mfr, d.ip))
        self._c_for = (None, None)   # (params, dt) the constants _c were built for
        self._c = np.zeros(17)
        self.estimate_finite = True  # whether D^ of the last update is finite

    # the filter's state and outputs, rows of _st that the kernel writes in place: read as
    # copies (a value kept from one sample must not change with the next)
    w_filtered = property(lambda self: self._st[0].copy())
    noise_level = property(lambda self: self._st[4].copy())
    bandwidth = property(lambda self: self._st[5].copy())
    estimate_noise = property(lambda self: self._st[6].copy())
    estimate = property(lambda self: self._st[7].copy())

    def reset(self) -> None:
        self._prev = None
        self._f_prev = None
        self._has_prev_w = False
        self._samples = 0
        self._st[:] = 0.0

    def model_acceleration(self, alpha_dot, motor_torque, P) -> np.ndarray:
        """The nominal drive's alpha'' with D = 0 (eq. 1, ``Drives.rotor_acceleration``); with
        ``friction_at: estimate`` without the friction, which the kernel evaluates at x."""
        acc = self.drives.rotor_acceleration(motor_torque, alpha_dot, P)
        if self.params.friction_at == "estimate":
            d = self.drives
            acc = acc + (d.kv * alpha_dot + d.coulomb(alpha_dot)) / d.J
        return acc

    def _constants(self, dt: float) -> np.ndarray:
        """_smo_step's per-call constants for the present params and dt (kept while neither changes)."""
        p = self.params
        if self._c_for[0] is p and self._c_for[1] == dt:
            return self._c
        N = p.substeps
        h = dt / N
        tau = p.filter_tau
        tracking = p.estimate_filter == "tracking"
        c = np.zeros(17)
        c[_C_N], c[_C_H], c[_C_K], c[_C_G] = N, h, p.K, p.g_star
        c[_C_PHI] = p.boundary if p.boundary > 0 else 2.0 * p.g_star * h
        c[_C_SIGN] = p.variant == "sign"
        c[_C_AT_EST] = p.friction_at == "estimate"
        c[_C_LAM] = float(np.exp(-dt / p.noise_window))
        c[_C_HSP] = float(np.sqrt(np.pi) / 2.0)
        c[_C_TRACK] = tracking
        c[_C_TARGET], c[_C_BWMIN], c[_C_BWMAX] = p.noise_target, p.bandwidth_min, p.bandwidth_max
        c[_C_INV_TAU] = 1.0 / tau if tau > 0 else np.inf
        c[_C_HALF_GAIN] = dt / (2.0 * tau) if tau > 0 else 1.0
        c[_C_KLP] = 0.0 if tracking else (float(1.0 - np.exp(-dt / tau)) if tau > 0 else 1.0)
        c[_C_DT] = dt
        self._c, self._c_for = c, (p, dt)
        return c

    def update(self, dt: float, alpha_dot, motor_torque, P) -> np.ndarray:
        """One sample (compiled, _smo_step): eq. 17's substeps, then the noise level, the
        bandwidth and the estimate filter. noise_level: sigma of the per-sample noise of
        z = J (K e + v), from the forgetting mean of the magnitude of its first difference (robust
        to the rare jumps of D at reversals; for white noise E|z_k - z_k-1| = 2 sigma / sqrt(pi);
        z is the boundary layer's low-passed view of the inputs' noise, so this is a lower bound
        of the noise z carries, calibrated by the noise_target default, docs/observer.md). From 0
        at a start (and over the first NOISE_SKIP samples), so the filter starts at
        bandwidth_max and narrows as the noise shows. Not fed back from the filter's output:
        measured on the filter's input only (a level measured after the filter would include
        its own lag and narrow it further). Then the bandwidth matched to it (ObserverParams),
        and the estimate filter."""
        a1 = np.array(alpha_dot, dtype=float)
        m1 = np.array(motor_torque, dtype=float)
        P1 = np.array(P, dtype=float)
        if self._prev is None or not dt > MIN_SAMPLE_INTERVAL:   # dt = 0 or denormal: restart here
            self._prev = (a1, m1, P1)
            self._f_prev = None
            self.x = a1.copy()
            self.residual = np.zeros_like(a1)
            self.switching = np.zeros_like(a1)
            est = self.estimate
            self.estimate_finite = bool(np.isfinite(est).all())
            return est
        a0, m0, P0 = self._prev
        p = self.params
        c = self._constants(dt)
        n = a1.shape[0]
        # f0 is the previous interval's f1 (the same inputs) while the parameters are the same
        f_prev = self._f_prev
        if f_prev is not None and f_prev[0] is p:
            f0, given = f_prev[1], 1
        elif self._flat:
            f0, given = np.empty(n), 0
        else:
            f0, given = self.model_acceleration(a0, m0, P0), 1
        if self._flat:
            f1 = np.empty(n)
        else:
            f1 = self.model_acceleration(a1, m1, P1)
            given |= 2
        self._samples += 1
        noise_on = self._has_prev_w and self._samples > NOISE_SKIP
        x, residual, switching = np.empty(n), np.empty(n), np.empty(n)
        self.estimate_finite = _smo_step(a0, a1, m0, m1, P0, P1, f0, f1, given, self.x, self._drv, c, noise_on,
                                         self._st, x, residual, switching)
        self.x, self.residual, self.switching = x, residual, switching
        self._has_prev_w = True
        self._f_prev = (p, f1)
        self._prev = (a1, m1, P1)
        return self._st[7].copy()


#: the diagnosis observer's kinds (ObserverBank): the Kalman filter on the angle (default) or the
#: former sliding-mode observer on the speed with the tracking filter (DIAGNOSIS)
DIAGNOSIS_OBSERVERS = ("angle", "sliding_mode")
#: what ObserverBank publishes as the control estimate (the compensator's D^): the control
#: observer's (eq. 17 on the speed, fast) or the diagnosis observer's (the angle filter)
CONTROL_ESTIMATES = ("sliding_mode", "diagnosis")


@dataclass(frozen=True)
class AngleObserverParams:
    """The diagnosis observer on the measured rotor angle (docs/observer.md, "Noise: the diagnosis
    observer on the angle"): Kalman filters on (alpha, alpha', d, d'), d = -D/J, with eq. 1 as their process
    model, two of them in an interacting multiple model (IMM): the same model with a slow and a
    fast d (white d'' of intensity ``jerk_intensities`` (low, high), (rad/s^3)^2 s), switching
    with probability 1 - ``p_stay`` per sample, weighted by the likelihood of their innovations.
    Design noises at noise scale 1 (the nominal sensors of docs/sim.md): the angle's quantisation
    ``angle_resolution`` (rotor rad; noise std resolution / sqrt(12)) and the current's
    ``current_noise`` (rotor N m of km I per sample, white, entering as acceleration noise). The
    scale s = sigma(km I) / current_noise is measured online (sigma from the forgetting mean of
    the second difference of km I over ``noise_window`` s; the true current is smooth, L/R = 10
    ms), within [``scale_min``, ``scale_max``], and scales both. Nominal friction inside the
    filter: kv alpha' + Mfr tanh(alpha'/``friction_width``) at the filter's speed (smooth, so d
    stays smooth through a reversal); the published D^ puts the nominal Mfr sign(alpha') back
    with the sign of the measured speed, or tanh(alpha'^/``sign_width``) while the encoder has
    not moved (slower than a count per sample). A gap longer than ``max_interval`` restarts."""

    angle_resolution: float = 2.0 * np.pi / 4096    # rotor rad: a 4096-count rotor encoder
    current_noise: float = 0.02 * 0.4               # rotor N m: km * 0.4 A of the paper drives
    jerk_intensities: tuple = (1.0e9, 1.0e11)       # (rad/s^3)^2 s, the slow and the fast model
    p_stay: float = 0.99                            # per sample
    friction_width: float = 0.3                     # rad/s, rotor
    sign_width: float = 0.3                         # rad/s, rotor
    noise_window: float = 0.5                       # s
    scale_min: float = 0.01
    scale_max: float = 10.0
    max_interval: float = 0.05                      # s, a longer gap between samples restarts the filter
    #: with the drive command (ObserverBank ``use_drive_commands``): the electrical model's error,
    #: std of the current per sample (A), and the least current noise the mechanical filter keeps,
    #: as a fraction of the measured current's
    current_model_noise: float = 0.004              # A per sample
    command_noise_floor: float = 0.0

    def __post_init__(self):
        q = tuple(float(v) for v in self.jerk_intensities)
        object.__setattr__(self, "jerk_intensities", q)
        if not (self.angle_resolution > 0 and self.current_noise > 0 and len(q) >= 1 and all(v > 0 for v in q)
                and (0 < self.p_stay <= 1 if len(q) > 1 else True) and self.friction_width > 0
                and self.sign_width > 0 and self.noise_window > 0 and 0 < self.scale_min < self.scale_max
                and self.max_interval > 0 and self.current_model_noise > 0 and 0 <= self.command_noise_floor <= 1):
            raise ValueError(f"bad angle observer parameters {self}")


#: indices of AngleObserver's per-call constants (``_angle_step``'s ``k``, built once per
#: (params, dt)): p_stay, the angle's noise std resolution / sqrt(12), current_noise,
#: friction_width, sign_width, lam = exp(-dt / noise_window), 1 / current_noise, scale_min,
#: scale_max, current_model_noise, command_noise_floor
_K_STAY, _K_SA, _K_SG, _K_WF, _K_WS, _K_LAM, _K_INV_SG, _K_SMIN, _K_SMAX, _K_QEL, _K_FLOOR = range(11)


@njit(cache=True)
def _angle_step(dt, alpha, vel, m1, P1, st, X, C, mu, qd, kc, drv, cmd, cmd_ok, clip, limit, amp, el, cmd0, switch):
    """One sample of the IMM angle filter per joint, compiled. ``X`` (M, 4, n) the models'
    states (alpha, alpha', d, d'), ``C`` (M, 4, 4, n) their covariances, ``mu`` (M, n) the model
    probabilities, all in place. ``st`` rows (in place): 0 alpha^, 1 alpha'^, 2 d^, 3 d'^ (the
    combined state), 4 km I of the previous sample, 5 km I two samples back, 6 P of the previous
    sample, 7 forgetting mean of |second difference of km I|, 8 its weight (bias correction),
    9 samples, 10 noise scale s, 11 estimate D^ (rotor N m), 12 noise level (std of km I per
    sample, rotor N m), 13 estimate noise (std of D^ from the combined covariance, rotor N m),
    14 bandwidth (rad/s, (K_d' / dt)^(1/4) of the combined gain: the pole of a chain with all
    four poles there), 15 probability of the slow model, 16 the current estimate I^ (A, with the
    command), 17 its variance (A^2), 18 1 while I^ is running, 19 the km I the mechanical
    prediction used at the previous sample (rotor N m), 20 the measured angle of the previous
    sample.

    The drive command (``cmd_ok[i]`` > 0: ``cmd[i]`` held over the interval ending at this sample,
    the amplifier's input ``amp`` (AMP_VOLTAGE: u clipped to u_max, V; AMP_CURRENT: I* clipped, A),
    ``el`` (8, n) rows kg, u_max, wc, L, R, kw, km, i_max): the current is predicted by eq. 1's
    electrical equation through the amplifier (``umm_dynamics.drive.amplifier_voltage`` and
    ``armature_current_rate``, the plant's, 10 Heun substeps, |I| <= i_max), at the mean speed of
    the interval from the measured angles, with model noise ``q_el`` (A per sample, std) and
    corrected by the measured current (a scalar Kalman filter, noise std s sigma_I); the mechanical
    filter then takes km I^ as its known input, with a current noise of km sqrt(var I^), at least
    ``c_floor`` times the measured current's. Without a command (``cmd_ok[i]`` = 0) the measured
    current is the input, as without the option; I^ starts again from the measurement at the next
    command. ``clip``: the command is clipped to +-``limit`` here (``amplifier_input``'s clip, NaN
    kept). The command switch inside the interval (real time: a command acts from its arrival):
    the substeps that start before ``switch`` (s after the interval's start) take ``cmd0[i]``,
    the command held before (the answer to the state before the previous one), the others
    ``cmd[i]``; ``switch`` <= 0: ``cmd`` over the whole interval (lockstep). ``kc`` the
    constants (_K_*), ``drv`` rows J, kv, Mfr, ip. Returns whether every D^ is finite."""
    p_stay, sa_nom, sg_nom, w_f, w_s, lam = kc[_K_STAY], kc[_K_SA], kc[_K_SG], kc[_K_WF], kc[_K_WS], kc[_K_LAM]
    inv_sig_nom, s_min, s_max, q_el, c_floor = kc[_K_INV_SG], kc[_K_SMIN], kc[_K_SMAX], kc[_K_QEL], kc[_K_FLOOR]
    J, kv, Mfr, ip = drv[0], drv[1], drv[2], drv[3]
    n = alpha.shape[0]
    M = qd.shape[0]
    A = np.eye(4)
    A[0, 1] = dt
    A[0, 2] = dt * dt / 2.0
    A[0, 3] = dt ** 3 / 6.0
    A[1, 2] = dt
    A[1, 3] = dt * dt / 2.0
    A[2, 3] = dt
    bu = np.array([dt * dt / 2.0, dt, 0.0, 0.0])
    bd = np.array([dt ** 4 / 24.0, dt ** 3 / 6.0, dt * dt / 2.0, dt])
    off = (1.0 - p_stay) / (M - 1) if M > 1 else 0.0
    cbar = np.empty(M)
    lik = np.empty(M)
    kdm = np.empty(M)
    x0 = np.empty((M, 4))
    P0 = np.empty((M, 4, 4))
    Pp = np.empty((4, 4))
    T = np.empty((4, 4))
    xp = np.empty(4)
    K = np.empty(4)
    for i in range(n):
        if st[9, i] >= 2.0:
            d2 = abs(m1[i] - 2.0 * st[4, i] + st[5, i])
            if np.isfinite(d2):
                st[7, i] = lam * st[7, i] + (1.0 - lam) * d2
                st[8, i] = lam * st[8, i] + (1.0 - lam)
        # white noise of std sigma: the second difference has std sqrt(6) sigma, E|.| = sqrt(12 / pi) sigma
        mad = st[7, i] / st[8, i] if st[8, i] > 0.0 else 0.0
        sigma = mad * 0.5116633539732443          # sqrt(pi / 12)
        st[12, i] = sigma
        s = sigma * inv_sig_nom
        s = s_min if not (s > s_min) else (s_max if s > s_max else s)
        st[10, i] = s
        R = (s * sa_nom) ** 2
        sg2 = (s * sg_nom / J[i]) ** 2
        mu1 = m1[i]
        if cmd_ok[i] > 0.0:
            km_i = el[6, i]
            i_meas = m1[i] / km_i
            r_i = (s * sg_nom / km_i) ** 2
            if st[18, i] > 0.0:
                # the electrical equation over the interval, each command held over its part
                kg_i, umax_i, wc_i, L_i, R_i, kw_i, imax_i = el[0, i], el[1, i], el[2, i], el[3, i], el[4, i], \
                    el[5, i], el[7, i]
                # the back-EMF's speed: the mean over the interval from the measured angles (its
                # integral over the interval is what drives the current; the quantisation error
                # does not accumulate, unlike the filter's speed error would)
                om = (alpha[i] - st[20, i]) / dt
                cur = st[16, i]
                u_new = cmd[i]
                u_old = cmd0[i]
                if clip:
                    if u_new < -limit[i]:
                        u_new = -limit[i]
                    elif u_new > limit[i]:
                        u_new = limit[i]
                    if u_old < -limit[i]:
                        u_old = -limit[i]
                    elif u_old > limit[i]:
                        u_old = limit[i]
                h = dt / 10.0
                a_i = 1.0
                for _k in range(10):
                    # the command held over this substep: the one before until the switch
                    u = u_old if _k * h < switch else u_new
                    V, vlim = amplifier_voltage(amp, u, kg_i, umax_i, wc_i, L_i, R_i, kw_i, om, cur)
                    k1 = armature_current_rate(V, kw_i, om, R_i, cur, L_i)
                    c2 = cur + h * k1
                    V2, vlim2 = amplifier_voltage(amp, u, kg_i, umax_i, wc_i, L_i, R_i, kw_i, om, c2)
                    k2 = armature_current_rate(V2, kw_i, om, R_i, c2, L_i)
                    cur = cur + 0.5 * h * (k1 + k2)
                    if cur > imax_i:
                        cur = imax_i
                    elif cur < -imax_i:
                        cur = -imax_i
                    # d I_k / d I_k-1 (for the variance): -R/L at a voltage input or a limited
                    # current loop, -wc in the current loop
                    rate = wc_i if (amp != 0 and not vlim) else R_i / L_i
                    a_i *= 1.0 - h * rate + 0.5 * (h * rate) ** 2
                pp = a_i * a_i * st[17, i] + q_el * q_el
                kk = pp / (pp + r_i)
                st[16, i] = cur + kk * (i_meas - cur)
                st[17, i] = (1.0 - kk) * pp
            else:
                st[16, i] = i_meas
                st[17, i] = r_i
                st[18, i] = 1.0
            mu1 = km_i * st[16, i]
            sgc = km_i * np.sqrt(st[17, i])
            if sgc < c_floor * s * sg_nom:
                sgc = c_floor * s * sg_nom
            sg2 = (sgc / J[i]) ** 2
        else:
            st[18, i] = 0.0
        g0 = (st[19, i] - st[6, i] / ip[i]) / J[i]
        g1 = (mu1 - P1[i] / ip[i]) / J[i]
        # IMM mixing
        for m in range(M):
            c = 0.0
            for k in range(M):
                c += (p_stay if k == m else off) * mu[k, i]
            cbar[m] = c
        for m in range(M):
            for r in range(4):
                acc = 0.0
                for k in range(M):
                    acc += (p_stay if k == m else off) * mu[k, i] / cbar[m] * X[k, r, i]
                x0[m, r] = acc
            for r in range(4):
                for c2 in range(4):
                    acc = 0.0
                    for k in range(M):
                        wk = (p_stay if k == m else off) * mu[k, i] / cbar[m]
                        acc += wk * (C[k, r, c2, i] + (X[k, r, i] - x0[m, r]) * (X[k, c2, i] - x0[m, c2]))
                    P0[m, r, c2] = acc
        for m in range(M):
            # prediction: the known acceleration (km I - P/ip)/J first-order held, the smooth
            # nominal friction at the filter's speed (Heun), d and d' from the state
            om = x0[m, 1]
            d = x0[m, 2]
            r_ = x0[m, 3]
            a0 = g0 - (kv[i] * om + Mfr[i] * np.tanh(om / w_f)) / J[i] + d
            om1 = om + dt * a0
            a1 = g1 - (kv[i] * om1 + Mfr[i] * np.tanh(om1 / w_f)) / J[i] + d + dt * r_
            xp[0] = x0[m, 0] + om * dt + dt * dt / 6.0 * (2.0 * a0 + a1)
            xp[1] = om + 0.5 * dt * (a0 + a1)
            xp[2] = d + dt * r_
            xp[3] = r_
            for r in range(4):
                for c2 in range(4):
                    acc = 0.0
                    for k in range(4):
                        acc += A[r, k] * P0[m, k, c2]
                    T[r, c2] = acc
            for r in range(4):
                for c2 in range(4):
                    acc = 0.0
                    for k in range(4):
                        acc += T[r, k] * A[c2, k]
                    Pp[r, c2] = acc + sg2 * bu[r] * bu[c2] + qd[m] * bd[r] * bd[c2] / dt
            S = Pp[0, 0] + R
            nu = alpha[i] - xp[0]
            for r in range(4):
                K[r] = Pp[r, 0] / S
                X[m, r, i] = xp[r] + K[r] * nu
            for r in range(4):
                for c2 in range(4):
                    C[m, r, c2, i] = Pp[r, c2] - K[r] * Pp[0, c2]
            for r in range(4):
                for c2 in range(r + 1, 4):
                    v = 0.5 * (C[m, r, c2, i] + C[m, c2, r, i])
                    C[m, r, c2, i] = v
                    C[m, c2, r, i] = v
            lik[m] = np.exp(-0.5 * nu * nu / S) / np.sqrt(S)
            kdm[m] = K[3]
        tot = 0.0
        for m in range(M):
            mu[m, i] = cbar[m] * lik[m]
            tot += mu[m, i]
        if not (tot > 0.0 and np.isfinite(tot)):
            tot = 0.0
            for m in range(M):
                mu[m, i] = cbar[m]
                tot += cbar[m]
        kd = 0.0
        for m in range(M):
            mu[m, i] /= tot
            kd += mu[m, i] * kdm[m]
        for r in range(4):
            acc = 0.0
            for m in range(M):
                acc += mu[m, i] * X[m, r, i]
            st[r, i] = acc
        var_d = 0.0
        for m in range(M):
            dx = X[m, 2, i] - st[2, i]
            var_d += mu[m, i] * (C[m, 2, 2, i] + dx * dx)
        if vel[i] > 0.0:
            sg = 1.0
        elif vel[i] < 0.0:
            sg = -1.0
        else:
            sg = np.tanh(st[1, i] / w_s)
        st[11, i] = -J[i] * st[2, i] + Mfr[i] * (np.tanh(st[1, i] / w_f) - sg)
        st[13, i] = J[i] * np.sqrt(max(var_d, 0.0))
        st[14, i] = (max(kd, 0.0) / dt) ** 0.25
        st[15, i] = mu[0, i]
        st[5, i] = st[4, i]
        st[4, i] = m1[i]
        st[19, i] = mu1
        st[20, i] = alpha[i]
        st[6, i] = P1[i]
        st[9, i] += 1.0
    finite = True
    for i in range(n):
        finite = finite and np.isfinite(st[11, i])
    return finite


def _as_f64(x) -> np.ndarray:
    """x as a contiguous, writeable 1-D float64 array for a kernel (x itself when it is one; a
    read-only one is copied: the kernels are compiled for writeable arrays only)."""
    if type(x) is np.ndarray and x.dtype == _F64 and x.ndim == 1:
        f = x.flags
        if f.c_contiguous and f.writeable:
            return x
        if not f.writeable:
            return np.array(x, dtype=float)
    return np.ascontiguousarray(x, dtype=float)


_F64 = np.dtype(np.float64)


class AngleObserver:
    """The diagnosis observer on the angle: n IMM Kalman filters (AngleObserverParams), one per
    drive of ``drives`` (nominal eq. 1 as the process model). ``update(dt, alpha, alpha_dot,
    motor_torque, P)`` with the samples of one step (rotor angle rad, rotor speed rad/s, km I
    rotor-side N m, P output-shaft N m) returns D^ (rotor side, N m). After an update:
    ``estimate`` (D^), ``noise_level`` (the measured std of km I per sample, rotor N m),
    ``noise_scale`` (s), ``estimate_noise`` (the filter's std of D^'s error, rotor N m),
    ``bandwidth`` (rad/s, see _angle_step), ``slow_probability`` (of the slow model). The first
    sample starts the filter at the measured angle and speed, d = 0."""

    _ROWS = 21
    #: initial covariance of every state (the prototype's; the filter converges within ~20 ms)
    P_START = 1e-6

    def __init__(self, drives, params: AngleObserverParams = AngleObserverParams(),
                 command_interface: str = "voltage"):
        self.drives = drives
        self.params = params
        n = drives.n
        self._st = np.zeros((self._ROWS, n))
        self._started = False
        d = drives
        self._drive = tuple(np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), (n,)))
                            for v in (d.J, d.kv, d.Mfr, d.ip))
        # the drive command (update's ``command``): what it means at the amplifier input
        if command_interface not in COMMAND_INTERFACES:
            raise ValueError(f"command_interface must be one of {COMMAND_INTERFACES}, got {command_interface!r}")
        if command_interface != "voltage" and (d.current_bandwidth is None or not np.all(d.current_bandwidth > 0)):
            raise ValueError(f"a {command_interface} command needs every drive's current_bandwidth")
        self.command_interface = command_interface
        self._amp = AMP_VOLTAGE if command_interface == "voltage" else AMP_CURRENT
        self._limit = np.ascontiguousarray(np.broadcast_to(d.command_limit(command_interface), (n,)), dtype=float)
        wc = d.current_bandwidth if d.current_bandwidth is not None else np.zeros(n)
        self._el = np.ascontiguousarray(np.stack([np.broadcast_to(np.asarray(v, dtype=float), (n,))
                                                  for v in (d.kg, d.u_max, wc, d.L, d.R, d.kw, d.km, d.i_max)]))
        self._no_cmd = np.zeros(n)
        self._cmd_ok = np.ones(n)
        self._drv = np.ascontiguousarray(np.stack(self._drive))   # the kernel's drive rows J, kv, Mfr, ip
        self._k_for = (None, None)    # (params, dt) the constants _k were built for
        self._k = np.zeros(11)
        self.estimate_finite = True   # whether D^ of the last update is finite
        self._alloc()

    def _alloc(self) -> None:
        M, n = len(self.params.jerk_intensities), self.drives.n
        self._qd = np.array(self.params.jerk_intensities, dtype=float)
        self._X = np.zeros((M, 4, n))
        self._C = np.zeros((M, 4, 4, n))
        self._mu = np.zeros((M, n))

    estimate = property(lambda self: self._st[11].copy())
    noise_level = property(lambda self: self._st[12].copy())
    noise_scale = property(lambda self: self._st[10].copy())
    estimate_noise = property(lambda self: self._st[13].copy())
    bandwidth = property(lambda self: self._st[14].copy())
    slow_probability = property(lambda self: self._st[15].copy())

    def reset(self) -> None:
        self._st[:] = 0.0
        self._started = False

    def _start(self, alpha, alpha_dot, motor_torque, P) -> None:
        st = self._st
        if self._X.shape[0] != len(self.params.jerk_intensities):
            self._alloc()
        st[:] = 0.0
        st[0] = alpha
        st[1] = alpha_dot
        st[4] = motor_torque
        st[5] = motor_torque
        st[6] = P
        st[9] = 1.0
        st[19] = motor_torque
        st[20] = alpha
        M = self._X.shape[0]
        self._X[:] = 0.0
        self._X[:, 0, :] = alpha
        self._X[:, 1, :] = alpha_dot
        self._C[:] = 0.0
        for r in range(4):
            self._C[:, r, r, :] = self.P_START
        self._mu[:] = 1.0 / M
        st[15] = self._mu[0]
        self._started = True

    current_estimate = property(lambda self: self._st[16].copy())

    def amplifier_input(self, command) -> np.ndarray:
        """A command of ``command_interface`` as the amplifier takes it (the plant's limits:
        clipped to the command limit; current or effort: the set-point I*, A)."""
        c = np.clip(np.asarray(command, dtype=float), -self._limit, self._limit)
        return c if self.command_interface == "voltage" else \
            np.asarray(self.drives.current_from_command(self.command_interface, c), dtype=float)

    def update(self, dt: float, alpha, alpha_dot, motor_torque, P, command=None, command_before=None,
               switch: float = 0.0) -> np.ndarray:
        """``command``: the drive command held over the interval ending at this sample (units of
        ``command_interface``), or None: the measured current is the input (as without it).
        ``command_before`` and ``switch`` (s): in real time ``command`` acts from its arrival,
        ``switch`` s after the interval's start, and ``command_before`` (the answer to the
        state before the previous one) is held until then; None or a switch <= 0: ``command``
        over the whole interval (lockstep)."""
        p = self.params
        if not self._started or not dt > MIN_SAMPLE_INTERVAL or dt > p.max_interval:
            # (re)start here: at the first sample, after a restart, or after a gap the model
            # cannot bridge
            self._start(alpha, alpha_dot, motor_torque, P)
            est = self.estimate
            self.estimate_finite = bool(np.isfinite(est).all())
            return est
        split = command is not None and command_before is not None and switch is not None and switch > 0.0
        if command is None:
            cmd, ok, clip = self._no_cmd, self._no_cmd, False
        elif self.command_interface == "voltage" and np.shape(command) == self._limit.shape:
            cmd, ok, clip = _as_f64(command), self._cmd_ok, True      # amplifier_input's clip, in the kernel
            if split:
                split = np.shape(command_before) == self._limit.shape
                cmd0 = _as_f64(command_before) if split else cmd
        else:
            cmd, ok, clip = np.ascontiguousarray(self.amplifier_input(command)), self._cmd_ok, False
            if split:
                cmd0 = np.ascontiguousarray(self.amplifier_input(command_before))
        if not split:
            cmd0, switch = cmd, 0.0
        self.estimate_finite = _angle_step(
            dt, _as_f64(alpha), _as_f64(alpha_dot), _as_f64(motor_torque), _as_f64(P), self._st, self._X, self._C,
            self._mu, self._qd, self._constants(dt), self._drv, cmd, ok, clip, self._limit, self._amp, self._el,
            cmd0, float(switch))
        return self._st[11].copy()

    def _constants(self, dt: float) -> np.ndarray:
        """_angle_step's per-call constants for the present params and dt (kept while neither changes)."""
        p = self.params
        if self._k_for[0] is p and self._k_for[1] == dt:
            return self._k
        k = np.zeros(11)
        k[_K_STAY], k[_K_SA], k[_K_SG] = p.p_stay, p.angle_resolution / math.sqrt(12.0), p.current_noise
        k[_K_WF], k[_K_WS], k[_K_LAM] = p.friction_width, p.sign_width, math.exp(-dt / p.noise_window)
        k[_K_INV_SG], k[_K_SMIN], k[_K_SMAX] = 1.0 / p.current_noise, p.scale_min, p.scale_max
        k[_K_QEL], k[_K_FLOOR] = p.current_model_noise, p.command_noise_floor
        self._k, self._k_for = k, (p, dt)
        return k


DETECTOR_METHODS = ("cusum", "window")


@dataclass(frozen=True)
class DetectorParams:
    """Detection of a friction defect from D^ (docs/observer.md, "Detection", has the numbers).

    theta, the degree of defect = the relative rise of the drive's friction that best explains
    D^ over an exponential window ``window`` (s): theta = sum(f D^) / sum(f^2), f = kv alpha' +
    Mc(alpha') the nominal friction (least squares with forgetting). ERROR while flagged and
    theta > ``error_factor`` * ``threshold``. Nothing is judged during the first
    ``ignore_before`` s (observer and tracking start-up).

    ``method: cusum`` (default): Page's CUSUM of the log-likelihood ratio "friction +rise" against
    "nominal" on the regression D^ = theta f + n, n ~ N(0, sigma^2) with correlation time Tc:
    per sample s = (rise f / sigma^2)(D^ - rise f / 2) dt / Tc (the dt / Tc counts correlated
    samples as the independent ones they are worth), g = max(0, g + s), WARN when g > h with
    h = ln(arl0 / Tc) (Lorden: mean time between false alarms >= Tc e^h = arl0 under the
    model). The healthy D^ is not stationary: where the torque demand changes fast, the drive's
    electrical lag L/R, which eq. 23 leaves out (eq. 22's L P'/ip term), shows in D^, so
    sigma_k^2 = sigma_0^2 + (``lag_weight`` (L/R) d(P/ip)/dt)^2 (heteroscedastic, from the P
    the observer has anyway). sigma_0 (at least ``sigma_min``; mean of D^2 minus the lag term)
    and Tc (AR(1): -dt / ln rho_1, at least dt) are measured on D^ of the healthy run during
    the ``learn`` s after ``ignore_before``. The same
    test the other way round (nominal against +rise) clears the flag. Samples within
    ``reversal_hold`` s after a speed reversal of the joint are not evidence (the reversal
    transient of the loop correlates with the Coulomb sign of f).

    ``method: window``: WARN when theta > ``threshold`` for ``hold_off`` samples in a row,
    cleared below 0.8 threshold as long (the former detector)."""

    threshold: float = 0.1         # relative friction rise (0.1 = +10 %), window method and ERROR
    window: float = 0.1            # s
    hold_off: int = 20             # samples (20 ms at 1 kHz), window method
    error_factor: float = 3.0
    ignore_before: float = 0.8     # s after the first sample (the start-up transient: not learnt either)
    method: str = "cusum"
    rise: float = 0.2              # the relative friction rise the CUSUM is tuned to (the paper's fault)
    arl0: float = 600.0            # s, mean time between false alarms the threshold is set for
    learn: float = 1.0             # s of healthy run after ignore_before that measure sigma and Tc
    sigma_min: float = 0.001       # rotor N m, floor of sigma (perfect measurements)
    reversal_hold: float = 0.05    # s after a speed reversal not counted as evidence
    lag_weight: float = 3.0        # weight of the electrical-lag term (L/R) d(P/ip)/dt in sigma

    def __post_init__(self):
        if self.method not in DETECTOR_METHODS:
            raise ValueError(f"method must be one of {DETECTOR_METHODS}, got {self.method!r}")
        if not (self.threshold > 0 and self.window > 0 and self.hold_off >= 1 and self.error_factor >= 1
                and self.ignore_before >= 0 and self.rise > 0 and self.arl0 > 0 and self.learn > 0
                and self.sigma_min > 0 and self.reversal_hold >= 0 and self.lag_weight >= 0):
            raise ValueError(f"bad detector parameters {self}")


class FaultDetector:
    """The paper's "fact of emergence of defects": a per-joint flag (CUSUM or window, above)
    and the degree of defect theta. After an update: ``theta``, ``level``, ``statistic`` (g of
    the CUSUM), ``threshold_h`` (h), ``sigma`` (sigma_0, rotor N m) and ``tc`` (s) once learnt
    (NaN before), ``first_detection`` (s, NaN until the first raise)."""

    OK, WARN, ERROR = 0, 1, 2

    def __init__(self, drives, params: DetectorParams = DetectorParams()):
        self.drives = drives
        self.params = params
        n = drives.n
        self.level = np.zeros(n, dtype=int)
        self.first_detection = np.full(n, np.nan)
        self._stats = np.zeros((2, n))       # the kernel's rows: statistic, clear statistic (in place)
        self.statistic = self._stats[0]
        self._clear_stat = self._stats[1]
        self._counts = np.zeros((2, n), dtype=np.int64)   # window: samples in a row above, below
        self.sigma = np.full(n, np.nan)
        self.tc = np.full(n, np.nan)
        self.threshold_h = np.full(n, np.nan)
        self._learnt_rows = np.full((3, n), np.nan)      # the kernel's copy of sigma, tc, threshold_h
        self._sums = np.zeros((4, n))      # sum y^2, sum y_k y_k-1, samples, sum (y^2 - lag^2)+ (learning)
        self._y_prev = None
        # per-sample state of the compiled part (_detector_step): num, den, theta, lag2 = (lag_weight
        # (L/R) d(P/ip)/dt)^2 of the present sample, sign of alpha', time of the last reversal,
        # P of the previous sample and whether there is one
        self._st = np.zeros((8, n))
        self._st[5] = -np.inf
        self._t0 = None
        self._t_prev = None
        d = drives
        self._drive = tuple(np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=float), (n,)))
                            for v in (d.kv, d.Mfr, d.ip, d.L / d.R))
        self._f = np.zeros(n)
        self._ok = np.zeros(n, dtype=np.bool_)
        self._c_for = (None, None)    # (params, dt) the constants _c and drive rows _drv were built for
        self._c = np.zeros(7)
        self._drv = None

    _above = property(lambda self: self._counts[0])
    _below = property(lambda self: self._counts[1])
    theta = property(lambda self: self._st[2].copy())
    _lag2 = property(lambda self: self._st[3])
    _reversal_t = property(lambda self: self._st[5])

    def _constants(self, dt: float) -> np.ndarray:
        """_detector_step's per-call constants for the present params and dt (kept while neither
        changes), and its drive rows (kv, Mfr, ip, lag_weight L/R)."""
        p = self.params
        if self._c_for[0] is p and self._c_for[1] == dt:
            return self._c
        if self._c_for[0] is not p:
            kv, Mfr, ip, L_R = self._drive
            self._drv = np.ascontiguousarray(np.stack([kv, Mfr, ip, p.lag_weight * L_R]))
        c = np.zeros(7)
        c[_D_LAM] = float(np.exp(-dt / p.window))
        c[_D_RISE], c[_D_HOLD], c[_D_THR], c[_D_THR_LOW] = p.rise, p.reversal_hold, p.threshold, 0.8 * p.threshold
        c[_D_HOLD_OFF], c[_D_ERR] = p.hold_off, p.error_factor * p.threshold
        self._c, self._c_for = c, (p, dt)
        return c

    def update(self, t: float, D_hat, alpha_dot, P=None) -> np.ndarray:
        """New per-joint levels (OK / WARN / ERROR) after the sample at time t (s); P (output
        N m, the observer's input) for the lag term of sigma (none without it)."""
        p = self.params
        if self._t0 is None:
            self._t0 = self._t_prev = t
        dt = max(t - self._t_prev, 0.0)
        self._t_prev = t
        y = _as_f64(D_hat)
        use_P = P is not None
        since = t - self._t0
        if since < p.ignore_before or (p.method == "cusum" and since < p.ignore_before + p.learn):
            mode = _DET_PRE
        elif p.method == "window":
            mode = _DET_WINDOW
        else:
            mode = _DET_CUSUM
            if math.isnan(self.threshold_h[0]):
                self._learnt(dt)
        c = self._constants(dt)
        new = self.level.copy()
        _detector_step(mode, t, dt, y, _as_f64(alpha_dot), _as_f64(P) if use_P else self._f, use_P, self._st,
                       self._drv, c, self._learnt_rows, self._stats, self.level, new, self.first_detection,
                       self._counts, self._f, self._ok)
        if mode != _DET_PRE:
            self.level = new
            return new.copy()
        if since < p.ignore_before:
            self._y_prev = None
        else:
            self._learn(y)
        return new

    def _learn(self, y) -> None:
        """The CUSUM's learning window: the sums its sigma and Tc come from (_learnt)."""
        y_ok = np.where(self._ok & np.isfinite(y), y, 0.0)
        self._sums[0] += y_ok * y_ok
        self._sums[3] += np.maximum(y_ok * y_ok - self._lag2, 0.0)
        if self._y_prev is not None:
            self._sums[1] += y_ok * self._y_prev
        self._sums[2] += 1.0
        self._y_prev = y_ok

    def _learnt(self, dt: float) -> None:
        """sigma, Tc and h from the learning window's sums (healthy run)."""
        p = self.params
        n_s = np.maximum(self._sums[2], 1.0)
        var = self._sums[3] / n_s
        self.sigma = np.sqrt(np.maximum(var, p.sigma_min ** 2))
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = np.where(self._sums[0] > 0, self._sums[1] / np.maximum(self._sums[0], 1e-300), 0.0)
        rho = np.clip(rho, 0.0, 0.999)
        step = dt if dt > 0 else 1e-3
        self.tc = np.where(rho > np.exp(-1.0), -step / np.log(np.maximum(rho, 1e-300)), step)
        self.threshold_h = np.log(np.maximum(p.arl0 / self.tc, 1.0 + 1e-9))
        self._learnt_rows = np.ascontiguousarray(np.stack([self.sigma, self.tc, self.threshold_h]))


@dataclass
class ObserverStep:
    """What one state gives (``ObserverBank.step``): the control estimate D^ (rotor side) and
    ip D^ (output shaft, N m); the diagnosis observer's ip D^, the noise std it leaves (output
    N m) and its bandwidth (rad/s); the control observer's residual e (rad/s) and mean K e + v
    (rad/s^2); the detector's theta and levels, and whether the levels changed with this state."""

    stamp: int
    D_hat: np.ndarray
    ip_D_hat: np.ndarray
    ip_D_diagnosis: np.ndarray
    ip_estimate_noise: np.ndarray
    bandwidth: np.ndarray
    residual: np.ndarray
    switching: np.ndarray
    theta: np.ndarray
    levels: np.ndarray
    levels_changed: bool

    @property
    def residual_finite(self) -> bool:
        return all_finite(self.residual) and all_finite(self.switching) and all_finite(self.theta)


class ObserverBank:
    """observer_node's per-state logic without middleware, so the node and the offline replay
    (umm_observer.replay) run the same code: the n control observers of eq. 17 (their D^ goes to
    the controller), the n diagnosis observers (``diagnosis_params``: the detector's input) and
    the fault detector.

    ``step(stamp_ns, alpha_dot, motor_torque, P)``: dt from the previous processed stamp (0 at
    the first: the observers start there), both observers' update, then the detector at
    t = stamp s on the diagnosis estimate. Returns an :class:`ObserverStep`, or None when an
    estimate is not finite (inputs finite but absurd, |alpha'| ~ 1e300): the observers restart
    from the next state and nothing is to be published for this one (``nonfinite`` counts them).
    ``new_run()`` when the states' time base restarts."""

    def __init__(self, drives, observer: ObserverParams = ObserverParams(), diagnosis: ObserverParams | None = None,
                 detector: DetectorParams = DetectorParams(), diagnosis_observer: str = "angle",
                 control_estimate: str = "sliding_mode", angle: AngleObserverParams = AngleObserverParams(),
                 use_drive_commands: bool = False, command_interface: str = "voltage"):
        if diagnosis_observer not in DIAGNOSIS_OBSERVERS:
            raise ValueError(f"diagnosis_observer must be one of {DIAGNOSIS_OBSERVERS}, got {diagnosis_observer!r}")
        if control_estimate not in CONTROL_ESTIMATES or (control_estimate == "diagnosis"
                                                         and diagnosis_observer != "angle"):
            raise ValueError(f"control_estimate must be one of {CONTROL_ESTIMATES} ('diagnosis' with the angle "
                             f"observer), got {control_estimate!r}")
        #: the estimate published for the compensator: the control observer's, or the diagnosis one's
        self.control_from_diagnosis = control_estimate == "diagnosis"
        self.drives = drives
        self.observer = SlidingModeObserver(drives, observer)
        self.on_angle = diagnosis_observer == "angle"
        #: the drive command in the angle filter's model (``step``'s ``command``); ignored otherwise
        self.use_drive_commands = bool(use_drive_commands) and self.on_angle
        self.diagnosis = AngleObserver(drives, angle, command_interface) if self.on_angle else \
            SlidingModeObserver(drives, diagnosis if diagnosis is not None else diagnosis_params(observer))
        self.detector = FaultDetector(drives, detector)
        self.levels = np.zeros(drives.n, dtype=int)
        self.last_stamp = None
        self.nonfinite = 0
        self._alpha = np.zeros(drives.n)     # the angle integrated from the speed, when no angle is given

    def set_params(self, observer: ObserverParams, diagnosis: ObserverParams, detector: DetectorParams,
                   diagnosis_observer: str | None = None, control_estimate: str | None = None, *_fixed) -> None:
        """New gains while running: the observers and the detector keep their state (the kind of
        diagnosis observer and the control estimate's source are fixed at construction)."""
        self.observer.params = observer
        if not self.on_angle:
            self.diagnosis.params = diagnosis
        self.detector.params = detector

    def new_run(self) -> None:
        self.observer.reset()
        self.diagnosis.reset()
        self.detector = FaultDetector(self.drives, self.detector.params)
        self.last_stamp = None
        self.levels = np.zeros(self.drives.n, dtype=int)

    def step(self, stamp: int, alpha_dot, motor_torque, P, alpha=None, command=None, command_before=None,
             switch: float = 0.0) -> ObserverStep | None:
        """``alpha``: the measured rotor angle (rad), the diagnosis observer's measurement; None:
        the speed integrated (alpha_k = alpha_k-1 + alpha'_k dt, which is the encoder's angle
        again when the speed is its difference quotient). ``command``: the drive command held
        since the previous state (the answer to it, :class:`DriveCommands`), used with
        ``use_drive_commands``; None: the measured current alone, as without the option.
        ``command_before``, ``switch`` (s after the previous state): the command held until the
        new one arrived, and when (real time, AngleObserver.update); 0: none (lockstep)."""
        dt = 0.0 if self.last_stamp is None else (stamp - self.last_stamp) * 1e-9
        D_hat = self.observer.update(dt, alpha_dot, motor_torque, P)
        if self.on_angle:
            if alpha is None:
                alpha = self._alpha = (self._alpha + np.asarray(alpha_dot, dtype=float) * dt) if dt > 0 else \
                    np.zeros(self.drives.n)
            D_diag = self.diagnosis.update(dt, alpha, alpha_dot, motor_torque, P,
                                           command if self.use_drive_commands else None, command_before,
                                           min(switch or 0.0, dt))
        else:
            D_diag = self.diagnosis.update(dt, alpha_dot, motor_torque, P)
        if not (self.observer.estimate_finite and self.diagnosis.estimate_finite):
            self.nonfinite += 1
            self.observer.reset()
            self.diagnosis.reset()
            self.last_stamp = None
            return None
        if self.control_from_diagnosis:
            D_hat = D_diag
        levels = self.detector.update(stamp * 1e-9, D_diag, alpha_dot, P)
        self.last_stamp = stamp
        changed = levels.tolist() != self.levels.tolist()
        self.levels = levels
        o, ip = self.observer, self.drives.ip
        return ObserverStep(stamp, D_hat, ip * D_hat, ip * D_diag, ip * self.diagnosis.estimate_noise,
                            self.diagnosis.bandwidth, o.residual, o.switching, self.detector.theta, levels, changed)

    def noise_values(self, j: int) -> dict:
        """The observer's own noise figures of joint j (output-shaft N m, rad/s)."""
        o, ip = self.diagnosis, float(self.drives.ip[j])
        d = self.detector
        return {"noise_level_Nm": ip * float(o.noise_level[j]), "estimate_noise_Nm": ip * float(o.estimate_noise[j]),
                "bandwidth_rad_s": float(o.bandwidth[j]), "cusum": float(d.statistic[j]),
                "cusum_h": float(d.threshold_h[j]), "healthy_sigma_Nm": ip * float(d.sigma[j]),
                "healthy_tc_s": float(d.tc[j])}

    def joint_statuses(self, joint_names) -> list:
        """Per joint (joint, level 0/1/2, text, values) of the detector's state: what
        observer_node reports on /diagnostics as ``observer_node: <joint>``."""
        out = []
        Dout = self.drives.ip * self.diagnosis.estimate
        for j, joint in enumerate(joint_names):
            lvl = int(self.levels[j])
            rise = 100.0 * float(self.detector.theta[j])
            text = ("ok" if lvl == 0 else f"unmodelled torque on {joint}: friction {rise:+.0f} % "
                    f"(ip D^ = {Dout[j]:.3g} N m)")
            out.append((joint, lvl, text, {"ip_D_hat_Nm": float(Dout[j]),
                                           "friction_rise": float(self.detector.theta[j]),
                                           "first_detection_s": float(self.detector.first_detection[j]),
                                           **self.noise_values(j)}))
        return out


class DriveCommands:
    """Which drive command was held over the interval before a state (observer_node and the
    replay: the same pairing). The simulator (and a drive stack) holds the answer to state k-1
    until state k, so state k's command is the one that answers the previous state. A command
    says which state it answers in its label (``umm_common.messages.command_label``, what
    controller_node sends); one without a label answers the newest state received before it
    (the simulator's own convention, docs/topics.md "Lockstep"). ``add`` one per message (values
    None: rejected, counted; ``received``: its receipt time, ns on the clock of the states'
    stamps, kept as the arrival delay = received - the answered state's stamp);
    ``held_before(stamp)``: the command that answers ``stamp`` (the previously processed state),
    None when there is none (counted as missing: the observer then uses the measured current);
    ``held_over(stamp)``: the same with the command held before it (the newest one answering an
    earlier state: what a real-time drive holds until the new one arrives) and the new one's
    arrival delay (s; None without a receipt time, e.g. the replay of a bag). Commands older
    than the last processed state are dropped (counted stale); at most ``keep`` are kept. The
    stamps held are also on a min-heap, so dropping the old ones costs what is dropped, not a
    scan of all that are held (the replay adds a whole run's commands first)."""

    def __init__(self, keep: int | None = 100):
        self.keep = keep
        self._by_stamp = {}      # answered stamp -> (values, arrival delay ns or None)
        self._heap = []          # every stamp in _by_stamp (and some already gone: skipped)
        self.received = 0
        self.rejected = 0
        self.stale = 0
        self.missing = 0
        self.used = 0
        self._done = None        # the stamp whose command was last asked for
        self._before = None      # (stamp, values) of the newest command given or dropped so far

    def reset(self) -> None:
        """A new run: what was held for the old one is gone (the counters stay)."""
        self._by_stamp.clear()
        self._heap.clear()
        self._done = None
        self._before = None

    def add(self, values, answers: int | None, newest_state: int | None, received: int | None = None) -> None:
        self.received += 1
        if values is None:
            self.rejected += 1
            return
        stamp = answers if answers is not None else newest_state
        if stamp is None or (self._done is not None and stamp <= self._done):
            self.stale += 1
            return
        if stamp not in self._by_stamp:
            heapq.heappush(self._heap, stamp)
        self._by_stamp[stamp] = (values, None if received is None else received - stamp)
        if self.keep is not None:
            while len(self._by_stamp) > self.keep:          # the oldest go
                self._gone(heapq.heappop(self._heap))

    def _gone(self, stamp: int) -> None:
        """``stamp``'s command leaves the store (older than the state asked for, or over ``keep``):
        the newest of them is the one held before the next command."""
        entry = self._by_stamp.pop(stamp, None)
        if entry is not None and (self._before is None or stamp > self._before[0]):
            self._before = (stamp, entry[0])

    def has(self, stamp: int | None) -> bool:
        return stamp is None or stamp in self._by_stamp

    def held_before(self, previous: int | None):
        """The command answering the previous processed state ``previous`` (None at a run's first
        state: nothing was held before it, not counted)."""
        return self.held_over(previous)[0]

    def held_over(self, previous: int | None) -> tuple:
        """(command, command before, arrival delay s) over the interval from ``previous`` to the
        next state: the command answering ``previous`` (as ``held_before``, counted the same),
        the one held until it arrived (the newest answering an earlier state; None when none)
        and its arrival delay (received - ``previous``, s; None without a receipt time or a
        command)."""
        if previous is None:
            return None, None, None
        heap = self._heap
        while heap and heap[0] < previous:
            self._gone(heapq.heappop(heap))
        self._done = previous
        before = self._before
        entry = self._by_stamp.pop(previous, None)
        if entry is None:
            self.missing += 1
            return None, None if before is None else before[1], None
        self.used += 1
        self._before = (previous, entry[0])
        return entry[0], None if before is None else before[1], None if entry[1] is None else entry[1] * 1e-9

    def counters(self) -> dict:
        return {"commands_received": self.received, "commands_rejected": self.rejected,
                "commands_stale": self.stale, "commands_missing": self.missing, "commands_used": self.used}


def rehearse(drives, *params, states: int = 300, period: float = 0.01) -> None:
    """A throwaway ObserverBank(drives, *params) through ``states`` synthetic states ``period``
    s apart (a drive turning, 3 s: its detector past its healthy learning), so that the first
    states of a real-time run do not pay for loading the compiled kernels and first calls (up to
    10 ms each, measured): observer_node at configure, scripts/warmup.py. Nothing is kept."""
    bank = ObserverBank(drives, *params)
    n = drives.n
    speed = np.full(n, 20.0)
    torque = drives.kv * speed + drives.coulomb(speed)
    command = np.zeros(n) if bank.use_drive_commands else None
    for k in range(states):
        bank.step(k * int(round(period * 1e9)), speed, torque, np.zeros(n), None, command)
