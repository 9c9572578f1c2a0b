"""One control step of the TACD with the adaptive compensator (paper Fig. 2). No rclpy here.

Modes (the paper's three curves plus one):
  pid              u = PID(q* - q)                                  (black curve)
  acd              u = eq. 23 with the computed P, D^ = 0, + PID    (green)
  acd_observer     u = eq. 23 with P and the observers' D^, + PID   (red)
  acd_observer_ff  the whole drive inverted along the reference (inversion.py: eq. 1 solved for the
                   current on q*, q*', q*'' with P* of the arm, the inductance of eq. 22 through the
                   held command) with the identified defect (identification.py), + the measured
                   eq. 23 minus its reference value (feedback on what the reference does not
                   predict: a' - a*', P - P*, the observers' residual D^ - phi . th), + PID.
                   With ``inversion: false`` (or no arm): eq. 23 (or 22) with P and D^ + PID + u^_ff,
                   u^_ff = eq. 20 on the reference (L J a*(3) + J R a*'' + kw km a*') / (kg km).
The total command is clamped to +-u_max of the drives; the PID's anti-windup sees the total.

Command interfaces (docs/controller.md): ``voltage`` publishes u (V, the paper's); ``current``
and ``effort`` (an amplifier in current mode) publish the current the voltage-commanded drive
would carry under u with L neglected, I* = (kg u - kw alpha') / R (A), or ip km I* (N m):
:meth:`umm_dynamics.drive.Drives.command_from_voltage`, the one conversion.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from umm_common.modes import MODES
from umm_common.timing import MIN_SAMPLE_INTERVAL
from umm_dynamics.drive import COMMAND_INTERFACES, coulomb_torque

from .compensator import AdaptiveCompensator
from .identification import DefectIdentifier, IdentificationParams, _rls_update
from .inversion import ReferenceInversion, _find_row, _held_voltage, _interp
from .pid import PID, _pid_update


@njit(cache=True)
def _inverted_pid(cur, phi, a1, ts, t, t_h, km, R, kw, kg, ip, x, h,
                  phi_f, filt, D_hat, scales, idx, active, theta_n, cov, limits, min_speed, start, lam, cap,
                  residual, updates, theta,
                  kp, ki, kd, i_min, i_max, u_min, u_max, q_ref, q, qd_ref, qd, dt, integral, command, saturated,
                  e) -> bool:
    """The common real-time step of acd_observer_ff in one call (the same arithmetic, in the same
    order, as the calls it stands for; per call they cost ~20 us of NumPy and dispatch at n = 3):
    the inversion's rows at t and t_h = t + h (``ts`` its times), the regressors at t through the
    identification's low-pass (``filt`` < 0: its first sample), the RLS update, theta (written
    into ``theta``), the held voltage plus R (D^ - phi . th) / (kg km), then the PID on e = q* - q
    (written into ``e``) and e' = q*' - q'. False: an input of the PID was not finite (its state
    untouched)."""
    n, k = phi.shape[1], phi.shape[2]
    ka0, ka1, wa = _find_row(ts, t)
    kb0, kb1, wb = _find_row(ts, t_h)
    for i in range(n):
        for c in range(k):
            p = _interp(phi[:, :, c], ka0, ka1, wa, i)
            phi_f[i, c] = p if filt < 0.0 else phi_f[i, c] + filt * (p - phi_f[i, c])
    speed = np.empty(n)
    for i in range(n):
        speed[i] = ip[i] * qd_ref[i]
    _rls_update(phi_f, D_hat, speed, t, scales, idx, active, theta_n, cov, limits, min_speed, start, lam, cap,
                residual, updates)
    for i in range(n):
        for c in range(k):
            j = idx[i, c]
            theta[i, c] = theta_n[j] / scales[j]
    u = _held_voltage(cur, phi, a1, ka0, ka1, wa, kb0, kb1, wb, theta, True, km, R, kw, kg, x, h)
    for i in range(n):
        modelled = _interp(phi[:, :, 0], ka0, ka1, wa, i) * theta[i, 0]
        for c in range(1, k):
            modelled += _interp(phi[:, :, c], ka0, ka1, wa, i) * theta[i, c]
        u[i] = u[i] + R[i] * ((modelled + residual[i]) - modelled) / (kg[i] * km[i])
        e[i] = q_ref[i] - q[i]
    ed = np.empty(n)
    for i in range(n):
        ed[i] = qd_ref[i] - qd[i]
    return _pid_update(kp, ki, kd, i_min, i_max, u_min, u_max, e, ed, u, dt, integral, command, saturated)


@dataclass(frozen=True)
class ControllerParams:
    mode: str = "acd_observer"
    kp: float = 10.0            # V/rad, paper
    ki: float = 0.01            # V/(rad s), paper
    kd: float = 0.4             # V s/rad, paper
    full_compensator: bool = False   # eq. 22 instead of eq. 23, in every compensated mode
    derivative_tau: float = 0.002    # s, filtered derivatives of eq. 22
    estimate_derivative: bool = False  # eq. 22: include L D^' (off: L P'/ip only)
    i_clamp: float = 1.0             # V, |integral term| limit
    inversion: bool = True           # acd_observer_ff: the whole drive inverted along the reference
    inversion_feedback: bool = False  # + measured eq. 23 minus its reference value (false: + R r only)
    coulomb_width: float = 0.0       # rad/s rotor, inversion: Mfr tanh(a*'/width); 0 = sign
    identification: bool = True      # acd_observer_ff: identify the degree of defect online (RLS)
    id_forgetting: float = 0.995     # RLS forgetting factor per sample (memory 0.2 s at 1 kHz)
    id_filter_tau: float = 0.001     # s, the observer's LPF applied to the regressors
    id_min_speed: float = 5.0        # rad/s rotor, no update below (reversals)
    id_bound: float = 1.0            # |scale factor - 1| <= id_bound
    id_start: float = 0.5            # s of reference time before the identification's first update
    id_shared: bool = True           # one hydrodynamic (and payload) factor for the arm, not per joint
    id_payload: bool = True          # also identify a payload at the tool (kg), regressor on the reference
    id_payload_max: float = 5.0      # kg, |payload| <= id_payload_max
    command_interface: str = "voltage"   # what step() returns: V, A or N m (COMMAND_INTERFACES)

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        if self.command_interface not in COMMAND_INTERFACES:
            raise ValueError(f"command_interface must be one of {COMMAND_INTERFACES}, got {self.command_interface!r}")


@njit(cache=True)
def _compensated_pid(compensate, kv, R, ip, Mfr, kg, km, alpha_dot, P, D_hat, kp, ki, kd, i_min, i_max, u_min, u_max,
                     q_ref, q, qd_ref, qd, dt, integral, command, saturated, e) -> bool:
    """pid, acd and acd_observer with eq. 23 in one call (the same arithmetic, in the same order,
    as the calls it stands for): the feed-forward 0 + [kv R a' + R (P/ip + D^ + Mc(a'))] / (kg km)
    (``compensate``, else 0), then the PID on e = q* - q (written into ``e``) and
    e' = q*' - q'. False: an input of the PID was not finite (its state untouched)."""
    n = e.shape[0]
    ff = np.empty(n)
    ed = np.empty(n)
    for i in range(n):
        if compensate:
            a = alpha_dot[i]
            load = P[i] / ip[i] + D_hat[i]
            ff[i] = 0.0 + (kv[i] * R[i] * a + R[i] * (load + coulomb_torque(Mfr[i], a, 0.0))) / (kg[i] * km[i])
        else:
            ff[i] = 0.0
        e[i] = q_ref[i] - q[i]
        ed[i] = qd_ref[i] - qd[i]
    return _pid_update(kp, ki, kd, i_min, i_max, u_min, u_max, e, ed, ff, dt, integral, command, saturated)


@njit(cache=True)
def _predict(q, qd, alpha_dot, ip, a, lead):
    """The state ``lead`` s ahead under the acceleration a (rows q, q', alpha'), the same arithmetic
    as the NumPy q + lead q' + lead^2 a / 2, q' + lead a, alpha' + ip lead a."""
    n = q.shape[0]
    out = np.empty((3, n))
    for i in range(n):
        out[0, i] = q[i] + lead * qd[i] + 0.5 * lead * lead * a[i]
        out[1, i] = qd[i] + lead * a[i]
        out[2, i] = (ip[i] * qd[i] if alpha_dot is None else alpha_dot[i]) + ip[i] * lead * a[i]
    return out


def predicted(lead: float, a, q, qd, alpha_dot, ip):
    """(q, q', alpha') ``lead`` s ahead under the reference acceleration ``a`` (delay compensation
    of the controller node): q + lead q' + lead^2 a / 2, q' + lead a, alpha' + ip lead a; all
    float (n,) arrays (``alpha_dot`` None: ip q'), one compiled call."""
    out = _predict(q, qd, alpha_dot, ip, a, float(lead))
    return out[0], out[1], out[2]


#: the modes of :func:`_compensated_pid`: (eq. 23, with D^)
_PLAIN = {"pid": (False, False), "acd": (True, False), "acd_observer": (True, True)}


class TACDController:
    """PID (TACD) + adaptive compensator for the nominal ``drives``; ``step`` -> the command in
    the units of ``params.command_interface`` (u in V by default)."""

    def __init__(self, drives, params: ControllerParams = ControllerParams(), arm=None):
        self.drives = drives
        self.params = params
        self.arm = arm          # for the inversion along the reference (acd_observer_ff)
        self.inversion = None
        self.identifier = None
        self.theta = None       # identified (n, 2 or 3): inversion.REGRESSORS
        self._h = None
        if params.command_interface != "voltage":
            drives.check_interface(params.command_interface, "TACDController", "command_interface")
        self.pid = PID(drives.n, params.kp, params.ki, params.kd, u_max=drives.u_max,
                       i_max=np.minimum(params.i_clamp, drives.u_max))
        full = params.full_compensator
        self.compensator = AdaptiveCompensator(drives, full=full, derivative_tau=params.derivative_tau,
                                               estimate_derivative=params.estimate_derivative)
        self.last_mode = params.mode
        self._filt_dt = self._filt = None     # the identification's low-pass factor of the last (dt, tau)
        self._zero = np.zeros(drives.n)       # D^ = 0 of the one-call steps (never written)
        self._resolve()

    def _resolve(self) -> None:
        """What depends on the parameters only, once per change: whether acd_observer_ff's common
        step may take the one-call path (_inverted_fast: voltage, identification, feedback R r only)."""
        p = self.params
        self._plain = not p.full_compensator
        self._fast = (p.inversion and p.identification and p.command_interface == "voltage"
                      and not p.inversion_feedback)

    def set_reference(self, reference) -> None:
        """A new joint reference (trajectory.JointReference, the drives' joint order): P* and
        its hydrodynamic part along it, once, for acd_observer_ff's inversion (needs the arm)."""
        p = self.params
        if self.arm is None or not p.inversion or not p.mode.endswith("_ff"):
            return
        self.inversion = ReferenceInversion(self.arm, self.drives, reference, p.coulomb_width,
                                            payload=p.identification and p.id_payload)
        self.identifier = None
        if p.identification:
            self.identifier = DefectIdentifier(self.inversion.scales, IdentificationParams(
                forgetting=p.id_forgetting, filter_tau=p.id_filter_tau, min_speed=p.id_min_speed,
                bound=p.id_bound, start=p.id_start),
                bounds=[p.id_bound, p.id_bound] + ([p.id_payload_max] if p.id_payload else []),
                shared=((1, 2) if p.id_payload else (1,)) if p.id_shared else ())

    def identified(self, joint_names) -> dict:
        """The identified degree of defect for /diagnostics: ``friction_defect.<joint>`` (th_f,
        0 = nominal, the paper's fault 0.2), ``hydrodynamic_scale`` (th_h, arm) and
        ``payload_kg`` (m); {} before the identification has a value."""
        th = self.theta
        if th is None:
            return {}
        out = {f"friction_defect.{j}": round(float(v), 4) for j, v in zip(joint_names, th[:, 0])}
        out["hydrodynamic_scale"] = round(float(np.mean(th[:, 1])), 4)
        if th.shape[1] > 2:
            out["payload_kg"] = round(float(np.mean(th[:, 2])), 4)
        return out

    def set_gains(self, params: ControllerParams) -> None:
        """New PID gains and integral clamp (``ros2 param set``); the integral is kept."""
        self.params = params
        n = self.drives.n
        self.pid.kp, self.pid.ki, self.pid.kd = (np.full(n, float(g)) for g in (params.kp, params.ki, params.kd))
        self.pid.i_max = np.minimum(params.i_clamp, self.drives.u_max) * np.ones(n)
        self.pid.i_min = -self.pid.i_max
        self._resolve()

    def step(self, dt, q, qd, alpha_dot, q_ref, qd_ref, qdd_ref=None, qddd_ref=None, P=None, D_hat=None,
             mode=None, t_ref=None) -> np.ndarray:
        """Command for one state. ``mode`` (default: the configured one) may be a degraded
        mode from :func:`degraded_mode`; inputs it does not need may be None. ``t_ref``: the
        reference time of the state (the inversion samples the reference itself)."""
        d = self.drives
        mode = self.params.mode if mode is None else mode
        self.last_mode = mode
        if (self._fast and mode == "acd_observer_ff" and t_ref is not None and D_hat is not None
                and dt >= MIN_SAMPLE_INTERVAL and self.identifier is not None):
            u = self._inverted_fast(dt, q, qd, q_ref, qd_ref, D_hat, t_ref)
            if u is not None:
                return u
        kind = _PLAIN.get(mode)
        if kind is not None and self._plain and dt >= MIN_SAMPLE_INTERVAL and (P is not None or not kind[0]):
            u = self._plain_step(dt, kind, q, qd, alpha_dot, q_ref, qd_ref, P, D_hat)
            if u is not None:
                interface = self.params.command_interface
                return u if interface == "voltage" else d.command_from_voltage(interface, u, alpha_dot)
        n = d.n
        ff = np.zeros(n)
        if mode.endswith("_ff") and self.inversion is not None and t_ref is not None:
            ff = self._inverted(dt, mode, alpha_dot, qd_ref, t_ref, P, D_hat)
        else:
            if mode.startswith("acd"):
                Dh = np.zeros(n) if (D_hat is None or "observer" not in mode) else D_hat
                ff = ff + self.compensator.voltage(alpha_dot, P, Dh, dt)
            if mode.endswith("_ff"):
                a1 = d.ip * np.asarray(qd_ref, float)
                a2 = d.ip * (np.zeros(n) if qdd_ref is None else np.asarray(qdd_ref, float))
                a3 = d.ip * (np.zeros(n) if qddd_ref is None else np.asarray(qddd_ref, float))
                ff = ff + d.nominal_voltage(a1, a2, a3)
        e = np.asarray(q_ref, float) - np.asarray(q, float)
        ed = np.asarray(qd_ref, float) - np.asarray(qd, float)
        u = self.pid.compute(e, dt, ed, feedforward=ff)
        interface = self.params.command_interface
        return u if interface == "voltage" else d.command_from_voltage(interface, u, alpha_dot)

    def _plain_step(self, dt, kind, q, qd, alpha_dot, q_ref, qd_ref, P, D_hat):
        """pid, acd, acd_observer with eq. 23 and the PID in one compiled call (:func:`_compensated_pid`);
        None: inputs it does not take (the general path)."""
        d, pid, n = self.drives, self.pid, self.drives.n
        compensate, observer = kind
        q, qd = np.asarray(q, dtype=float), np.asarray(qd, dtype=float)
        q_ref, qd_ref = np.asarray(q_ref, dtype=float), np.asarray(qd_ref, dtype=float)
        a = load = D = q        # placeholders, not read without ``compensate``
        if compensate:
            a, load = np.asarray(alpha_dot, dtype=float), np.asarray(P, dtype=float)
            D = np.asarray(D_hat, dtype=float) if (observer and D_hat is not None) else self._zero
        if not (q.shape == qd.shape == q_ref.shape == qd_ref.shape == a.shape == load.shape == D.shape == (n,)):
            return None
        e = np.empty(n)
        if not _compensated_pid(compensate, d.kv, d.R, d.ip, d.Mfr, d.kg, d.km, a, load, D, pid.kp, pid.ki, pid.kd,
                                pid.i_min, pid.i_max, pid.u_min, pid.u_max, q_ref, q, qd_ref, qd, float(dt),
                                pid.integral, pid.command, pid.saturated, e):
            return np.full(n, np.nan)
        pid.prev_error = e
        return pid.command.copy()

    def _inverted_fast(self, dt, q, qd, q_ref, qd_ref, D_hat, t_ref):
        """:meth:`_inverted` and the PID of the common case (voltage, identification, D^ in, dt > 0)
        in one compiled call (:func:`_inverted_pid`); None: inputs it does not take (the general path)."""
        d, inv, ident, pid = self.drives, self.inversion, self.identifier, self.pid
        n = d.n
        q, qd, D_hat = np.asarray(q, dtype=float), np.asarray(qd, dtype=float), np.asarray(D_hat, dtype=float)
        q_ref, qd_ref = np.asarray(q_ref, dtype=float), np.asarray(qd_ref, dtype=float)
        if not (q.shape == qd.shape == q_ref.shape == qd_ref.shape == D_hat.shape == (n,)):
            return None
        t = float(t_ref)
        if t != t:                      # NaN: the general path (it raises), nothing touched here
            return None
        self._h = h = dt
        tau = ident.params.filter_tau
        if ident.phi_f is None or tau == 0.0:
            ident.phi_f = np.empty((ident.n, ident.k))
            filt = -1.0
        else:
            if (dt, tau) != self._filt_dt:
                self._filt_dt, self._filt = (dt, tau), float(1.0 - np.exp(-dt / tau))
            filt = self._filt
        p = ident.params
        ident.residual = residual = np.empty(ident.n)
        self.theta = theta = np.empty((ident.n, ident.k))
        e = np.empty(n)
        if not _inverted_pid(inv._current, inv._phi, inv._a1, inv.t, t, float(t_ref + h), d.km, d.R, d.kw, d.kg,
                             d.ip, inv._x, float(h), ident.phi_f, filt, D_hat, ident.scales, ident.idx,
                             ident.active, ident.theta_n, ident.P, ident.limits, float(p.min_speed), float(p.start),
                             float(p.forgetting), float(p.p_max * ident.m / ident.k), residual, ident.updates, theta,
                             pid.kp, pid.ki, pid.kd, pid.i_min, pid.i_max, pid.u_min, pid.u_max, q_ref, q, qd_ref, qd,
                             float(dt), pid.integral, pid.command, pid.saturated, e):
            return np.full(n, np.nan)
        pid.prev_error = e
        return pid.command.copy()

    def _inverted(self, dt, mode, alpha_dot, qd_ref, t_ref, P, D_hat) -> np.ndarray:
        """acd_observer_ff (and its degraded acd_ff, pid_ff) with the inversion: module docstring."""
        d, inv, p = self.drives, self.inversion, self.params
        if dt > 0:
            self._h = dt
        h = self._h if self._h is not None else 1e-3
        phi = inv.regressors(t_ref)
        have_D = D_hat is not None and "observer" in mode
        if self.identifier is not None:
            if have_D and dt > 0:         # dt = 0: the same sample again, nothing new to learn
                self.identifier.update(dt, phi, D_hat, d.ip * np.asarray(qd_ref, float), t_ref)
            self.theta = self.identifier.theta
            modelled = self.identifier.model(phi)
            D_comp = modelled + (self.identifier.residual if have_D else 0.0)
        else:
            modelled = np.zeros(d.n)
            D_comp = np.asarray(D_hat, float) if have_D else modelled
        if p.command_interface == "voltage":
            u = inv.voltage(t_ref, h, self.theta)
        else:   # current mode: the set-point through the amplifier's loop, as the u that step() converts to it
            i_cmd = inv.current_command(t_ref, h, d.current_bandwidth, self.theta)
            u = (d.R * i_cmd + d.kw * np.asarray(alpha_dot, float)) / d.kg
        if mode.startswith("acd") and P is not None and p.inversion_feedback:
            u = u + self.compensator.voltage(alpha_dot, P, D_comp, dt) - inv.static_voltage(t_ref, self.theta)
        elif have_D:
            u = u + d.R * (D_comp - modelled) / (d.kg * d.km)
        return u


def warm_up(drives) -> None:
    """Call every compiled kernel of a control step once (the PID's, the compensator's, the
    inversion's, the identification's) on throwaway objects, so that the first states of a
    real-time run do not pay for loading them (ms each, measured); nothing here is kept."""
    from umm_dynamics import trajectory

    from . import identification, inversion
    n = drives.n
    z = np.zeros(n)
    for params in (ControllerParams(mode="pid"), ControllerParams(mode="acd_observer"),
                   ControllerParams(mode="acd_observer", full_compensator=True)):    # the one-call step, the general
        TACDController(drives, params).step(1e-3, z, z, z, z, z, z, z, z, z)
    identification.warm_up(n)
    ident, pid = identification.DefectIdentifier(np.ones((n, 3)), shared=(1, 2)), PID(n)
    rows, phi = np.zeros((2, n)), np.zeros((2, n, 3))
    _inverted_pid(rows, phi, rows, np.array([0.0, 1.0]), 0.5, 0.501, drives.km, drives.R, drives.kw, drives.kg,
                  drives.ip, drives.R / drives.L, 1e-3, np.zeros((n, 3)), 0.5, z, ident.scales, ident.idx, ident.active,
                  ident.theta_n, ident.P, ident.limits, 5.0, 0.5, 0.995, 1e3, np.empty(n), ident.updates,
                  np.empty((n, 3)), pid.kp, pid.ki, pid.kd, pid.i_min, pid.i_max, pid.u_min, pid.u_max, z, z, z, z,
                  1e-3, pid.integral, pid.command, pid.saturated, np.empty(n))    # TACDController._inverted_fast
    inversion.warm_up(drives)
    trajectory.warm_up(n)
    predicted(1e-4, z, z, z, z, drives.ip)
    predicted(1e-4, z, z, z, None, drives.ip)
