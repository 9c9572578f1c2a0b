"""The plant: n DC drives (NOTES.md section 1, paper eq. 1) driving the arm in water through
rigid gearboxes, integrated with a fixed internal step. No rclpy here.

State per joint: output-shaft angle q, speed q', armature current I (rotor alpha = ip q).
Coupled equations (NOTES.md section 1)::

    (J ip^2 + M_h(q)) q'' = ip (km I - kv ip q' - Mc(ip q')) - b_h(q, q')
    L I'                  = V - kw ip q' - R I,      V = kg u  (armature voltage)

M_h and b_h are the plant arm's mass matrix (added mass and inertia inside) and bias torques
(velocity terms, drag, gravity and buoyancy) from the compiled kernel
:mod:`umm_dynamics.hydrodynamics`; Mc and I' are the shared eq. 1 helpers of
:mod:`umm_dynamics.drive`. One compiled call (:func:`advance`) does all internal steps of a
control period.

Method: classic fourth-order Runge-Kutta on (q, q', I) plus four energy integrals; b_h and
the drive terms at every stage, M_h once per internal step at the predicted midpoint
q + h/2 q' (M_h changes on the arm's time scale; freezing it at the midpoint keeps the method
second order in that term, measured indistinguishable from M_h per stage: docs/sim.md).
Coulomb friction: Mfr tanh(alpha'/w) with the documented width
w (rad/s, rotor side; docs/sim.md). Limits per joint: |u| <= u_max (the command is clipped,
counted as voltage saturation), |I| <= i_max (a current-limiting amplifier: at the limit the
armature voltage folds back to the value that holds I' = 0, and a step that crosses the limit
is projected back onto it; counted as current saturation).

Every kernel here is total over finite states: nothing divides by a velocity (the drag of
:mod:`umm_dynamics.hydrodynamics` rescales tiny and huge velocities exactly, so an arm that
coasts to rest, q' -> 1e-300, steps on), and a state that overflows (possible only far outside
the explicit RK4's stability region, e.g. |q'| ~ 1e6 rad/s at h = 1e-4 s) turns into nan
instead of raising; :class:`umm_sim.simulation.Simulation` reports a non-finite state.
Note for kernel edits: numba's on-disk cache of :func:`rates` and :func:`advance` embeds the
compiled hydrodynamics and drive kernels but is invalidated only when this file changes.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from umm_dynamics import hydrodynamics as hd
# the amplifier (voltage input or current loop) is part of the one drive model, shared with the
# diagnosis observer's current prediction (umm_observer)
from umm_dynamics.drive import (AMP_CURRENT, AMP_VOLTAGE, PARAMETERS, Drives, amplifier_voltage,  # noqa: F401
                                armature_current_rate, coulomb_torque, rotor_drive_torque)

#: Default width of the smoothed Coulomb friction, rad/s at the rotor (0.001 rad/s at the
#: output of the paper's ip = 100); docs/sim.md gives the reasons and the numbers.
COULOMB_WIDTH = 0.1
#: Default internal step, s.
INTERNAL_STEP = 1e-4

# columns of the packed drive-parameter array (the order of umm_dynamics.drive.PARAMETERS)
_COL = {k: i for i, k in enumerate(PARAMETERS)}
P_J, P_R, P_L, P_KG, P_IP, P_KW, P_KM, P_KV, P_MFR, P_UMAX, P_IMAX = (
    _COL[k] for k in ("J", "R", "L", "kg", "ip", "kw", "km", "kv", "Mfr", "u_max", "i_max"))
P_WC = len(PARAMETERS)          # the current loop's bandwidth (0: not given), appended
#: energy integrals appended to the state: electrical input, copper loss, friction loss, drag
E_IN, E_COPPER, E_FRICTION, E_DRAG = range(4)
N_ENERGY = 4


def pack_drives(drives: Drives) -> np.ndarray:
    """(n, 12) array of the drive parameters, columns in PARAMETERS order, then the current
    loop's bandwidth (0 when the drives file gives none), for the kernel."""
    wc = drives.current_bandwidth if drives.current_bandwidth is not None else np.zeros(drives.n)
    return np.ascontiguousarray(np.stack([getattr(drives, k) for k in PARAMETERS] + [wc], axis=1), dtype=float)


@njit(cache=True)
def rates(K, w_all, w_drag, energy, dp, width, amp, u, y, dy, limited, vlimited, Mh):
    """dy/dt of the state y = [q, q', I, energies] under the held command u (the amplifier
    input ``amp``: voltage already clipped to u_max, or a current set-point already clipped
    to i_max; :func:`amplifier_voltage`), with the arm mass matrix ``Mh`` = M_h(q) (evaluated
    by the caller, see :func:`advance`). Sets ``limited[i]`` when drive i runs at its current
    limit, ``vlimited[i]`` when its current loop asks for more than the armature voltage limit."""
    n = dp.shape[0]
    q = y[0:n]
    qd = y[n:2 * n]
    M = Mh.copy()
    f = -hd.bias(K, q, qd, w_all)
    p_in = 0.0
    p_cu = 0.0
    p_fr = 0.0
    for i in range(n):
        J, R, L = dp[i, P_J], dp[i, P_R], dp[i, P_L]
        ip, kw, km = dp[i, P_IP], dp[i, P_KW], dp[i, P_KM]
        kv, imax = dp[i, P_KV], dp[i, P_IMAX]
        cur = y[2 * n + i]
        a = ip * qd[i]
        mc = coulomb_torque(dp[i, P_MFR], a, width)
        M[i, i] += J * ip * ip
        f[i] += ip * rotor_drive_torque(km, cur, kv, a, mc)
        V, vlim = amplifier_voltage(amp, u[i], dp[i, P_KG], dp[i, P_UMAX], dp[i, P_WC], L, R, kw, a, cur)
        if vlim:
            vlimited[i] = True
        dI = armature_current_rate(V, kw, a, R, cur, L)
        if (cur >= imax and dI > 0.0) or (cur <= -imax and dI < 0.0):
            V = kw * a + R * cur
            dI = 0.0
            limited[i] = True
        dy[2 * n + i] = dI
        if energy:
            p_in += V * cur
            p_cu += R * cur * cur
            p_fr += (kv * a + mc) * a
    qdd = hd.solve_spd(M, f)   # M = J ip^2 + M_h is symmetric positive definite
    for i in range(n):
        dy[i] = qd[i]
        dy[n + i] = qdd[i]
    p_drag = 0.0
    if energy:
        td = hd.bias(K, q, qd, w_drag)
        for i in range(n):
            p_drag += qd[i] * td[i]
    dy[3 * n + E_IN] = p_in
    dy[3 * n + E_COPPER] = p_cu
    dy[3 * n + E_FRICTION] = p_fr
    dy[3 * n + E_DRAG] = p_drag


@njit(cache=True)
def advance(K, w_all, w_drag, energy, dp, width, amp, u, y, h, nsteps, limited, vlimited):
    """RK4 over ``nsteps`` internal steps of ``h`` with ``u`` held (M_h at the step's predicted
    midpoint); y is updated in place."""
    m = y.shape[0]
    k1 = np.empty(m)
    k2 = np.empty(m)
    k3 = np.empty(m)
    k4 = np.empty(m)
    ys = np.empty(m)
    n = dp.shape[0]
    qm = np.empty(n)
    for _ in range(nsteps):
        for j in range(n):
            qm[j] = y[j] + 0.5 * h * y[n + j]
        M = hd.mass_matrix(K, qm, w_all)
        rates(K, w_all, w_drag, energy, dp, width, amp, u, y, k1, limited, vlimited, M)
        for j in range(m):
            ys[j] = y[j] + 0.5 * h * k1[j]
        rates(K, w_all, w_drag, energy, dp, width, amp, u, ys, k2, limited, vlimited, M)
        for j in range(m):
            ys[j] = y[j] + 0.5 * h * k2[j]
        rates(K, w_all, w_drag, energy, dp, width, amp, u, ys, k3, limited, vlimited, M)
        for j in range(m):
            ys[j] = y[j] + h * k3[j]
        rates(K, w_all, w_drag, energy, dp, width, amp, u, ys, k4, limited, vlimited, M)
        for j in range(m):
            y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        # current limit: a step that crossed i_max is projected back onto it; the amplifier
        # absorbs the magnetic energy 0.5 L (I^2 - i_max^2) (booked as negative input)
        for i in range(n):
            imax = dp[i, P_IMAX]
            cur = y[2 * n + i]
            if abs(cur) > imax:
                lim = imax if cur > 0.0 else -imax
                y[3 * n + E_IN] += 0.5 * dp[i, P_L] * (lim * lim - cur * cur)
                y[2 * n + i] = lim
                limited[i] = True


@njit(cache=True)
def advance_voltage(K, w_all, w_drag, energy, dp, width, u, y, h, nsteps, u_applied, v_sat, limited):
    """:func:`advance` of the voltage interface with the command's limit in the same call:
    u_applied = clip(u, -u_max, u_max), v_sat = |u| > u_max (NaN passes as NaN, unsaturated);
    returns (max |u_applied|, whether y is still finite): what a control period's step books."""
    n = dp.shape[0]
    peak = 0.0
    for i in range(n):
        um = dp[i, P_UMAX]
        x = u[i]
        v_sat[i] = abs(x) > um
        if x > um:
            x = um
        elif x < -um:
            x = -um
        u_applied[i] = x
        if abs(x) > peak:
            peak = abs(x)
    vlimited = np.zeros(n, dtype=np.bool_)
    advance(K, w_all, w_drag, energy, dp, width, AMP_VOLTAGE, u_applied, y, h, nsteps, limited, vlimited)
    finite = True
    for j in range(y.shape[0]):
        if not np.isfinite(y[j]):
            finite = False
    return peak, finite


@njit(cache=True)
def acceleration_and_load(K, w_all, w_drag, dp, width, y, n):
    """(q'', P) of the state y: the arm's acceleration (rates with M_h(q); :meth:`Plant.acceleration`)
    and its inverse dynamics there (hd.rnea, as ``arm.inverse_dynamics``), in one call: the
    same kernels on the same inputs as the two Python calls it replaces (the ground truth of
    every state)."""
    q = y[0:n].copy()
    qd = y[n:2 * n].copy()
    dy = np.empty_like(y)
    rates(K, w_all, w_drag, False, dp, width, AMP_VOLTAGE, np.zeros(n), y, dy, np.zeros(n, dtype=np.bool_),
          np.zeros(n, dtype=np.bool_), hd.mass_matrix(K, q, w_all))
    qdd = dy[n:2 * n].copy()
    return qdd, hd.rnea(K, q, qd, qdd, w_all)


@njit(cache=True)
def truth_into(K, w_all, w_drag, dp, width, y, n, tool_joint, tool_point, out):
    """The plant's part of a ground-truth vector in one call (:meth:`Plant.truth_into`):
    out[0:3] the tool point (hd.point_position, as ``arm.tool_position``), then per joint the
    rotor-side viscous kv alpha', Coulomb Mc(alpha') and arm load P/ip (:meth:`Plant.loads`)."""
    _qdd, P = acceleration_and_load(K, w_all, w_drag, dp, width, y, n)
    tool = hd.point_position(K, y[0:n].copy(), tool_joint, tool_point)
    out[0], out[1], out[2] = tool[0], tool[1], tool[2]
    for j in range(n):
        ip = dp[j, P_IP]
        alpha_dot = ip * y[n + j]
        out[3 + j] = dp[j, P_KV] * alpha_dot
        out[3 + n + j] = coulomb_torque(dp[j, P_MFR], alpha_dot, width)
        out[3 + 2 * n + j] = P[j] / ip


@njit(cache=True)
def potential_energy(K, q, w_all):
    """Gravity minus buoyancy potential (J): sum m g.z_cm - rho V g.z_cb over the links."""
    grav, env = K[7], K[9]
    g = env[0:3]
    U = 0.0
    for i in range(q.shape[0]):
        pc = hd.point_position(K, q, i, grav[i, 1:4].copy())
        pb = hd.point_position(K, q, i, grav[i, 5:8].copy())
        U -= w_all[hd.W_GRAVITY] * grav[i, 0] * (g[0] * pc[0] + g[1] * pc[1] + g[2] * pc[2])
        U += w_all[hd.W_BUOYANCY] * grav[i, 4] * (g[0] * pb[0] + g[1] * pb[1] + g[2] * pb[2])
    return U


class Plant:
    """The true drives plus the true arm (NOTES.md section 1), advanced one control period
    per :meth:`advance` call.

    ``arm``: the plant's arm (already scaled / with payload / current, see
    :func:`umm_sim.simulation.plant_arm`); ``drives``: the drive parameters in force (the
    plant's copy, changed by events through :meth:`set_drives`).
    ``energy=True`` also integrates the energy bookkeeping (one more kernel call per stage).
    ``integration_step`` (real time): a held command's span of m internal steps is integrated
    with ceil(m h / integration_step) equal RK4 steps instead of m (the command grid stays h);
    None: one RK4 step per internal step, the lockstep experiment's.
    """

    def __init__(self, arm, drives: Drives, *, internal_step: float = INTERNAL_STEP,
                 coulomb_width: float = COULOMB_WIDTH, energy: bool = False, command_interface: str = "voltage",
                 integration_step: float | None = None):
        if list(drives.joint_names) != list(arm.joint_names):
            raise ValueError(f"drives {list(drives.joint_names)} do not match the arm's joints {arm.joint_names}")
        if not internal_step > 0.0:
            raise ValueError(f"internal_step must be > 0, got {internal_step}")
        if not coulomb_width >= 0.0:
            raise ValueError(f"coulomb_width must be >= 0, got {coulomb_width}")
        if integration_step is not None and not integration_step > 0.0:
            raise ValueError(f"integration_step must be > 0, got {integration_step}")
        self.integration_step = None if integration_step is None else float(integration_step)
        self.arm = arm
        self.n = arm.n
        self.h = float(internal_step)
        self.width = float(coulomb_width)
        self.energy = bool(energy)
        drives.check_interface(command_interface, "Plant", "command_interface")
        self.command_interface = command_interface
        self._amp = AMP_VOLTAGE if command_interface == "voltage" else AMP_CURRENT
        self._w_drag = np.zeros(hd.N_WEIGHTS)
        self._w_drag[hd.W_DRAG] = arm.weights[hd.W_DRAG]
        self._w_drag[hd.W_ROLL] = arm.weights[hd.W_ROLL]
        self.y = np.zeros(3 * self.n + N_ENERGY)
        self.set_drives(drives)

    # ------------------------------------------------------------------ state
    @property
    def q(self) -> np.ndarray:
        return self.y[0:self.n].copy()

    @property
    def qd(self) -> np.ndarray:
        return self.y[self.n:2 * self.n].copy()

    @property
    def current(self) -> np.ndarray:
        return self.y[2 * self.n:3 * self.n].copy()

    @property
    def energies(self) -> dict:
        """Integrals since the last :meth:`set_state` (J): electrical input sum V I, copper
        loss sum R I^2, friction loss sum (kv alpha' + Mc) alpha', drag dissipation q'.tau_drag."""
        e = self.y[3 * self.n:]
        return {"input": float(e[E_IN]), "copper": float(e[E_COPPER]),
                "friction": float(e[E_FRICTION]), "drag": float(e[E_DRAG])}

    def set_state(self, q, qd, current) -> None:
        self.y[:] = 0.0
        self.y[0:self.n] = np.asarray(q, dtype=float)
        self.y[self.n:2 * self.n] = np.asarray(qd, dtype=float)
        self.y[2 * self.n:3 * self.n] = np.asarray(current, dtype=float)

    def holding_current(self, q) -> np.ndarray:
        """The armature current that holds the arm at rest at q: ip km I = b_h(q, 0)
        (zero for a neutrally buoyant arm such as the paper's)."""
        d = self.drives
        return self.arm.bias_torques(q, np.zeros(self.n)) / (d.ip * d.km)

    def set_rest(self, q) -> None:
        """At rest at q with the holding current."""
        self.set_state(q, np.zeros(self.n), self.holding_current(q))

    def set_drives(self, drives: Drives) -> None:
        """Drive parameters in force from now on (events change kv, Mfr, ...)."""
        self.drives = drives
        self._dp = pack_drives(drives)

    # ------------------------------------------------------------------ stepping
    def advance(self, u, duration: float):
        """Advance by ``duration`` (a whole number of internal steps) with command u held, in
        the units of the command interface (V, A or N m at the output shaft).
        Returns (u_applied, voltage_saturated, current_saturated), arrays per joint: the command
        after its limit (u_max, i_max, ip km i_max), and where a limit bound (the command's, or
        in current mode the armature voltage the current loop asked for)."""
        nsteps = int(round(duration / self.h))
        if nsteps < 1 or abs(nsteps * self.h - duration) > 1e-9 * max(duration, 1.0):
            raise ValueError(f"duration {duration} s is not a whole number of internal steps of {self.h} s")
        return self.advance_steps(u, nsteps)[:3]

    def advance_steps(self, u, nsteps: int):
        """:meth:`advance` over ``nsteps`` internal steps; returns (u_applied, voltage_saturated,
        current_saturated, max |u_applied|, whether the state is still finite). With
        ``integration_step`` the span is integrated with ceil(nsteps h / integration_step) equal
        RK4 steps."""
        h = self.h
        if self.integration_step is not None and self.integration_step != self.h:
            duration = nsteps * self.h
            nsteps = max(1, math.ceil(duration / self.integration_step - 1e-9))
            h = duration / nsteps
        limited = np.zeros(self.n, dtype=np.bool_)
        if self._amp == AMP_VOLTAGE:      # the paper's interface: one compiled call
            u = np.asarray(u, dtype=float)
            if u.shape != (self.n,):
                u = np.broadcast_to(u, (self.n,))     # a scalar for every joint, as np.clip did
            u_applied = np.empty(self.n)
            v_sat = np.zeros(self.n, dtype=np.bool_)
            peak, finite = advance_voltage(self.arm.K, self.arm.weights, self._w_drag, self.energy, self._dp,
                                           self.width, np.ascontiguousarray(u, dtype=float), self.y, h, nsteps,
                                           u_applied, v_sat, limited)
            return u_applied, v_sat, limited, peak, finite
        u = np.asarray(u, dtype=float)
        d = self.drives
        u_max = d.command_limit(self.command_interface)
        u_applied = np.clip(u, -u_max, u_max)
        v_sat = np.abs(u) > u_max
        setpoint = d.current_from_command(self.command_interface, u_applied)
        vlimited = np.zeros(self.n, dtype=np.bool_)
        advance(self.arm.K, self.arm.weights, self._w_drag, self.energy, self._dp, self.width, self._amp,
                np.ascontiguousarray(setpoint), self.y, h, nsteps, limited, vlimited)
        return (u_applied, v_sat | vlimited, limited, float(np.max(np.abs(u_applied))),
                bool(np.isfinite(self.y).all()))

    # ------------------------------------------------------------------ outputs
    def acceleration(self) -> np.ndarray:
        """q'' of the present state."""
        return acceleration_and_load(self.arm.K, self.arm.weights, self._w_drag, self._dp, self.width, self.y,
                                     self.n)[0]

    def loads(self) -> dict:
        """The true rotor-side load torques of the present state (N m): viscous kv alpha',
        Coulomb Mc(alpha') and the arm load P_true/ip, P_true = inverse dynamics of the plant
        arm at (q, q', q'') (eq. 3); the values of :meth:`truth_into`."""
        n = self.n
        out = np.empty(3 + 3 * n)
        self.truth_into(out)
        return {"viscous": out[3:3 + n], "coulomb": out[3 + n:3 + 2 * n], "arm_load": out[3 + 2 * n:]}

    def tool_position(self) -> np.ndarray:
        return self.arm.tool_position(self.q)

    def truth_into(self, out) -> None:
        """Write the tool position and :meth:`loads` (viscous, Coulomb, arm load, n each)
        into ``out`` (a float vector of 3 + 3n) in one compiled call: the ground truth of every
        state, the same values as those two calls."""
        joint, point = self.arm.tool_joint_point
        truth_into(self.arm.K, self.arm.weights, self._w_drag, self._dp, self.width, self.y, self.n, joint,
                   point, out)

    def kinetic_energy(self) -> float:
        """0.5 q'^T (M_h(q) + J ip^2) q' (J): arm with added mass, plus rotors."""
        qd = self.qd
        M = self.arm.mass_matrix(self.q) + np.diag(self.drives.J * self.drives.ip ** 2)
        return 0.5 * float(qd @ M @ qd)

    def magnetic_energy(self) -> float:
        """0.5 sum L I^2 (J), stored in the armature inductances."""
        return 0.5 * float(np.sum(self.drives.L * self.current ** 2))

    def potential_energy(self) -> float:
        return float(potential_energy(self.arm.K, self.q, self.arm.weights))
