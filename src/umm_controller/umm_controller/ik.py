"""Numerical inverse kinematics of the tool position and the joint reference q*, q*', q*''.

Damped least squares (Levenberg-Marquardt) on ``arm.tool_position`` / ``arm.tool_jacobian``:
works for any arm with >= 3 joints that position the tool (a redundant arm gets the
minimum-norm step from the warm start, so consecutive solutions stay close). No rclpy here.
"""
from __future__ import annotations

import numpy as np

from umm_dynamics.trajectory import JointReference


class IKError(ValueError):
    """A tool point that cannot be reached, or only at a singular configuration."""


_I3 = np.eye(3)


def solve_ik(arm, p, q0, *, tol: float = 1e-10, max_iter: int = 100, damping: float = 1e-4,
             min_singular: float = 1e-3, check_limits: bool = True, limits=None) -> np.ndarray:
    """q with |arm.tool_position(q) - p| <= tol, starting from q0 (damped least squares).

    Raises IKError if the point is out of reach (no convergence: the residual is reported),
    if the solution is within ``min_singular`` (m/rad, smallest singular value of the 3 x n
    tool Jacobian) of a singularity, or outside the URDF joint limits (``limits``: the arm's
    (lower, upper), passed by a caller that solves many points).
    """
    p = np.asarray(p, dtype=float)
    q = np.array(q0, dtype=float)
    if arm.n < 3:
        raise IKError(f"IK needs at least 3 joints positioning the tool, the arm has {arm.n}")
    lam = damping
    r = p - arm.tool_position(q)
    err = float(np.linalg.norm(r))
    for _ in range(max_iter):
        if err <= tol:
            break
        J = arm.tool_jacobian(q)
        dq = J.T @ np.linalg.solve(J @ J.T + lam * lam * _I3, r)
        q_new = q + dq
        r_new = p - arm.tool_position(q_new)
        err_new = float(np.linalg.norm(r_new))
        if err_new < err:
            q, r, err = q_new, r_new, err_new
            lam = max(lam * 0.3, 1e-9)
        else:
            lam = min(lam * 10.0, 10.0)
    if err > tol:
        reach = _reach(arm)
        raise IKError(f"tool point {np.round(p, 6).tolist()} m not reached: residual {err:.3g} m "
                      f"after {max_iter} iterations (out of reach? base distance {np.linalg.norm(p):.3f} m, "
                      f"reach about {reach:.3f} m)")
    sv = np.linalg.svd(arm.tool_jacobian(q), compute_uv=False)
    if sv[-1] < min_singular:
        raise IKError(f"tool point {np.round(p, 6).tolist()} m is at a singular configuration "
                      f"q = {np.round(q, 4).tolist()} (smallest singular value {sv[-1]:.2e} < {min_singular} m/rad)")
    if check_limits:
        lo, hi = arm.joint_limits() if limits is None else limits
        bad = (q < lo - 1e-9) | (q > hi + 1e-9)
        if np.any(bad):
            j = int(np.argmax(bad))
            raise IKError(f"tool point {np.round(p, 6).tolist()} m needs {arm.joint_names[j]} = {q[j]:.4f} rad, "
                          f"outside its limits [{lo[j]}, {hi[j]}]")
    return q


def _reach(arm) -> float:
    """Sum of the distances between consecutive joint origins and the tool (an upper bound)."""
    pts = [np.zeros(3)]
    data = arm.model.createData()
    import pinocchio as pin
    q = np.zeros(arm.model.nq)
    pin.forwardKinematics(arm.model, data, q)
    for i in range(1, arm.model.njoints):
        pts.append(np.array(data.oMi[i].translation))
    pts.append(arm.tool_position(np.zeros(arm.n)))
    return float(sum(np.linalg.norm(b - a) for a, b in zip(pts[:-1], pts[1:])))


def default_seed(arm) -> np.ndarray:
    """IK seed when the scenario gives no initial_q: a bent, non-singular posture
    (0.3 rad on every joint after the first, alternating sign)."""
    q = np.array([0.3 * (-1) ** k for k in range(arm.n)])
    q[0] = 0.0
    lo, hi = arm.joint_limits()
    return np.clip(q, lo, hi)


def joint_reference(arm, path, duration: float, dt: float = 1e-3, seed=None, **ik_options) -> JointReference:
    """q*, q*', q*'' on the grid 0, dt, ..., duration by IK of ``path.positions``.

    q* at every point by warm-started IK (the first from ``seed``); q*' and q*'' by central
    finite differences of q* (second order, np.gradient; error ~ dt^2 q''' / 6, i.e. ~1e-7 of
    q*'' at 1 ms for the paper's paths). Works for any arm the IK works for.
    """
    m = int(round(duration / dt)) + 1
    t = dt * np.arange(m)
    P = path.positions(t)
    q = np.empty((m, arm.n))
    qk = default_seed(arm) if seed is None else np.asarray(seed, dtype=float)
    ik_options.setdefault("limits", arm.joint_limits())
    for k in range(m):
        try:
            qk = solve_ik(arm, P[k], qk, **ik_options)
        except IKError as exc:
            raise IKError(f"t = {t[k]:.3f} s: {exc}") from None
        q[k] = qk
    qd = np.gradient(q, dt, axis=0, edge_order=2)
    qdd = np.gradient(qd, dt, axis=0, edge_order=2)
    return JointReference(arm.joint_names, t, q, qd, qdd)
