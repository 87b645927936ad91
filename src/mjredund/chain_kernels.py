"""The solvers' per-step maths of a planar chain, compiled by numba: kinematics, guarded distances, Jacobian algebra."""

# Conventions. A configuration ``q`` is ``(n,)`` [rad]; link i (0-based) has absolute angle
# ``s_i = base_yaw + q_0 + … + q_i`` and direction ``(cs[i], ss[i])``; ``P`` ``(n + 1, 2)`` [m] holds
# joints 1..n and the tool tip; ``J`` ``(3, n)`` is ∂(x, y, φ)/∂q; r = n − 3 is the redundancy.
# kinematics.py and clearance.py are the numpy reference these kernels are tested against.
# Functions named ``*_into`` take plain arrays and write into those they are given: the solvers' loops
# allocate a :class:`Work` once per reference and unpack it, and the Chain, before they loop. (Numba
# counts a reference, an atomic add and subtract, each time an array is taken out of a tuple inside a
# loop; with a dozen arrays per block that costs more than the arithmetic.) The functions without the
# suffix take the Chain, allocate their results, and serve callers outside numba.

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

# Every kernel: cached on disk; a division by zero gives inf/nan as numpy does (no exception check in
# the inner loops, which costs ×3–×10 on these small loops). Numba's cache does not notice a change in
# a callee's module: after editing this file, remove the stale ``*.nbi``/``*.nbc`` of the solvers too.
compiled = njit(cache=True, error_model="numpy")


class Chain(NamedTuple):
    """An arm and a clearance requirement's guard as the kernels read them (SI units).

    Guard j is a point on link ``guard_links[j]``: at ``guard_offsets[j]`` from its joint when
    ``fixed_guards`` (the CCPs), else the point of the capsule axis closest to the obstacle centre,
    clipped to ``[cap_start[j], cap_end[j]]`` (the capsules of links 1..n−1). Its guarded distance is
    its distance to the centre less ``guard_radius[j]`` (the obstacle radius, plus the capsule's). The
    tool capsule (the last link) is kept apart: the tool rides on the contour and has its own requirement.
    """

    lengths: np.ndarray  # (n,) [m]
    base: np.ndarray  # (3,) joint 1 at x, y [m]; base yaw [rad]
    centre: np.ndarray  # (2,) obstacle centre [m]
    guard_links: np.ndarray  # (g,) int64
    guard_offsets: np.ndarray  # (g,) [m], read when fixed_guards
    fixed_guards: bool
    guard_radius: np.ndarray  # (g,) [m]
    cap_start: np.ndarray  # (g,) [m]
    cap_end: np.ndarray  # (g,) [m]
    tool_start: float  # [m] tool capsule segment along the last link
    tool_end: float  # [m]
    tool_radius: float  # [m] tool capsule radius + obstacle radius
    tool_min: float  # [m] least surface distance the tool capsule keeps (negative: into the obstacle)


def chain_of(problem) -> Chain:
    """The :class:`Chain` of ``problem``'s arm under its clearance requirement."""
    arm = problem.arm
    n = arm.n
    links, offsets, fixed, radius = problem.requirement.guard.kernel_guards(arm)
    return Chain(np.ascontiguousarray(arm.lengths, float),
                 np.array([arm.base[0], arm.base[1], arm.base_yaw], float),
                 np.array(arm.obstacle_centre, float), links, offsets, fixed, radius,
                 np.asarray(arm.capsule_start, float)[links], np.asarray(arm.capsule_end, float)[links],
                 float(arm.capsule_start[n - 1]), float(arm.capsule_end[n - 1]),
                 float(arm.capsule_radius[n - 1] + arm.obstacle_radius), float(problem.requirement.tool_allowance))


class Work(NamedTuple):
    """Scratch arrays of one configuration (shapes for n joints, g guards, r = n − 3)."""

    P: np.ndarray  # (n + 1, 2) [m]
    cs: np.ndarray  # (n,)
    ss: np.ndarray  # (n,)
    pose: np.ndarray  # (3,)
    J: np.ndarray  # (3, n)
    err: np.ndarray  # (3,) pose − reference
    d: np.ndarray  # (g,) [m]
    grad: np.ndarray  # (g, n) [m/rad]
    hess: np.ndarray  # (g, n, n) [m/rad²]
    dg: np.ndarray  # (n,) ∂g/∂θ of g = Σ 1/d
    H: np.ndarray  # (n, n) ∂²g/∂θ²
    adj: np.ndarray  # (3, 3) adjugate of J's first three columns
    N: np.ndarray  # (n, r) eq. 17
    dN: np.ndarray  # (n, n, r) ∂N/∂q_k, k first
    fc: np.ndarray  # (r,)
    Jx: np.ndarray  # (n, n) eq. 16
    dq: np.ndarray  # (n,)
    vec: np.ndarray  # (n,) scratch
    vec2: np.ndarray  # (n,) scratch
    rhs: np.ndarray  # (n,) scratch
    mat: np.ndarray  # (n, n + 1) scratch (elimination, equilibrated rows)


@compiled
def work(chain):
    """A :class:`Work` sized for ``chain``, zero-filled."""
    n = len(chain.lengths)
    g = len(chain.guard_links)
    r = n - 3
    return Work(np.zeros((n + 1, 2)), np.zeros(n), np.zeros(n), np.zeros(3), np.zeros((3, n)), np.zeros(3),
                np.zeros(g), np.zeros((g, n)), np.zeros((g, n, n)), np.zeros(n), np.zeros((n, n)),
                np.zeros((3, 3)), np.zeros((n, r)), np.zeros((n, n, r)), np.zeros(r), np.zeros((n, n)),
                np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros((n, n + 1)))


# --- kinematics -------------------------------------------------------------------------------------

@compiled
def forward_into(lengths, base, q, P, cs, ss, pose, J):
    """Joint positions, link directions, tool pose ``(x, y, φ)`` (φ unwrapped) and J at ``q``."""
    n = len(lengths)
    x, y, s = base[0], base[1], base[2]
    P[0, 0], P[0, 1] = x, y
    for i in range(n):
        s += q[i]
        c, sn = math.cos(s), math.sin(s)
        cs[i], ss[i] = c, sn
        x += lengths[i] * c
        y += lengths[i] * sn
        P[i + 1, 0], P[i + 1, 1] = x, y
    pose[0], pose[1], pose[2] = x, y, s
    for i in range(n):
        # The tip turns about joint i: velocity ⊥ to the lever arm tip − P_i.
        J[0, i] = P[i, 1] - y
        J[1, i] = x - P[i, 0]
        J[2, i] = 1.0


@compiled
def pose_error_into(pose, ref, err):
    """``pose − ref`` with the angle folded into [−π, π) (task.pose_error)."""
    err[0] = pose[0] - ref[0]
    err[1] = pose[1] - ref[1]
    err[2] = (pose[2] - ref[2] + math.pi) % (2.0 * math.pi) - math.pi


@compiled
def forward(chain, q):
    """Joints ``(n + 1, 2)`` [m], link cos and sin ``(n,)``, pose ``(3,)`` and J ``(3, n)`` at ``q``."""
    w = work(chain)
    forward_into(chain.lengths, chain.base, q, w.P, w.cs, w.ss, w.pose, w.J)
    return w.P, w.cs, w.ss, w.pose, w.J


# --- guarded distances --------------------------------------------------------------------------------

@compiled
def guard_set(chain):
    """The arrays the guard kernels take, (links, offsets, fixed, radius, start, end, centre): the Chain's
    guard_* and cap_* fields and the obstacle centre, to unpack once before a loop."""
    return (chain.guard_links, chain.guard_offsets, chain.fixed_guards, chain.guard_radius, chain.cap_start,
            chain.cap_end, chain.centre)


@compiled
def _offset(px, py, ux, uy, start, end, cx, cy):
    """Clipped offset along a link from joint ``(px, py)`` in direction ``(ux, uy)`` of its capsule axis
    point closest to ``(cx, cy)``, and whether the unclipped one lies strictly inside ``(start, end)``."""
    t0 = (cx - px) * ux + (cy - py) * uy
    return min(max(t0, start), end), start < t0 < end


@compiled
def guard_distances_into(links, offsets, fixed, radius, start, end, centre, P, cs, ss, d):
    """The guarded distances ``d`` ``(g,)`` [m] after :func:`forward_into`; returns their minimum."""
    cx, cy = centre[0], centre[1]
    low = np.inf
    for j in range(len(links)):
        b = links[j]
        t = offsets[j] if fixed else _offset(P[b, 0], P[b, 1], cs[b], ss[b], start[j], end[j], cx, cy)[0]
        d[j] = math.hypot(P[b, 0] + t * cs[b] - cx, P[b, 1] + t * ss[b] - cy) - radius[j]
        low = min(low, d[j])
    return low


@compiled
def guards_into(links, offsets, fixed, radius, start, end, centre, P, cs, ss, d, grad, hess, hessian):
    """Guarded distances ``d``, their gradient ``grad`` ``(g, n)`` and, if ``hessian``, ``hess`` ``(g, n, n)``
    after :func:`forward_into`; returns the smallest distance.

    Joint i moves guard j iff i ≤ its link b: ∂p/∂q_i = perp(p − P_i), ∂d/∂q_i = u · perp(p − P_i) with
    u the unit vector from the centre (in links mode the closest point may be held fixed: envelope
    theorem). Hessian: a fixed point (CCP, clipped capsule end) has ∂²p/∂q_i∂q_k = −(p − P_max(i,k));
    an interior closest point makes d = σ (c − P_b)·n_b − R, ∂²d/∂q_i∂q_k = σ cross(c − P_min(i,k), u_b).
    Rows and columns of joints beyond b are left as they are (zero in a fresh Work).
    """
    n = len(cs)
    cx, cy = centre[0], centre[1]
    low = np.inf
    for j in range(len(links)):
        b = links[j]
        ux, uy = cs[b], ss[b]
        t, interior = offsets[j], False
        if not fixed:
            t, interior = _offset(P[b, 0], P[b, 1], ux, uy, start[j], end[j], cx, cy)
        px, py = P[b, 0] + t * ux, P[b, 1] + t * uy
        rho = math.hypot(px - cx, py - cy)
        wx, wy = (px - cx) / rho, (py - cy) / rho
        d[j] = rho - radius[j]
        low = min(low, d[j])
        for i in range(n):
            grad[j, i] = (px - P[i, 0]) * wy - (py - P[i, 1]) * wx if i <= b else 0.0
        if not hessian:
            continue
        if interior:
            sigma = 1.0 if ux * (cy - P[b, 1]) - uy * (cx - P[b, 0]) > 0 else -1.0
            for i in range(b + 1):
                for k in range(b + 1):
                    m = min(i, k)
                    hess[j, i, k] = sigma * ((cx - P[m, 0]) * uy - (cy - P[m, 1]) * ux)
        else:
            for i in range(b + 1):
                for k in range(b + 1):
                    m = max(i, k)
                    aa = (px - P[i, 0]) * (px - P[k, 0]) + (py - P[i, 1]) * (py - P[k, 1])
                    aw = (px - P[m, 0]) * wx + (py - P[m, 1]) * wy
                    hess[j, i, k] = (aa - grad[j, i] * grad[j, k]) / rho - aw
    return low


@compiled
def tool_distance(start, end, radius, centre, P, cs, ss):
    """Surface distance [m] of the tool capsule (the last link, segment ``[start, end]`` along it,
    ``radius`` its radius plus the obstacle's) to the obstacle, after :func:`forward_into`."""
    b = len(cs) - 1
    t = _offset(P[b, 0], P[b, 1], cs[b], ss[b], start, end, centre[0], centre[1])[0]
    return math.hypot(P[b, 0] + t * cs[b] - centre[0], P[b, 1] + t * ss[b] - centre[1]) - radius


@compiled
def guards(chain, q, hessian):
    """Guarded distances ``(g,)`` [m], gradient ``(g, n)`` and Hessian ``(g, n, n)`` (zeros unless
    ``hessian``) at ``q``, and the tool capsule's distance [m]."""
    w = work(chain)
    forward_into(chain.lengths, chain.base, q, w.P, w.cs, w.ss, w.pose, w.J)
    guards_into(*guard_set(chain), w.P, w.cs, w.ss, w.d, w.grad, w.hess, hessian)
    return w.d, w.grad, w.hess, tool_distance(chain.tool_start, chain.tool_end, chain.tool_radius, chain.centre,
                                              w.P, w.cs, w.ss)


@compiled
def objective_into(links, d, grad, hess, dg, H, hessian):
    """g = Σ 1/d over the guards [1/m], ``dg`` = ∂g/∂θ ``(n,)`` and, if ``hessian``, ``H`` = ∂²g/∂θ²
    ``(n, n)`` (∂²(1/d) = 2 ∇d ∇dᵀ / d³ − ∇²d / d²), after :func:`guards_into`."""
    n = len(dg)
    for i in range(n):
        dg[i] = 0.0
        for k in range(n):
            H[i, k] = 0.0
    total = 0.0
    for j in range(len(d)):
        m = links[j] + 1  # joints 0..b move guard j
        inv2 = 1.0 / (d[j] * d[j])
        two3 = 2.0 * inv2 / d[j]
        total += 1.0 / d[j]
        for i in range(m):
            dg[i] -= inv2 * grad[j, i]
        if hessian:
            for i in range(m):
                for k in range(m):
                    H[i, k] += two3 * grad[j, i] * grad[j, k] - inv2 * hess[j, i, k]
    return total


@compiled
def objective(chain, q):
    """g = Σ 1/d [1/m], ∂g/∂θ ``(n,)`` and ∂²g/∂θ² ``(n, n)`` at ``q``."""
    d, grad, hess, _ = guards(chain, q, True)
    n = len(q)
    dg, H = np.empty(n), np.empty((n, n))
    return objective_into(chain.guard_links, d, grad, hess, dg, H, True), dg, H


@compiled
def axpy(a, x, y):
    """``y += a·x`` in place (an array expression would allocate a temporary)."""
    for i in range(len(y)):
        y[i] += a * x[i]


# --- Jacobian algebra ---------------------------------------------------------------------------------

@compiled
def pinv_apply_into(J, v, damping, out):
    """``out = Jᵀ (J Jᵀ + damping·I)⁻¹ v`` for a 3-row J: ``J⁺ v`` (eq. 5) when damping is 0, by
    Cramer's rule on the symmetric 3 × 3 ``J Jᵀ``."""
    n = J.shape[1]
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    for i in range(n):
        a, b, c = J[0, i], J[1, i], J[2, i]
        m00 += a * a
        m01 += a * b
        m02 += a * c
        m11 += b * b
        m12 += b * c
        m22 += c * c
    m00 += damping
    m11 += damping
    m22 += damping
    c00, c01, c02 = m11 * m22 - m12 * m12, m02 * m12 - m01 * m22, m01 * m12 - m02 * m11
    c11, c12, c22 = m00 * m22 - m02 * m02, m01 * m02 - m00 * m12, m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    y0 = (c00 * v[0] + c01 * v[1] + c02 * v[2]) / det
    y1 = (c01 * v[0] + c11 * v[1] + c12 * v[2]) / det
    y2 = (c02 * v[0] + c12 * v[1] + c22 * v[2]) / det
    for i in range(n):
        out[i] = J[0, i] * y0 + J[1, i] * y1 + J[2, i] * y2


@compiled
def pinv_apply(J, v):
    """``J⁺ v`` ``(n,)`` for a full-row-rank 3-row J ``(3, n)``, ``v`` ``(3,)``."""
    out = np.empty(J.shape[1])
    pinv_apply_into(J, v, 0.0, out)
    return out


@compiled
def gpm_step_into(J, dx, z, max_null_step, out, scratch):
    """Eq. 8: ``out = J⁺ dx + (I − J⁺J) z`` [rad]; ``dx`` ``(3,)`` pose change, ``z`` ``(n,)`` [rad].

    The null-space term is scaled down (direction kept) to move no joint more than ``max_null_step``.
    ``scratch`` ``(n,)`` is overwritten.
    """
    n = len(z)
    # J z into the first three entries of out, then J⁺(J z) into scratch.
    for row in range(3):
        acc = 0.0
        for i in range(n):
            acc += J[row, i] * z[i]
        out[row] = acc
    pinv_apply_into(J, out, 0.0, scratch)
    size = 0.0
    for i in range(n):
        scratch[i] = z[i] - scratch[i]
        size = max(size, abs(scratch[i]))
    scale = max_null_step / size if size > max_null_step else 1.0
    pinv_apply_into(J, dx, 0.0, out)
    for i in range(n):
        out[i] += scale * scratch[i]


@compiled
def gpm_step(J, dx, z, max_null_step):
    """Eq. 8 (see :func:`gpm_step_into`), ``(n,)`` [rad]."""
    out, scratch = np.empty(len(z)), np.empty(len(z))
    gpm_step_into(J, dx, z, max_null_step, out, scratch)
    return out


@compiled
def _cross_row(out, row, a0, a1, a2, b0, b1, b2):
    out[row, 0] = a1 * b2 - a2 * b1
    out[row, 1] = a2 * b0 - a0 * b2
    out[row, 2] = a0 * b1 - a1 * b0


@compiled
def null_basis_into(J, adj, N):
    """Eq. 17 for m = 3: ``N = det(J_a) [J_a⁻¹ J_b; −I_r]`` = ``[adj(J_a) J_b; −det(J_a) I_r]`` ``(n, r)``,
    J = (J_a J_b), J_a its first 3 columns; ``adj`` (3, 3) receives adj(J_a). Returns det(J_a).

    Written with the adjugate (rows b×c, c×a, a×b of J_a's columns a, b, c), N is a polynomial in J:
    smooth everywhere, and zero (not undefined) where J_a is singular.
    """
    n = J.shape[1]
    _cross_row(adj, 0, J[0, 1], J[1, 1], J[2, 1], J[0, 2], J[1, 2], J[2, 2])
    _cross_row(adj, 1, J[0, 2], J[1, 2], J[2, 2], J[0, 0], J[1, 0], J[2, 0])
    _cross_row(adj, 2, J[0, 0], J[1, 0], J[2, 0], J[0, 1], J[1, 1], J[2, 1])
    det = adj[0, 0] * J[0, 0] + adj[0, 1] * J[1, 0] + adj[0, 2] * J[2, 0]
    for jj in range(n - 3):
        for i in range(3, n):
            N[i, jj] = 0.0
        for i in range(3):
            N[i, jj] = adj[i, 0] * J[0, 3 + jj] + adj[i, 1] * J[1, 3 + jj] + adj[i, 2] * J[2, 3 + jj]
        N[3 + jj, jj] = -det
    return det


@compiled
def null_basis(J):
    """Eq. 17 (see :func:`null_basis_into`) for a 3-row ``J`` ``(3, n)``: ``(n, n − 3)``, J N = 0."""
    N = np.empty((J.shape[1], J.shape[1] - 3))
    null_basis_into(J, np.empty((3, 3)), N)
    return N


@compiled
def null_basis_derivative_into(J, P, adj, dN):
    """∂N/∂q_k of eq. 17 for a planar chain, ``dN`` ``(n, n, r)`` (k first), after :func:`null_basis_into`.

    ∂J/∂q_k has column j = (−lever_max(j,k), 0), lever_m = tip − P_m: column j's lever arm turns
    about joint max(j, k). Then d(b×c) = db×c + b×dc, … and d det = Σ_i adj_i · dcol_i (Jacobi).
    """
    n = J.shape[1]
    tx, ty = P[n, 0], P[n, 1]
    a0, a1, a2 = J[0, 0], J[1, 0], J[2, 0]
    b0, b1, b2 = J[0, 1], J[1, 1], J[2, 1]
    c0, c1, c2 = J[0, 2], J[1, 2], J[2, 2]
    for k in range(n):
        m1, m2 = max(1, k), max(2, k)
        da0, da1 = P[k, 0] - tx, P[k, 1] - ty
        db0, db1 = P[m1, 0] - tx, P[m1, 1] - ty
        dc0, dc1 = P[m2, 0] - tx, P[m2, 1] - ty
        # d(b×c) = db×c + b×dc with db = (db0, db1, 0), and cyclically: rows of d adj.
        e00, e01, e02 = db1 * c2 - b2 * dc1, -db0 * c2 + b2 * dc0, db0 * c1 - db1 * c0 + b0 * dc1 - b1 * dc0
        e10, e11, e12 = dc1 * a2 - c2 * da1, -dc0 * a2 + c2 * da0, dc0 * a1 - dc1 * a0 + c0 * da1 - c1 * da0
        e20, e21, e22 = da1 * b2 - a2 * db1, -da0 * b2 + a2 * db0, da0 * b1 - da1 * b0 + a0 * db1 - a1 * db0
        ddet = (adj[0, 0] * da0 + adj[0, 1] * da1 + adj[1, 0] * db0 + adj[1, 1] * db1
                + adj[2, 0] * dc0 + adj[2, 1] * dc1)
        for jj in range(n - 3):
            col = 3 + jj
            m = max(col, k)
            dj0, dj1 = P[m, 0] - tx, P[m, 1] - ty
            x0, x1, x2 = J[0, col], J[1, col], J[2, col]
            dN[k, 0, jj] = e00 * x0 + e01 * x1 + e02 * x2 + adj[0, 0] * dj0 + adj[0, 1] * dj1
            dN[k, 1, jj] = e10 * x0 + e11 * x1 + e12 * x2 + adj[1, 0] * dj0 + adj[1, 1] * dj1
            dN[k, 2, jj] = e20 * x0 + e21 * x1 + e22 * x2 + adj[2, 0] * dj0 + adj[2, 1] * dj1
            for ii in range(n - 3):
                dN[k, 3 + ii, jj] = -ddet if ii == jj else 0.0


@compiled
def null_basis_derivative(J, P):
    """∂N/∂q_k ``(n, n, r)`` (k first) of the planar chain with pose Jacobian J and joints P."""
    n = J.shape[1]
    adj, N, dN = np.empty((3, 3)), np.empty((n, n - 3)), np.empty((n, n, n - 3))
    null_basis_into(J, adj, N)
    null_basis_derivative_into(J, P, adj, dN)
    return dN


# extended_into runs once per iteration of the EJM loops: it takes these blocks inline (the same
# functions, compiled into its body), which saves ~40 % of its time against five calls.
_inline = njit(cache=True, error_model="numpy", inline="always")
_forward_inline = _inline(forward_into.py_func)
_guards_inline = _inline(guards_into.py_func)
_objective_inline = _inline(objective_into.py_func)
_null_basis_inline = _inline(null_basis_into.py_func)
_null_basis_derivative_inline = _inline(null_basis_derivative_into.py_func)


@compiled
def extended_into(lengths, base, links, offsets, fixed, radius, start, end, centre, q,
                  P, cs, ss, pose, J, d, grad, hess, dg, H, adj, N, dN, fc, Jx):
    """Everything of eq. 15–17 at ``q``: pose, J, guards, g = Σ 1/d, N, f_c = Nᵀ ∂g/∂θ ``fc`` ``(r,)`` and
    J_ext = [J; ∂f_c/∂θ] ``Jx`` ``(n, n)`` (eq. 16), ∂(Nᵀ ∇g)/∂θ_k = (∂N/∂θ_k)ᵀ ∇g + Nᵀ ∇²g e_k.
    Returns the smallest guarded distance (g, f_c and J_ext are meaningless when it is ≤ 0)."""
    n = len(q)
    _forward_inline(lengths, base, q, P, cs, ss, pose, J)
    low = _guards_inline(links, offsets, fixed, radius, start, end, centre, P, cs, ss, d, grad, hess, True)
    _objective_inline(links, d, grad, hess, dg, H, True)
    _null_basis_inline(J, adj, N)
    _null_basis_derivative_inline(J, P, adj, dN)
    for i in range(3):
        for k in range(n):
            Jx[i, k] = J[i, k]
    for jj in range(n - 3):
        acc = 0.0
        for i in range(n):
            acc += N[i, jj] * dg[i]
        fc[jj] = acc
        for k in range(n):
            acc = 0.0
            for i in range(n):
                acc += dN[k, i, jj] * dg[i] + N[i, jj] * H[i, k]
            Jx[3 + jj, k] = acc
    return low


@compiled
def extended_system(chain, q):
    """Pose ``(3,)``, J ``(3, n)``, distances ``(g,)``, N ``(n, r)``, f_c ``(r,)`` and J_ext ``(n, n)`` at ``q``."""
    w = work(chain)
    extended_into(chain.lengths, chain.base, *guard_set(chain), q,
                  w.P, w.cs, w.ss, w.pose, w.J, w.d, w.grad, w.hess, w.dg, w.H, w.adj, w.N, w.dN, w.fc, w.Jx)
    return w.pose, w.J, w.d, w.N, w.fc, w.Jx


@compiled
def transpose_step_into(A, e, rows, out, scratch):
    """One transpose-Jacobian step ``out = α Âᵀ ê`` for ``A δθ ≈ e`` (eq. 19 with eq. 18's K eliminated)
    on the first ``rows`` rows of ``A`` ``(≥ rows, n)``; ``scratch`` ``(≥ rows, n + 1)`` is overwritten.

    Rows are equilibrated (``Â = D A``, ``ê = D e``, ``D = diag(1/‖A_i‖)``): each scaled residual is the
    first-order joint distance [rad] to that row's level set, so the step does not depend on the units
    of any row. ``α = ⟨ê, ÂÂᵀê⟩ / ‖ÂÂᵀê‖²`` minimises ``‖ê − α ÂÂᵀê‖`` (Buss, "Introduction to inverse
    kinematics with Jacobian transpose, pseudoinverse and damped least squares methods", §4).
    Zero rows are left out; the step is zero where ``Âᵀê = 0``.
    """
    n = A.shape[1]
    used = 0
    for i in range(rows):
        acc = 0.0
        for c in range(n):
            acc += A[i, c] * A[i, c]
        if acc > 0.0:
            size = math.sqrt(acc)
            for c in range(n):
                scratch[used, c] = A[i, c] / size
            scratch[used, n] = e[i] / size
            used += 1
    for c in range(n):
        acc = 0.0
        for i in range(used):
            acc += scratch[i, c] * scratch[i, n]
        out[c] = acc
    num = den = 0.0
    for i in range(used):
        acc = 0.0
        for c in range(n):
            acc += scratch[i, c] * out[c]
        num += scratch[i, n] * acc
        den += acc * acc
    alpha = num / den if den > 0.0 else 0.0
    for c in range(n):
        out[c] *= alpha


@compiled
def transpose_step(A, e, rows):
    """Eq. 19's step (see :func:`transpose_step_into`), ``(n,)``."""
    out = np.empty(A.shape[1])
    transpose_step_into(A, e, rows, out, np.empty((rows, A.shape[1] + 1)))
    return out


@compiled
def solve_into(A, b, out, scratch):
    """``out = A⁻¹ b`` for a small square A by Gaussian elimination with partial pivoting; False
    (``out`` undefined) where A is singular. ``scratch`` ``(≥ n, ≥ n + 1)`` is overwritten."""
    n = len(b)
    M = scratch
    for i in range(n):
        for k in range(n):
            M[i, k] = A[i, k]
        M[i, n] = b[i]
    for col in range(n):
        piv = col
        for i in range(col + 1, n):
            if abs(M[i, col]) > abs(M[piv, col]):
                piv = i
        if M[piv, col] == 0.0:
            return False
        if piv != col:
            for k in range(col, n + 1):
                M[col, k], M[piv, k] = M[piv, k], M[col, k]
        for i in range(col + 1, n):
            f = M[i, col] / M[col, col]
            if f != 0.0:
                for k in range(col, n + 1):
                    M[i, k] -= f * M[col, k]
    for i in range(n - 1, -1, -1):
        acc = M[i, n]
        for k in range(i + 1, n):
            acc -= M[i, k] * out[k]
        out[i] = acc / M[i, i]
    return True


@compiled
def solve(A, b):
    """``(A⁻¹ b, True)``, or ``(undefined, False)`` where A ``(n, n)`` is singular."""
    n = len(b)
    out = np.empty(n)
    ok = solve_into(A, b, out, np.empty((n, n + 1)))
    return out, ok


# --- a population (GA) --------------------------------------------------------------------------------

@compiled
def population_scores(chain, x, centre, ref, tol, d0, tool_min):
    """Fitness Σ|x − centre| ``(P,)`` [rad] (eq. 22) and constraints g ≤ 0 ``(P, 5)`` (eq. 23) of every row
    of ``x`` ``(P, n)``: |pose − ref| − tol (3), d0 − smallest guarded distance, tool_min − tool distance."""
    pop, n = x.shape
    lengths, base = chain.lengths, chain.base
    links, offsets, fixed, radius, start, end, c = guard_set(chain)
    P, cs, ss, pose, J, err, d = np.empty((n + 1, 2)), np.empty(n), np.empty(n), np.empty(3), np.empty((3, n)), \
        np.empty(3), np.empty(len(links))
    fit, g = np.empty(pop), np.empty((pop, 5))
    for p in range(pop):
        forward_into(lengths, base, x[p], P, cs, ss, pose, J)
        pose_error_into(pose, ref, err)
        for k in range(3):
            g[p, k] = abs(err[k]) - tol[k]
        g[p, 3] = d0 - guard_distances_into(links, offsets, fixed, radius, start, end, c, P, cs, ss, d)
        g[p, 4] = tool_min - tool_distance(chain.tool_start, chain.tool_end, chain.tool_radius, c, P, cs, ss)
        acc = 0.0
        for i in range(n):
            acc += abs(x[p, i] - centre[i])
        fit[p] = acc
    return fit, g


@compiled
def repair_into(chain, x, ref, iterations, damping):
    """Gauss–Newton toward the pose ``ref``: each row of ``x`` ``(P, n)`` ← x − Jᵀ(JJᵀ + damping·I)⁻¹ e,
    ``iterations`` times, in place (the damping keeps J Jᵀ invertible where the arm is stretched out)."""
    pop, n = x.shape
    lengths, base = chain.lengths, chain.base
    P, cs, ss, pose, J, err, dq = np.empty((n + 1, 2)), np.empty(n), np.empty(n), np.empty(3), np.empty((3, n)), \
        np.empty(3), np.empty(n)
    for p in range(pop):
        row = x[p]
        for _ in range(iterations):
            forward_into(lengths, base, row, P, cs, ss, pose, J)
            pose_error_into(pose, ref, err)
            pinv_apply_into(J, err, damping, dq)
            axpy(-1.0, dq, row)


# --- The optimum: the self-motion curve of a 4R arm and the requirement's margin ------------------------
# One configuration at a time, mirroring selfmotion.configurations / selfmotion.holding (the numpy
# reference). ``geometry`` = (l1 … l4, base x, y [m], base yaw [rad], obstacle centre x, y, radius [m]);
# ``wrist`` = (the step's wrist point relative to the base [m], tool angle φ [rad]).

_TWO_PI = 2.0 * math.pi


@compiled
def wrap_angle(a):
    """An angle folded into [−π, π] [rad] (floor rather than Python's %, which costs 5× as much here)."""
    a += math.pi
    return a - _TWO_PI * math.floor(a / _TWO_PI) - math.pi


@compiled
def selfmotion_configuration(geometry, wrist, theta1, elbow, out):
    """selfmotion.configurations for one θ1 and branch at a step's ``wrist`` : writes θ
    wrapped to [−π, π) into ``out (4,)``; False if the pose is out of reach there."""
    l1, l2, l3 = geometry[0], geometry[1], geometry[2]
    rx, ry, phi = wrist[0], wrist[1], wrist[2]
    s1 = geometry[6] + theta1
    dx = rx - l1 * math.cos(s1)
    dy = ry - l1 * math.sin(s1)
    cos3 = (dx * dx + dy * dy - l2 * l2 - l3 * l3) / (2.0 * l2 * l3)
    if not abs(cos3) <= 1.0:
        return False
    q3 = elbow * math.acos(cos3)
    # s2 = atan2(dy, dx) − atan2(l3 sin q3, l2 + l3 cos q3) as one atan2; sin q3 = ±√((1 − c)(1 + c)).
    a, b = l2 + l3 * cos3, l3 * elbow * math.sqrt((1.0 - cos3) * (1.0 + cos3))
    s2 = math.atan2(dy * a - dx * b, dx * a + dy * b)
    out[0] = wrap_angle(theta1)
    out[1] = wrap_angle(s2 - s1)
    out[2] = q3  # in [−π, π] already
    out[3] = wrap_angle(phi - (s2 + q3))
    return True


@compiled
def requirement_margin(geometry, ccp_links, ccp_offsets, ccp_need, caps, link_need, q):
    """The requirement's margin [m] at ``q (4,)``: the least of (CCP distance − ``ccp_need``) over the CCPs
    (``ccp_links``, ``ccp_offsets``; none in links mode) and of (capsule surface distance − ``link_need``)
    over links 1..n−1 (``caps`` ``(3, n − 1)``: segment start, end and radius [m]); ≥ 0 where it holds."""
    cx, cy, radius = geometry[7], geometry[8], geometry[9]
    x, y, s = geometry[4], geometry[5], geometry[6]
    out = math.inf
    for i in range(4):  # link i from joint (x, y) along (c, sn)
        s += q[i]
        c, sn = math.cos(s), math.sin(s)
        for j in range(len(ccp_links)):
            if ccp_links[j] == i:
                out = min(out, math.hypot(x + ccp_offsets[j] * c - cx, y + ccp_offsets[j] * sn - cy)
                          - radius - ccp_need)
        if i < caps.shape[1]:
            t = _offset(x, y, c, sn, caps[0, i], caps[1, i], cx, cy)[0]
            out = min(out, math.hypot(x + t * c - cx, y + t * sn - cy) - caps[2, i] - radius - link_need)
        x += geometry[i] * c
        y += geometry[i] * sn
    return out


@compiled
def requirement_margins(geometry, ccp_links, ccp_offsets, ccp_need, caps, link_need, q):
    """:func:`requirement_margin` of every row of ``q (P, 4)``, ``(P,)`` [m]."""
    out = np.empty(len(q))
    for p in range(len(q)):
        out[p] = requirement_margin(geometry, ccp_links, ccp_offsets, ccp_need, caps, link_need, q[p])
    return out


@compiled
def circle_angles(ax, ay, radius_a, radius_b):
    """selfmotion._circle_angles: whether circle A meets circle B (centred (ax, ay) from A's centre), and
    the directions of the two meets from A's centre."""
    dist = math.sqrt(ax * ax + ay * ay)
    cos_a = (radius_a * radius_a + dist * dist - radius_b * radius_b) / (2.0 * radius_a * dist)
    if not abs(cos_a) <= 1.0:
        return False, 0.0, 0.0
    half = math.acos(cos_a)
    base = math.atan2(ay, ax)
    return True, base + half, base - half


@compiled
def angle_within(theta1, near, limit):
    """Whether θ1 is within ``limit`` of the wrapped angle ``near`` the shorter way round."""
    d = abs(wrap_angle(theta1) - near)
    return min(d, _TWO_PI - d) <= limit


@compiled
def selfmotion_holding(geometry, wrist, joint, value, near, limit, theta1, elbow):
    """selfmotion.holding for one value at a step's ``wrist`` , keeping only the points
    whose θ1 is within ``limit`` of ``near`` (the others cannot be a step's move): θ1 and elbow of the
    (up to 2) curve points whose joint ``joint`` is ``value`` into ``theta1, elbow (2,)``; returns how
    many there are."""
    l1, l2, l3 = geometry[0], geometry[1], geometry[2]
    wx, wy, phi = wrist[0], wrist[1], wrist[2]
    yaw = geometry[6]
    if joint == 0:
        if not angle_within(value, near, limit):
            return 0
        theta1[0], theta1[1] = value, value
        elbow[0], elbow[1] = 1.0, -1.0
        return 2
    count = 0
    if joint == 2:  # the elbow fixes the distance from joint 2 to the wrist
        reach = math.sqrt(l2 * l2 + l3 * l3 + 2.0 * l2 * l3 * math.cos(value))
        ok, a0, a1 = circle_angles(wx, wy, l1, reach)
        if not ok:
            return 0
        e = 1.0 if math.sin(value) >= 0.0 else -1.0
        for m in range(2):
            t1 = (a0 if m == 0 else a1) - yaw
            if angle_within(t1, near, limit):
                theta1[count], elbow[count] = t1, e
                count += 1
        return count
    if joint == 1:  # θ2 fixes the triangle base - joint 2 - joint 3
        ux, uy = l1 + l2 * math.cos(value), l2 * math.sin(value)
        radius = math.sqrt(ux * ux + uy * uy)
        ok, a0, a1 = circle_angles(wx, wy, radius, l3)
        if not ok:
            return 0
        turn = math.atan2(uy, ux)
        for m in range(2):
            a = a0 if m == 0 else a1
            s1 = a - turn
            if not angle_within(s1 - yaw, near, limit):
                continue
            s3 = math.atan2(wy - radius * math.sin(a), wx - radius * math.cos(a))
            q3 = (s3 - (s1 + value) + math.pi) % _TWO_PI - math.pi
            theta1[count], elbow[count] = s1 - yaw, 1.0 if q3 >= 0.0 else -1.0
            count += 1
        return count
    # joint 3: θ4 fixes link 3's direction, hence joint 3
    s3 = phi - value
    p3x, p3y = wx - l3 * math.cos(s3), wy - l3 * math.sin(s3)
    ok, a0, a1 = circle_angles(p3x, p3y, l1, l2)
    if not ok:
        return 0
    for m in range(2):
        a = a0 if m == 0 else a1
        if not angle_within(a - yaw, near, limit):
            continue
        s2 = math.atan2(p3y - l1 * math.sin(a), p3x - l1 * math.cos(a))
        q3 = (s3 - s2 + math.pi) % _TWO_PI - math.pi
        theta1[count], elbow[count] = a - yaw, 1.0 if q3 >= 0.0 else -1.0
        count += 1
    return count
