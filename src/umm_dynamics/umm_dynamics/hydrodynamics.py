"""Hydrodynamic recursive Newton-Euler (paper eq. 3), compiled with numba.

The kinematic tree, the rigid inertias and the hydrodynamic data come from a Pinocchio model
(see :mod:`umm_dynamics.model`, which packs them into the tuple ``K`` below); this module is
the numerical kernel only, so the simulator can call it inside its own compiled integrator.

Conventions follow Pinocchio: joint frames, spatial motion ``[v; w]`` and force ``[f; n]``
expressed in the local joint frame, ``liMi = jointPlacement * exp(S q)``.

Per joint i the spatial inertia ``Ir[i]`` (rigid, about the joint origin) and ``Ia[i]``
(added mass: the paper's scalar mass at the centre of buoyancy plus added inertia, and/or the
6x6 diagonal form, moved to the joint origin) enter the same Newton-Euler (Kirchhoff) force
``I a + v x* (I v)``; gravity acts on rigid mass only, buoyancy at the centre of buoyancy, and
the strip-theory drag of each wetted cylinder is integrated along it, either with N equal
segments (midpoint of each, the paper) or in closed form (the normal velocity is exactly
linear along the cylinder, so the quadratic law integrates to square roots and asinh).

``weights`` = [rigid inertia, added mass, gravity, buoyancy, lateral drag, roll drag]: each
effect is multiplied by its weight, so the torque splits exactly into its parts.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit

W_RIGID, W_ADDED, W_GRAVITY, W_BUOYANCY, W_DRAG, W_ROLL = range(6)
N_WEIGHTS = 6

# cylinder row layout (float array, one row per wetted cylinder)
C_JOINT, C_OX, C_EX, C_LEN, C_LAW, C_COEF, C_ROLL, C_NSEG = 0, 1, 4, 7, 8, 9, 10, 11
C_SIZE = 12
LAW_NONE, LAW_LINEAR, LAW_QUADRATIC = 0, 1, 2

# Below this ratio |omega x e|^2 l^2 / |v_n(0)|^2 the closed form loses digits to cancellation
# and a second-order expansion in the rotation is used instead (its error is ~ratio^1.5).
_TAYLOR_RATIO = 1e-6


@njit(cache=True, fastmath=False)
def _rodrigues(axis, angle, out):
    c = math.cos(angle)
    s = math.sin(angle)
    t = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    out[0, 0] = t * x * x + c
    out[0, 1] = t * x * y - s * z
    out[0, 2] = t * x * z + s * y
    out[1, 0] = t * x * y + s * z
    out[1, 1] = t * y * y + c
    out[1, 2] = t * y * z - s * x
    out[2, 0] = t * x * z - s * y
    out[2, 1] = t * y * z + s * x
    out[2, 2] = t * z * z + c


@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def joint_transforms(K, q, Rloc, ploc, Rw, pw):
    """liMi (Rloc, ploc: child -> parent) and oMi (Rw, pw: joint -> base) for every joint."""
    parent, jtype, jR, jp, S = K[0], K[1], K[2], K[3], K[4]
    n = parent.shape[0]
    Rj = np.empty((3, 3))
    for i in range(n):
        if jtype[i] == 0:  # revolute about S[i, 3:]
            _rodrigues(S[i, 3:], q[i], Rj)
            Rloc[i] = jR[i] @ Rj
            ploc[i] = jp[i]
        else:  # prismatic along S[i, :3]
            Rloc[i] = jR[i]
            ploc[i] = jp[i] + jR[i] @ (S[i, :3] * q[i])
        p = parent[i]
        if p < 0:
            Rw[i] = Rloc[i]
            pw[i] = ploc[i]
        else:
            Rw[i] = Rw[p] @ Rloc[i]
            pw[i] = pw[p] + Rw[p] @ ploc[i]


@njit(cache=True)
def quadratic_moments(a, b, l):
    """G_m = integral_0^l s^m |a + b s| ds for m = 0, 1, 2 (closed form, vectors a, b)."""
    A = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
    C = b[0] * b[0] + b[1] * b[1] + b[2] * b[2]
    B = 2.0 * (a[0] * b[0] + a[1] * b[1] + a[2] * b[2])
    if C * l * l <= _TAYLOR_RATIO * A:
        if A == 0.0:
            return 0.0, 0.0, 0.0
        rA = math.sqrt(A)
        c1 = B / (2.0 * rA)
        c2 = C / (2.0 * rA) - B * B / (8.0 * A * rA)
        g0 = rA * l + c1 * l ** 2 / 2.0 + c2 * l ** 3 / 3.0
        g1 = rA * l ** 2 / 2.0 + c1 * l ** 3 / 3.0 + c2 * l ** 4 / 4.0
        g2 = rA * l ** 3 / 3.0 + c1 * l ** 4 / 4.0 + c2 * l ** 5 / 5.0
        return g0, g1, g2
    s0 = B / (2.0 * C)
    axb = _cross(a, b)
    eta2 = (axb[0] * axb[0] + axb[1] * axb[1] + axb[2] * axb[2]) / (C * C)
    eta = math.sqrt(eta2)
    t0 = s0
    t1 = s0 + l
    r0 = math.sqrt(t0 * t0 + eta2)
    r1 = math.sqrt(t1 * t1 + eta2)
    if eta > 0.0:
        ash = math.asinh(t1 / eta) - math.asinh(t0 / eta)
    else:
        ash = 0.0
    j0 = 0.5 * (t1 * r1 - t0 * r0 + eta2 * ash)
    j1 = (r1 ** 3 - r0 ** 3) / 3.0
    j2 = (t1 * (2.0 * t1 * t1 + eta2) * r1 - t0 * (2.0 * t0 * t0 + eta2) * r0) / 8.0 - eta2 * eta2 * ash / 8.0
    rC = math.sqrt(C)
    return rC * j0, rC * (j1 - s0 * j0), rC * (j2 - 2.0 * s0 * j1 + s0 * s0 * j0)


@njit(cache=True)
def cylinder_wrench(row, v, w, current_local, out_f, out_n, w_drag, w_roll):
    """Wrench of the water on one wetted cylinder (force, moment about the joint origin),
    lateral drag by strip theory plus roll drag, for the joint twist (v, w) in its frame."""
    o = row[C_OX:C_OX + 3]
    e = row[C_EX:C_EX + 3]
    length = row[C_LEN]
    law = int(row[C_LAW])
    coef = row[C_COEF]
    F = np.zeros(3)
    M1 = np.zeros(3)  # integral of s f(s) ds
    if law != LAW_NONE and w_drag != 0.0:
        ap = v + _cross(w, o) - current_local
        a = ap - (ap[0] * e[0] + ap[1] * e[1] + ap[2] * e[2]) * e
        b = _cross(w, e)
        nseg = int(row[C_NSEG])
        if nseg <= 0:  # closed form
            if law == LAW_QUADRATIC:
                g0, g1, g2 = quadratic_moments(a, b, length)
                F = -coef * (a * g0 + b * g1)
                M1 = -coef * (a * g1 + b * g2)
            else:
                F = -coef * (a * length + b * (length ** 2 / 2.0))
                M1 = -coef * (a * (length ** 2 / 2.0) + b * (length ** 3 / 3.0))
        else:  # the paper's N equal segments, force at each segment's midpoint
            ds = length / nseg
            for j in range(nseg):
                s = (j + 0.5) * ds
                vn = a + b * s
                if law == LAW_QUADRATIC:
                    f = -coef * math.sqrt(vn[0] ** 2 + vn[1] ** 2 + vn[2] ** 2) * vn * ds
                else:
                    f = -coef * vn * ds
                F += f
                M1 += s * f
        F *= w_drag
        M1 *= w_drag
    nmom = _cross(o, F) + _cross(e, M1)
    if row[C_ROLL] != 0.0 and w_roll != 0.0:
        wa = w[0] * e[0] + w[1] * e[1] + w[2] * e[2]
        nmom -= (w_roll * row[C_ROLL] * abs(wa) * wa) * e
    out_f += F
    out_n += nmom


@njit(cache=True)
def rnea(K, q, qd, qdd, weights):
    """Joint torques (output shaft) for the motion (q, qd, qdd) in water: eq. 3 for all links."""
    parent, jtype, S, Ir, Ia, grav, cyl, env = K[0], K[1], K[4], K[5], K[6], K[7], K[8], K[9]
    n = parent.shape[0]
    Rloc = np.empty((n, 3, 3))
    ploc = np.empty((n, 3))
    Rw = np.empty((n, 3, 3))
    pw = np.empty((n, 3))
    joint_transforms(K, q, Rloc, ploc, Rw, pw)
    g_world = env[0:3]
    current_world = env[3:6]
    I6 = np.empty((n, 6, 6))
    for i in range(n):
        I6[i] = weights[W_RIGID] * Ir[i] + weights[W_ADDED] * Ia[i]
    vel = np.zeros((n, 6))
    acc = np.zeros((n, 6))
    frc = np.zeros((n, 6))
    for i in range(n):
        p = parent[i]
        R = Rloc[i]
        if p >= 0:
            # motion transform parent -> child: w_c = R^T w_p, v_c = R^T (v_p + w_p x p)
            vp = vel[p]
            ap = acc[p]
            vel[i, 3:] = R.T @ vp[3:]
            vel[i, :3] = R.T @ (vp[:3] + _cross(vp[3:], ploc[i]))
            acc[i, 3:] = R.T @ ap[3:]
            acc[i, :3] = R.T @ (ap[:3] + _cross(ap[3:], ploc[i]))
        vj = S[i] * qd[i]
        vel[i] += vj
        # a_i += S qdd + v_i x (S qd)
        vi = vel[i]
        acc[i, :3] += S[i, :3] * qdd[i] + _cross(vi[3:], vj[:3]) + _cross(vi[:3], vj[3:])
        acc[i, 3:] += S[i, 3:] * qdd[i] + _cross(vi[3:], vj[3:])
        # Newton-Euler (Kirchhoff) force of rigid plus added inertia: I a + v x* (I v)
        h = I6[i] @ vi
        f = I6[i] @ acc[i]
        f[:3] += _cross(vi[3:], h[:3])
        f[3:] += _cross(vi[3:], h[3:]) + _cross(vi[:3], h[:3])
        # external: gravity on rigid mass at the centre of mass, buoyancy at the centre of buoyancy
        g_loc = Rw[i].T @ g_world
        if weights[W_GRAVITY] != 0.0:
            Fg = (weights[W_GRAVITY] * grav[i, 0]) * g_loc
            f[:3] -= Fg
            f[3:] -= _cross(grav[i, 1:4], Fg)
        if weights[W_BUOYANCY] != 0.0:
            Fb = (-weights[W_BUOYANCY] * grav[i, 4]) * g_loc
            f[:3] -= Fb
            f[3:] -= _cross(grav[i, 5:8], Fb)
        frc[i] = f
    if weights[W_DRAG] != 0.0 or weights[W_ROLL] != 0.0:
        fw = np.zeros(3)
        nw = np.zeros(3)
        for c in range(cyl.shape[0]):
            i = int(cyl[c, C_JOINT])
            fw[:] = 0.0
            nw[:] = 0.0
            cur = Rw[i].T @ current_world
            cylinder_wrench(cyl[c], vel[i, :3], vel[i, 3:], cur, fw, nw, weights[W_DRAG], weights[W_ROLL])
            frc[i, :3] -= fw
            frc[i, 3:] -= nw
    tau = np.empty(n)
    for i in range(n - 1, -1, -1):
        tau[i] = S[i] @ frc[i]
        p = parent[i]
        if p >= 0:
            R = Rloc[i]
            fl = R @ frc[i, :3]
            frc[p, :3] += fl
            frc[p, 3:] += R @ frc[i, 3:] + _cross(ploc[i], fl)
    return tau


@njit(cache=True)
def mass_matrix(K, q, weights):
    """M(q) with the inertia weights of ``weights`` (rigid and added), column by column."""
    n = q.shape[0]
    w = np.zeros(N_WEIGHTS)
    w[W_RIGID] = weights[W_RIGID]
    w[W_ADDED] = weights[W_ADDED]
    M = np.empty((n, n))
    zero = np.zeros(n)
    for j in range(n):
        e = np.zeros(n)
        e[j] = 1.0
        M[:, j] = rnea(K, q, zero, e, w)
    return M


@njit(cache=True)
def bias(K, q, qd, weights):
    """Velocity, drag, gravity and buoyancy torques: rnea(q, qd, 0)."""
    return rnea(K, q, qd, np.zeros(q.shape[0]), weights)


@njit(cache=True)
def forward_dynamics(K, q, qd, tau, weights, reflected):
    """qdd from (M(q) + diag(reflected)) qdd = tau - b(q, qd); ``reflected`` is the rotor
    inertia seen at the joint (J ip^2 for a geared drive; zeros for the bare arm)."""
    M = mass_matrix(K, q, weights)
    for i in range(q.shape[0]):
        M[i, i] += reflected[i]
    return np.linalg.solve(M, tau - bias(K, q, qd, weights))


@njit(cache=True)
def point_position(K, q, joint, point):
    """Base-frame position of ``point`` given in the frame of ``joint``."""
    n = q.shape[0]
    Rloc = np.empty((n, 3, 3))
    ploc = np.empty((n, 3))
    Rw = np.empty((n, 3, 3))
    pw = np.empty((n, 3))
    joint_transforms(K, q, Rloc, ploc, Rw, pw)
    return pw[joint] + Rw[joint] @ point
