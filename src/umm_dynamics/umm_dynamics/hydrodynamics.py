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

Every kernel is total over finite inputs (issue 12): nothing divides by a quantity that can
underflow to 0. The closed form's squares of tiny or huge velocities are kept in range by an
exact power-of-two rescaling (the moments are positively homogeneous of degree 1), so
results for ordinary velocities are bit for bit those of the plain formula, denormal
velocities give the (correctly rounded) tiny torques, and only a true overflow gives inf/nan.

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
# |a|^2 + |b|^2 l^2 inside [2^-200, 2^200]: every square, product and quotient of the closed
# form stays a normal float (C*C >= ~1e-133 / l^4, A*sqrt(A) >= ~1e-91 in the Taylor branch);
# outside it the inputs are rescaled exactly by a power of two first (_quadratic_moments).
_SAFE_LO = 2.0 ** -200
_SAFE_HI = 2.0 ** 200
# the plain sqrt(x^2 + y^2 + z^2) is exact to rounding for sums of squares in the normal range
_NORM_LO = 2.0 ** -1022
_NORM_HI = 1.7976931348623157e308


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


# Small fixed-size linear algebra written out: numba would call BLAS for `@` on 3x3 arrays,
# which costs more than the arithmetic itself.
@njit(cache=True, inline="always")
def _mv(R, x):
    return np.array([R[0, 0] * x[0] + R[0, 1] * x[1] + R[0, 2] * x[2],
                     R[1, 0] * x[0] + R[1, 1] * x[1] + R[1, 2] * x[2],
                     R[2, 0] * x[0] + R[2, 1] * x[1] + R[2, 2] * x[2]])


@njit(cache=True, inline="always")
def _mm(A, B, out):
    for r in range(3):
        for c in range(3):
            out[r, c] = A[r, 0] * B[0, c] + A[r, 1] * B[1, c] + A[r, 2] * B[2, c]


@njit(cache=True)
def joint_transforms(K, q, Rloc, ploc, Rw, pw):
    """liMi (Rloc, ploc: child -> parent) and oMi (Rw, pw: joint -> base) for every joint."""
    parent, jtype, jR, jp, S = K[0], K[1], K[2], K[3], K[4]
    n = parent.shape[0]
    Rj = np.empty((3, 3))
    for i in range(n):
        if jtype[i] == 0:  # revolute about S[i, 3:]
            _rodrigues(S[i, 3:], q[i], Rj)
            _mm(jR[i], Rj, Rloc[i])
            ploc[i] = jp[i]
        else:  # prismatic along S[i, :3]
            Rloc[i] = jR[i]
            ploc[i] = jp[i] + _mv(jR[i], S[i, :3] * q[i])
        p = parent[i]
        if p < 0:
            Rw[i] = Rloc[i]
            pw[i] = ploc[i]
        else:
            _mm(Rw[p], Rloc[i], Rw[i])
            pw[i] = pw[p] + _mv(Rw[p], ploc[i])


@njit(cache=True)
def all_finite3(a, b, c):
    for x in (a, b, c):
        for v in x:
            if not math.isfinite(v):
                return False
    return True


@njit(cache=True)
def _quadratic_moments(a0, a1, a2, b0, b1, b2, l):
    A = a0 * a0 + a1 * a1 + a2 * a2
    C = b0 * b0 + b1 * b1 + b2 * b2
    s = A + C * l * l
    if not (_SAFE_LO <= s <= _SAFE_HI):
        # tiny (denormal, or squares that underflow: C*C below was 0 for |q'| ~ 1e-82..1e-150),
        # huge (squares that overflow), or zero: G_m is positively homogeneous of degree 1 in
        # (a, b), G_m(a, b) = 2^e G_m(a 2^-e, b 2^-e), and scaling by a power of two is exact
        return _quadratic_moments_rescaled(a0, a1, a2, b0, b1, b2, l)
    return _quadratic_moments_kernel(a0, a1, a2, b0, b1, b2, l, A, C)


@njit(cache=True)
def _quadratic_moments_rescaled(a0, a1, a2, b0, b1, b2, l):
    """The exact rescaling of :func:`_quadratic_moments` for |a|^2 + |b|^2 l^2 outside
    [_SAFE_LO, _SAFE_HI]: with m = max(|a_i|, |b_i| l) = f 2^e (f in [0.5, 1)), the moments of
    (a, b) 2^-e (max component in [0.5, 1): no intermediate square under- or overflows) times
    2^e. Zero for a = b = 0 (the limit: |G_m| <= max|a + b s| l^(m+1)/(m+1)); inf where the
    true value overflows; gradual underflow only where the true value is denormal."""
    for x in (a0, a1, a2, b0, b1, b2):
        if not math.isfinite(x):   # only from a state that has already diverged
            return math.nan, math.nan, math.nan
    m = max(abs(a0), abs(a1), abs(a2), abs(b0) * l, abs(b1) * l, abs(b2) * l)
    if m == 0.0:
        return 0.0, 0.0, 0.0
    if not m < math.inf:   # b l overflows for finite b: scale b first
        m = max(abs(a0), abs(a1), abs(a2), abs(b0), abs(b1), abs(b2))
    e = math.frexp(m)[1]
    a0, a1, a2 = math.ldexp(a0, -e), math.ldexp(a1, -e), math.ldexp(a2, -e)
    b0, b1, b2 = math.ldexp(b0, -e), math.ldexp(b1, -e), math.ldexp(b2, -e)
    A = a0 * a0 + a1 * a1 + a2 * a2
    C = b0 * b0 + b1 * b1 + b2 * b2
    if A == 0.0 and C == 0.0:
        return 0.0, 0.0, 0.0
    g0, g1, g2 = _quadratic_moments_kernel(a0, a1, a2, b0, b1, b2, l, A, C)
    return math.ldexp(g0, e), math.ldexp(g1, e), math.ldexp(g2, e)


@njit(cache=True)
def _quadratic_moments_kernel(a0, a1, a2, b0, b1, b2, l, A, C):
    """The closed form proper, for A = |a|^2, C = |b|^2 (callers keep A + C l^2 in range)."""
    B = 2.0 * (a0 * b0 + a1 * b1 + a2 * b2)
    if C * l * l <= _TAYLOR_RATIO * A:
        if A == 0.0:
            return 0.0, 0.0, 0.0
        rA = math.sqrt(A)
        c1 = B / (2.0 * rA)
        c2 = C / (2.0 * rA) - B * B / (8.0 * A * rA)
        l2 = l * l
        l3 = l2 * l
        g0 = rA * l + c1 * l2 / 2.0 + c2 * l3 / 3.0
        g1 = rA * l2 / 2.0 + c1 * l3 / 3.0 + c2 * l3 * l / 4.0
        g2 = rA * l3 / 3.0 + c1 * l3 * l / 4.0 + c2 * l3 * l2 / 5.0
        return g0, g1, g2
    s0 = B / (2.0 * C)
    x0 = a1 * b2 - a2 * b1
    x1 = a2 * b0 - a0 * b2
    x2 = a0 * b1 - a1 * b0
    eta2 = (x0 * x0 + x1 * x1 + x2 * x2) / (C * C)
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
    j1 = (r1 * r1 * r1 - r0 * r0 * r0) / 3.0
    j2 = (t1 * (2.0 * t1 * t1 + eta2) * r1 - t0 * (2.0 * t0 * t0 + eta2) * r0) / 8.0 - eta2 * eta2 * ash / 8.0
    rC = math.sqrt(C)
    return rC * j0, rC * (j1 - s0 * j0), rC * (j2 - 2.0 * s0 * j1 + s0 * s0 * j0)


@njit(cache=True)
def _norm3(x, y, z):
    """sqrt(x^2 + y^2 + z^2), bit for bit, when the sum of squares is a normal float; else
    rescaled by a power of two (exact) so that squares neither overflow (|x| > ~1e154 gave
    inf) nor flush to zero (|x| < ~1e-162 gave 0)."""
    s = x * x + y * y + z * z
    if _NORM_LO <= s <= _NORM_HI:
        return math.sqrt(s)
    if math.isnan(s):     # only from a nan input (a state that has already diverged)
        return s
    m = max(abs(x), abs(y), abs(z))
    if m == 0.0 or m == math.inf:
        return m
    e = math.frexp(m)[1]
    x, y, z = math.ldexp(x, -e), math.ldexp(y, -e), math.ldexp(z, -e)
    return math.ldexp(math.sqrt(x * x + y * y + z * z), e)


@njit(cache=True)
def quadratic_moments(a, b, l):
    """G_m = integral_0^l s^m |a + b s| ds for m = 0, 1, 2 (closed form, vectors a, b)."""
    return _quadratic_moments(a[0], a[1], a[2], b[0], b[1], b[2], l)


@njit(cache=True)
def cylinder_wrench(row, v, w, cur, out, w_drag, w_roll):
    """Subtract from ``out`` (the joint's spatial force, [f; n] about the joint origin) the
    wrench of the water on one wetted cylinder: lateral drag by strip theory plus roll drag,
    for the joint twist (v, w) in its frame and the water current ``cur`` in that frame."""
    o0, o1, o2 = row[C_OX], row[C_OX + 1], row[C_OX + 2]
    e0, e1, e2 = row[C_EX], row[C_EX + 1], row[C_EX + 2]
    length = row[C_LEN]
    law = int(row[C_LAW])
    coef = row[C_COEF]
    F0 = F1 = F2 = 0.0
    M0 = M1 = M2 = 0.0  # integral of s f(s) ds
    if law != LAW_NONE and w_drag != 0.0:
        # velocity of the cylinder's start relative to the water, and its normal part a;
        # the normal velocity along the cylinder is a + b s with b = w x e
        p0 = v[0] + w[1] * o2 - w[2] * o1 - cur[0]
        p1 = v[1] + w[2] * o0 - w[0] * o2 - cur[1]
        p2 = v[2] + w[0] * o1 - w[1] * o0 - cur[2]
        pe = p0 * e0 + p1 * e1 + p2 * e2
        a0, a1, a2 = p0 - pe * e0, p1 - pe * e1, p2 - pe * e2
        b0 = w[1] * e2 - w[2] * e1
        b1 = w[2] * e0 - w[0] * e2
        b2 = w[0] * e1 - w[1] * e0
        nseg = int(row[C_NSEG])
        if nseg <= 0:  # closed form
            if law == LAW_QUADRATIC:
                g0, g1, g2 = _quadratic_moments(a0, a1, a2, b0, b1, b2, length)
            else:
                g0, g1, g2 = length, length * length / 2.0, length ** 3 / 3.0
            F0, F1, F2 = a0 * g0 + b0 * g1, a1 * g0 + b1 * g1, a2 * g0 + b2 * g1
            M0, M1, M2 = a0 * g1 + b0 * g2, a1 * g1 + b1 * g2, a2 * g1 + b2 * g2
        else:  # the paper's N equal segments, force at each segment's midpoint
            ds = length / nseg
            for j in range(nseg):
                s = (j + 0.5) * ds
                n0, n1, n2 = a0 + b0 * s, a1 + b1 * s, a2 + b2 * s
                k = ds
                if law == LAW_QUADRATIC:
                    k *= _norm3(n0, n1, n2)
                F0 += k * n0
                F1 += k * n1
                F2 += k * n2
                M0 += k * s * n0
                M1 += k * s * n1
                M2 += k * s * n2
        # water force on the cylinder: -coef * (these integrals)
        c = -coef * w_drag
        F0, F1, F2, M0, M1, M2 = c * F0, c * F1, c * F2, c * M0, c * M1, c * M2
    # moment about the joint origin: o x F + e x integral(s f)
    n0 = o1 * F2 - o2 * F1 + e1 * M2 - e2 * M1
    n1 = o2 * F0 - o0 * F2 + e2 * M0 - e0 * M2
    n2 = o0 * F1 - o1 * F0 + e0 * M1 - e1 * M0
    if row[C_ROLL] != 0.0 and w_roll != 0.0:
        wa = w[0] * e0 + w[1] * e1 + w[2] * e2
        mr = w_roll * row[C_ROLL] * abs(wa) * wa
        n0 -= mr * e0
        n1 -= mr * e1
        n2 -= mr * e2
    out[0] -= F0
    out[1] -= F1
    out[2] -= F2
    out[3] -= n0
    out[4] -= n1
    out[5] -= n2


@njit(cache=True, inline="always")
def _motion_to_child(R, p, m, out):
    """out = child-frame motion of the parent motion m (w_c = R^T w, v_c = R^T (v + w x p))."""
    vx = m[0] + m[4] * p[2] - m[5] * p[1]
    vy = m[1] + m[5] * p[0] - m[3] * p[2]
    vz = m[2] + m[3] * p[1] - m[4] * p[0]
    for r in range(3):
        out[r] = R[0, r] * vx + R[1, r] * vy + R[2, r] * vz
        out[3 + r] = R[0, r] * m[3] + R[1, r] * m[4] + R[2, r] * m[5]


@njit(cache=True, inline="always")
def _add_motion_cross(v, m, out):
    """out += v x m (spatial motion cross product)."""
    out[0] += v[4] * m[2] - v[5] * m[1] + v[1] * m[5] - v[2] * m[4]
    out[1] += v[5] * m[0] - v[3] * m[2] + v[2] * m[3] - v[0] * m[5]
    out[2] += v[3] * m[1] - v[4] * m[0] + v[0] * m[4] - v[1] * m[3]
    out[3] += v[4] * m[5] - v[5] * m[4]
    out[4] += v[5] * m[3] - v[3] * m[5]
    out[5] += v[3] * m[4] - v[4] * m[3]


@njit(cache=True, inline="always")
def _add_force_cross(v, f, out):
    """out += v x* f (spatial force cross product)."""
    out[0] += v[4] * f[2] - v[5] * f[1]
    out[1] += v[5] * f[0] - v[3] * f[2]
    out[2] += v[3] * f[1] - v[4] * f[0]
    out[3] += v[4] * f[5] - v[5] * f[4] + v[1] * f[2] - v[2] * f[1]
    out[4] += v[5] * f[3] - v[3] * f[5] + v[2] * f[0] - v[0] * f[2]
    out[5] += v[3] * f[4] - v[4] * f[3] + v[0] * f[1] - v[1] * f[0]


@njit(cache=True, inline="always")
def _add_force_to_parent(R, p, f, out):
    """out += parent-frame force of the child force f (f_p = R f, n_p = R n + p x R f)."""
    fx = R[0, 0] * f[0] + R[0, 1] * f[1] + R[0, 2] * f[2]
    fy = R[1, 0] * f[0] + R[1, 1] * f[1] + R[1, 2] * f[2]
    fz = R[2, 0] * f[0] + R[2, 1] * f[1] + R[2, 2] * f[2]
    out[0] += fx
    out[1] += fy
    out[2] += fz
    for r in range(3):
        out[3 + r] += R[r, 0] * f[3] + R[r, 1] * f[4] + R[r, 2] * f[5]
    out[3] += p[1] * fz - p[2] * fy
    out[4] += p[2] * fx - p[0] * fz
    out[5] += p[0] * fy - p[1] * fx


@njit(cache=True, inline="always")
def _add_point_force(F, c, scale, out):
    """out -= scale * (F, c x F): an external force F at point c, moved to the left side."""
    out[0] -= scale * F[0]
    out[1] -= scale * F[1]
    out[2] -= scale * F[2]
    out[3] -= scale * (c[1] * F[2] - c[2] * F[1])
    out[4] -= scale * (c[2] * F[0] - c[0] * F[2])
    out[5] -= scale * (c[0] * F[1] - c[1] * F[0])


@njit(cache=True)
def _rnea_core(K, q, qd, qdd, weights, Rloc, ploc, Rw, pw):
    parent, S, Ir, Ia, grav, cyl, env = K[0], K[4], K[5], K[6], K[7], K[8], K[9]
    n = parent.shape[0]
    wr, wa = weights[W_RIGID], weights[W_ADDED]
    wg, wb = weights[W_GRAVITY], weights[W_BUOYANCY]
    vel = np.zeros((n, 6))
    acc = np.zeros((n, 6))
    frc = np.zeros((n, 6))
    vj = np.empty(6)
    h = np.empty(6)
    g_loc = np.empty(3)
    for i in range(n):
        p = parent[i]
        vi = vel[i]
        ai = acc[i]
        if p >= 0:
            _motion_to_child(Rloc[i], ploc[i], vel[p], vi)
            _motion_to_child(Rloc[i], ploc[i], acc[p], ai)
        for r in range(6):
            vj[r] = S[i, r] * qd[i]
            vi[r] += vj[r]
            ai[r] += S[i, r] * qdd[i]
        _add_motion_cross(vi, vj, ai)          # a_i += v_i x (S qd)
        # Newton-Euler (Kirchhoff) force of rigid plus added inertia: I a + v x* (I v)
        fi = frc[i]
        for r in range(6):
            hr = 0.0
            fr = 0.0
            for c in range(6):
                Irc = wr * Ir[i, r, c] + wa * Ia[i, r, c]
                hr += Irc * vi[c]
                fr += Irc * ai[c]
            h[r] = hr
            fi[r] = fr
        _add_force_cross(vi, h, fi)
        # external: gravity on rigid mass at the centre of mass, buoyancy at the centre of buoyancy
        if wg != 0.0 or wb != 0.0:
            Rwi = Rw[i]
            for r in range(3):
                g_loc[r] = Rwi[0, r] * env[0] + Rwi[1, r] * env[1] + Rwi[2, r] * env[2]
            if wg != 0.0:
                _add_point_force(g_loc, grav[i, 1:4], wg * grav[i, 0], fi)
            if wb != 0.0:
                _add_point_force(g_loc, grav[i, 5:8], -wb * grav[i, 4], fi)
    if weights[W_DRAG] != 0.0 or weights[W_ROLL] != 0.0:
        cur = np.empty(3)
        for c in range(cyl.shape[0]):
            i = int(cyl[c, C_JOINT])
            Rwi = Rw[i]
            for r in range(3):
                cur[r] = Rwi[0, r] * env[3] + Rwi[1, r] * env[4] + Rwi[2, r] * env[5]
            vi = vel[i]
            cylinder_wrench(cyl[c], vi[:3], vi[3:], cur, frc[i], weights[W_DRAG], weights[W_ROLL])
    tau = np.empty(n)
    for i in range(n - 1, -1, -1):
        acc_t = 0.0
        for r in range(6):
            acc_t += S[i, r] * frc[i, r]
        tau[i] = acc_t
        p = parent[i]
        if p >= 0:
            _add_force_to_parent(Rloc[i], ploc[i], frc[i], frc[p])
    return tau


@njit(cache=True)
def _kinematics(K, q):
    n = q.shape[0]
    Rloc = np.empty((n, 3, 3))
    ploc = np.empty((n, 3))
    Rw = np.empty((n, 3, 3))
    pw = np.empty((n, 3))
    joint_transforms(K, q, Rloc, ploc, Rw, pw)
    return Rloc, ploc, Rw, pw


@njit(cache=True)
def rnea(K, q, qd, qdd, weights):
    """Joint torques (output shaft) for the motion (q, qd, qdd) in water: eq. 3 for all links."""
    Rloc, ploc, Rw, pw = _kinematics(K, q)
    return _rnea_core(K, q, qd, qdd, weights, Rloc, ploc, Rw, pw)


@njit(cache=True)
def _mass_matrix_kin(K, q, weights, Rloc, ploc, Rw, pw):
    n = q.shape[0]
    w = np.zeros(N_WEIGHTS)
    w[W_RIGID] = weights[W_RIGID]
    w[W_ADDED] = weights[W_ADDED]
    M = np.empty((n, n))
    zero = np.zeros(n)
    e = np.zeros(n)
    for j in range(n):
        e[:] = 0.0
        e[j] = 1.0
        M[:, j] = _rnea_core(K, q, zero, e, w, Rloc, ploc, Rw, pw)
    return M


@njit(cache=True)
def mass_matrix(K, q, weights):
    """M(q) with the inertia weights of ``weights`` (rigid and added), column by column."""
    Rloc, ploc, Rw, pw = _kinematics(K, q)
    return _mass_matrix_kin(K, q, weights, Rloc, ploc, Rw, pw)


@njit(cache=True)
def bias(K, q, qd, weights):
    """Velocity, drag, gravity and buoyancy torques: rnea(q, qd, 0)."""
    return rnea(K, q, qd, np.zeros(q.shape[0]), weights)


@njit(cache=True)
def mass_matrix_and_bias(K, q, qd, weights):
    """(M(q), b(q, qd)) sharing one kinematics pass: what a simulator needs per stage."""
    Rloc, ploc, Rw, pw = _kinematics(K, q)
    M = _mass_matrix_kin(K, q, weights, Rloc, ploc, Rw, pw)
    b = _rnea_core(K, q, qd, np.zeros(q.shape[0]), weights, Rloc, ploc, Rw, pw)
    return M, b


@njit(cache=True)
def solve_spd(M, b):
    """x = M^-1 b for a symmetric positive definite M (Cholesky, written out: no LAPACK call
    for the tiny matrices of an arm)."""
    n = b.shape[0]
    Lc = np.zeros((n, n))
    for j in range(n):
        d = M[j, j]
        for k in range(j):
            d -= Lc[j, k] * Lc[j, k]
        if not d > 0.0:
            if math.isnan(d):
                # a non-finite M (only from a state that has already overflowed): propagate
                # nan (the caller checks finiteness), raise only for a finite M that is not SPD
                x = np.empty(n)
                x[:] = math.nan
                return x
            raise ValueError("mass matrix is not positive definite")
        Lc[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            acc = M[i, j]
            for k in range(j):
                acc -= Lc[i, k] * Lc[j, k]
            Lc[i, j] = acc / Lc[j, j]
    y = np.empty(n)
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= Lc[i, k] * y[k]
        y[i] = acc / Lc[i, i]
    x = np.empty(n)
    for i in range(n - 1, -1, -1):
        acc = y[i]
        for k in range(i + 1, n):
            acc -= Lc[k, i] * x[k]
        x[i] = acc / Lc[i, i]
    return x


@njit(cache=True)
def forward_dynamics(K, q, qd, tau, weights, reflected):
    """qdd from (M(q) + diag(reflected)) qdd = tau - b(q, qd); ``reflected`` is the rotor
    inertia seen at the joint (J ip^2 for a geared drive; zeros for the bare arm)."""
    M, b = mass_matrix_and_bias(K, q, qd, weights)
    for i in range(q.shape[0]):
        M[i, i] += reflected[i]
    return solve_spd(M, tau - b)


@njit(cache=True)
def point_position(K, q, joint, point):
    """Base-frame position of ``point`` given in the frame of ``joint``."""
    Rloc, ploc, Rw, pw = _kinematics(K, q)
    return pw[joint] + _mv(Rw[joint], point)
