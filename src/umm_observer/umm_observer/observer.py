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
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from umm_common.timing import MIN_SAMPLE_INTERVAL
from umm_dynamics.drive import coulomb_torque

VARIANTS = ("sign", "boundary_layer")


@njit(cache=True)
def _integrate(a0, a1, f0, f1, x0, N, h, K, g_star, phi, sign_variant):
    """The ``N`` explicit Euler substeps of eq. 17 between two samples (inputs first-order
    held): returns x at the new sample and the sum over the substeps of K e + v. Compiled, the
    same arithmetic in the same order as the NumPy expressions it replaces (bit-identical)."""
    n = x0.shape[0]
    x = x0.copy()
    w_sum = np.zeros(n)
    for j in range(N):
        s = j / N
        c = s + 0.5 / N
        for i in range(n):
            e = (a0[i] + s * (a1[i] - a0[i])) - x[i]
            if sign_variant:
                v = g_star * (1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0))
            else:
                r = e / phi
                v = g_star * (-1.0 if r < -1.0 else (1.0 if r > 1.0 else r))
            w = K * e + v
            x[i] = x[i] + h * ((f0[i] + c * (f1[i] - f0[i])) + w)
            w_sum[i] += w
    return x, w_sum


@njit(cache=True)
def _observer_interval(a0, a1, f0, f1, x0, N, h, K, g_star, phi, sign_variant, w_filtered, k, J):
    """One sample interval of eq. 17 (``_integrate``), then e at the sample, the mean K e + v,
    the first-order filter with gain k and D^ = -J LPF(K e + v): (x, residual, switching,
    w_filtered, estimate). Compiled: the NumPy expressions it replaces, element by element in
    the same order (bit-identical)."""
    x, w_sum = _integrate(a0, a1, f0, f1, x0, N, h, K, g_star, phi, sign_variant)
    n = x.shape[0]
    residual = np.empty(n)
    switching = np.empty(n)
    wf = np.empty(n)
    estimate = np.empty(n)
    for i in range(n):
        residual[i] = a1[i] - x[i]
        switching[i] = w_sum[i] / N
        wf[i] = w_filtered[i] + k * (switching[i] - w_filtered[i])
        estimate[i] = (-J[i]) * wf[i]
    return x, residual, switching, wf, estimate


@njit(cache=True)
def _detector_step(num, den, above, below, level, first_detection, kv, Mfr, alpha_dot, D_hat, lam, t, judge, thr,
                   hold_off, error_factor):
    """One sample of FaultDetector.update after lambda: the nominal friction signature
    f = kv alpha' + Mc(alpha') (eq. 1's, ``coulomb_torque`` of umm_dynamics.drive), the forgetting
    least squares, theta, and (``judge``) the levels with hysteresis and hold-off, in place on
    the state arrays; returns theta. Compiled: the NumPy expressions it replaces, element by
    element in the same order."""
    n = alpha_dot.shape[0]
    theta = np.zeros(n)
    for i in range(n):
        f = kv[i] * alpha_dot[i] + coulomb_torque(Mfr[i], alpha_dot[i], 0.0)
        fd = f * D_hat[i]
        ff = f * f
        if np.isfinite(fd) and np.isfinite(ff):      # an absurd speed (1e300 rad/s) is not evidence
            num[i] = lam * num[i] + fd
            den[i] = lam * den[i] + ff
        theta[i] = num[i] / max(den[i], 1e-300) if den[i] > 0 else 0.0
    if not judge:
        return theta
    for i in range(n):
        above[i] = above[i] + 1 if theta[i] > thr else 0
        below[i] = below[i] + 1 if theta[i] < 0.8 * thr else 0
        raise_ = level[i] == 0 and above[i] >= hold_off
        clear = level[i] > 0 and below[i] >= hold_off
        new = level[i]
        if raise_:
            new = 1
        if clear:
            new = 0
        if new > 0:
            new = 2 if theta[i] > error_factor * thr else 1
        if raise_ and np.isnan(first_detection[i]):
            first_detection[i] = t
        level[i] = new
    return theta


@dataclass(frozen=True)
class ObserverParams:
    """Observer tuning (same on every joint). Paper: K = 10, g* = 7000, no filter constant."""

    K: float = 10.0                # 1/s
    g_star: float = 7000.0         # rad/s^2
    filter_tau: float = 0.001      # s, LPF on the injection
    variant: str = "boundary_layer"
    substeps: int = 10             # internal Euler steps per sample
    boundary: float = 0.0          # rad/s, phi of the boundary layer; 0 = 2 g* h (loop gain 1/2 per substep)

    def __post_init__(self):
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {self.variant!r}")
        if not (self.K >= 0 and self.g_star > 0 and self.filter_tau >= 0 and self.substeps >= 1
                and self.boundary >= 0):
            raise ValueError(f"bad observer parameters {self}")


class SlidingModeObserver:
    """n sliding-mode observers (eq. 17), one per drive of ``drives`` (nominal parameters).

    ``update(dt, alpha_dot, motor_torque, P)`` with the samples of one step (rotor speed
    rad/s, km I rotor-side N m, P output-shaft N m) returns D^ (rotor side, N m).
    After an update: ``residual`` = e at the sample (rad/s), ``switching`` = mean K e + v
    over the interval (rad/s^2, unfiltered), ``estimate`` = D^.
    """

    def __init__(self, drives, params: ObserverParams = ObserverParams()):
        self.drives = drives
        self.params = params
        n = drives.n
        self.x = np.zeros(n)
        self.w_filtered = np.zeros(n)
        self.residual = np.zeros(n)
        self.switching = np.zeros(n)
        self.estimate = np.zeros(n)
        self._prev = None   # (alpha_dot, motor_torque, P) of the previous sample
        self._f_prev = None  # the model acceleration at the previous sample

    def reset(self) -> None:
        self._prev = None
        self._f_prev = None
        self.w_filtered[:] = 0.0
        self.estimate[:] = 0.0

    def model_acceleration(self, alpha_dot, motor_torque, P) -> np.ndarray:
        """The nominal drive's alpha'' with D = 0 (eq. 1, ``Drives.rotor_acceleration``)."""
        return self.drives.rotor_acceleration(motor_torque, alpha_dot, P)

    def update(self, dt: float, alpha_dot, motor_torque, P) -> np.ndarray:
        a1 = np.asarray(alpha_dot, dtype=float)
        m1 = np.asarray(motor_torque, dtype=float)
        P1 = np.asarray(P, dtype=float)
        if self._prev is None or not dt > MIN_SAMPLE_INTERVAL:   # dt = 0 or denormal: restart here
            self._prev = (a1.copy(), m1.copy(), P1.copy())
            self._f_prev = None
            self.x = a1.copy()
            self.residual[:] = 0.0
            self.switching[:] = 0.0
            return self.estimate.copy()
        a0, m0, P0 = self._prev
        N = self.params.substeps
        h = dt / N
        f0 = self._f_prev if self._f_prev is not None else self.model_acceleration(a0, m0, P0)
        f1 = self.model_acceleration(a1, m1, P1)
        self._f_prev = f1          # the next interval's f0: the same inputs, the same drives
        p = self.params
        phi = p.boundary if p.boundary > 0 else 2.0 * p.g_star * h
        tau = self.params.filter_tau
        k = float(1.0 - np.exp(-dt / tau)) if tau > 0 else 1.0
        self.x, self.residual, self.switching, self.w_filtered, self.estimate = _observer_interval(
            a0, a1, f0, f1, self.x, N, h, p.K, p.g_star, phi, p.variant == "sign", self.w_filtered, k,
            self.drives.J)
        # m0, P0 are needed only while f0 is not known (after a restart, which stores copies)
        self._prev = (a1.copy(), None, None)
        return self.estimate        # a new array of the kernel's, every interval


@dataclass(frozen=True)
class DetectorParams:
    """Detection of a friction defect from D^ (docs/observer.md has the numbers).

    theta = the relative rise of the drive's friction that best explains D^ over an
    exponential window ``window`` (s): theta = sum(f D^) / sum(f^2), f = kv alpha' + Mc(alpha')
    the nominal friction (least squares with forgetting). WARN when theta > ``threshold`` for
    ``hold_off`` samples in a row, cleared when below 0.8 threshold as long; ERROR above
    ``error_factor`` * threshold. Nothing is flagged during the first ``ignore_before`` s
    (observer and tracking start-up)."""

    threshold: float = 0.1         # relative friction rise (0.1 = +10 %)
    window: float = 0.1            # s
    hold_off: int = 20             # samples (20 ms at 1 kHz)
    error_factor: float = 3.0
    ignore_before: float = 0.3     # s after the first sample

    def __post_init__(self):
        if not (self.threshold > 0 and self.window > 0 and self.hold_off >= 1 and self.error_factor >= 1
                and self.ignore_before >= 0):
            raise ValueError(f"bad detector parameters {self}")


class FaultDetector:
    """The paper's "fact of emergence of defects": a per-joint flag with hysteresis and hold-off."""

    OK, WARN, ERROR = 0, 1, 2

    def __init__(self, drives, params: DetectorParams = DetectorParams()):
        self.drives = drives
        self.params = params
        n = drives.n
        self.level = np.zeros(n, dtype=int)
        self.theta = np.zeros(n)
        self._num = np.zeros(n)
        self._den = np.zeros(n)
        self._above = np.zeros(n, dtype=int)
        self._below = np.zeros(n, dtype=int)
        self.first_detection = np.full(n, np.nan)
        self._t0 = None
        self._t_prev = None

    def update(self, t: float, D_hat, alpha_dot) -> np.ndarray:
        """New per-joint levels (OK / WARN / ERROR) after the sample at time t (s)."""
        p, d = self.params, self.drives
        if self._t0 is None:
            self._t0 = self._t_prev = t
        dt = max(t - self._t_prev, 0.0)
        self._t_prev = t
        lam = float(np.exp(-dt / p.window))
        a = np.ascontiguousarray(alpha_dot, dtype=float)
        self.theta = _detector_step(self._num, self._den, self._above, self._below, self.level,
                                    self.first_detection, d.kv, d.Mfr, a, np.asarray(D_hat, dtype=float), lam,
                                    float(t),
                                    t - self._t0 >= p.ignore_before, float(p.threshold), int(p.hold_off),
                                    float(p.error_factor))
        return self.level.copy()


def _all_finite(a) -> bool:
    """np.isfinite(a).all(), cheaper for the common case of a few values (a finite sum: every
    value finite; an overflowing sum of finite values falls back to the full check)."""
    return math.isfinite(sum(a.tolist())) or bool(np.isfinite(a).all())


@dataclass(slots=True)
class ObserverStep:
    """What one state gives (``ObserverBank.step``): D^ rotor side and ip D^ output shaft (N m),
    the residual e (rad/s), the mean K e + v (rad/s^2), the detector's theta and levels, and
    whether the levels changed with this state."""

    stamp: int
    D_hat: np.ndarray
    ip_D_hat: np.ndarray
    residual: np.ndarray
    switching: np.ndarray
    theta: np.ndarray
    levels: np.ndarray
    levels_changed: bool

    @property
    def residual_finite(self) -> bool:
        return _all_finite(self.residual) and _all_finite(self.switching) and _all_finite(self.theta)


class ObserverBank:
    """The n observers of eq. 17 and the fault detector, stepped once per drive state: the
    per-state logic of observer_node, without middleware, so the node and the offline replay
    (umm_observer.replay) run the same code.

    ``step(stamp_ns, alpha_dot, motor_torque, P)``: dt from the previous processed stamp (0 at
    the first: the observers start there), the observers' update, then the detector at
    t = stamp s. Returns an :class:`ObserverStep`, or None when the estimate is not finite
    (inputs finite but absurd, |alpha'| ~ 1e300): the observers restart from the next state and
    nothing is to be published for this one (``nonfinite`` counts them). ``new_run()`` when the
    states' time base restarts."""

    def __init__(self, drives, observer: ObserverParams = ObserverParams(),
                 detector: DetectorParams = DetectorParams()):
        self.drives = drives
        self.observer = SlidingModeObserver(drives, observer)
        self.detector = FaultDetector(drives, detector)
        self.levels = np.zeros(drives.n, dtype=int)
        self.last_stamp = None
        self.nonfinite = 0

    def set_params(self, observer: ObserverParams, detector: DetectorParams) -> None:
        """New gains while running: the observers and the detector keep their state."""
        self.observer.params = observer
        self.detector.params = detector

    def new_run(self) -> None:
        self.observer.reset()
        self.detector = FaultDetector(self.drives, self.detector.params)
        self.last_stamp = None
        self.levels = np.zeros(self.drives.n, dtype=int)

    def step(self, stamp: int, alpha_dot, motor_torque, P) -> ObserverStep | None:
        dt = 0.0 if self.last_stamp is None else (stamp - self.last_stamp) * 1e-9
        D_hat = self.observer.update(dt, alpha_dot, motor_torque, P)
        if not _all_finite(D_hat):
            self.nonfinite += 1
            self.observer.reset()
            self.last_stamp = None
            return None
        levels = self.detector.update(stamp * 1e-9, D_hat, alpha_dot)
        self.last_stamp = stamp
        changed = bool((levels != self.levels).any())
        self.levels = levels
        o = self.observer
        return ObserverStep(stamp, D_hat, self.drives.ip * D_hat, o.residual, o.switching, self.detector.theta,
                            levels, changed)

    def joint_statuses(self, joint_names) -> list:
        """Per joint (joint, level 0/1/2, text, values) of the detector's state: what
        observer_node reports on /diagnostics as ``observer_node: <joint>``."""
        out = []
        Dout = self.drives.ip * self.observer.estimate
        for j, joint in enumerate(joint_names):
            lvl = int(self.levels[j])
            rise = 100.0 * float(self.detector.theta[j])
            text = ("ok" if lvl == 0 else f"unmodelled torque on {joint}: friction {rise:+.0f} % "
                    f"(ip D^ = {Dout[j]:.3g} N m)")
            out.append((joint, lvl, text, {"ip_D_hat_Nm": float(Dout[j]),
                                           "friction_rise": float(self.detector.theta[j]),
                                           "first_detection_s": float(self.detector.first_detection[j])}))
        return out
