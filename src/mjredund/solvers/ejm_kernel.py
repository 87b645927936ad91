"""ejm._transpose_correct (one reference of EJM's transpose path) compiled by numba, float for float.

Every function mirrors one of linalg's ``*_small`` functions (or ejm's helper of the same name) in the
same floating-point operations in the same order: no fastmath (so no reassociation, no FMA
contraction), sums from 0.0 left to right as Python 3.11's ``sum``, ``min``/``max`` with Python's
tie rules, ``%`` with Python's semantics (numba's), and :func:`_hypot` a port of CPython's
``math.hypot`` (libm's ``hypot`` differs from it in the last bit for ~0.5 % of inputs). So the
compiled path returns the Python path's joint references to the last bit (tests/test_ejm_kernel.py);
the transpose iteration is chaotic, so anything less would move the totals.
Arrays: ``lengths`` ``(n,)`` [m]; ``frame`` = (base x, base y [m], base yaw [rad], centre x, centre y [m]);
``guard_links`` ``(g,)`` int; ``guard_offsets`` ``(g,)`` [m] (ccp mode) or empty (links mode);
``guard_radius``, ``cap_start``, ``cap_end`` ``(g,)`` [m] (linalg.Chain's fields).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def chain_arrays(chain) -> tuple:
    """linalg.Chain as the kernel's arrays: (lengths, frame, guard_links, guard_offsets, guard_radius,
    cap_start, cap_end)."""
    frame = np.array([chain.base[0], chain.base[1], chain.base_yaw, chain.centre[0], chain.centre[1]], float)
    offsets = np.empty(0) if chain.guard_offsets is None else np.asarray(chain.guard_offsets, float)
    return (np.ascontiguousarray(chain.lengths, float), frame, np.asarray(chain.guard_links, np.int64),
            offsets, np.asarray(chain.guard_radius, float), np.asarray(chain.cap_start, float),
            np.asarray(chain.cap_end, float))


@njit(cache=True)
def _two_product(x, y):
    """Dekker's error-free product: hi + lo = x·y exactly (CPython's dl_mul, with or without fma)."""
    gx = x * 134217729.0  # 2**27 + 1
    hx = gx - (gx - x)
    tx = x - hx
    gy = y * 134217729.0
    hy = gy - (gy - y)
    ty = y - hy
    z = x * y
    return z, (((hx * hy - z) + hx * ty) + tx * hy) + tx * ty


@njit(cache=True)
def _hypot(x, y):
    """CPython's ``math.hypot(x, y)`` for finite x, y (Modules/mathmodule.c, vector_norm): scaled,
    exact squares, compensated sum, corrected square root."""
    x, y = abs(x), abs(y)
    big = y if y > x else x
    if big == 0.0:
        return big
    scale = math.ldexp(1.0, -math.frexp(big)[1])
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (x, y):
        hi, lo = _two_product(v * scale, v * scale)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi, lo = _two_product(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    h += (csum - 1.0 + (frac1 + frac2)) / (2.0 * h)
    return h / scale


@njit(cache=True)
def _forward(lengths, frame, q):
    """linalg.forward_small: joint x, y ``(n + 1,)``, link cos, sin ``(n,)``, pose ``(3,)``, J ``(3, n)``."""
    n = len(lengths)
    xs, ys, cs, ss = np.empty(n + 1), np.empty(n + 1), np.empty(n), np.empty(n)
    x, y, s = frame[0], frame[1], frame[2]
    xs[0], ys[0] = x, y
    for i in range(n):
        s += q[i]
        c, sn = math.cos(s), math.sin(s)
        cs[i], ss[i] = c, sn
        x += lengths[i] * c
        y += lengths[i] * sn
        xs[i + 1], ys[i + 1] = x, y
    J = np.empty((3, n))
    for i in range(n):
        J[0, i] = ys[i] - y
        J[1, i] = x - xs[i]
        J[2, i] = 1.0
    return xs, ys, cs, ss, np.array([x, y, s]), J


@njit(cache=True)
def _objective(frame, guard_links, guard_offsets, guard_radius, cap_start, cap_end, xs, ys, cs, ss):
    """linalg.objective_small: distances ``(g,)``, ∂g/∂θ ``(n,)``, ∂²g/∂θ² ``(n, n)`` of g = Σ 1/d."""
    n = len(cs)
    cx, cy = frame[3], frame[4]
    g = len(guard_links)
    dist, dg, H = np.empty(g), np.zeros(n), np.zeros((n, n))
    ax, ay, gr, aux = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for j in range(g):
        b = guard_links[j]
        ux, uy = cs[b], ss[b]
        interior = False
        if len(guard_offsets) == 0:
            t0 = (cx - xs[b]) * ux + (cy - ys[b]) * uy
            t = t0  # min(max(t0, start), end), Python's tie rules
            if cap_start[j] > t:
                t = cap_start[j]
            if cap_end[j] < t:
                t = cap_end[j]
            interior = cap_start[j] < t0 and t0 < cap_end[j]
        else:
            t = guard_offsets[j]
        px, py = xs[b] + t * ux, ys[b] + t * uy
        rho = _hypot(px - cx, py - cy)
        wx, wy = (px - cx) / rho, (py - cy) / rho
        d = rho - guard_radius[j]
        dist[j] = d
        m = b + 1  # joints 0..b move this guard
        for i in range(m):
            ax[i] = px - xs[i]
            ay[i] = py - ys[i]
            gr[i] = ax[i] * wy - ay[i] * wx
        inv2 = 1.0 / (d * d)
        two3 = 2.0 * inv2 / d
        for i in range(m):
            dg[i] -= inv2 * gr[i]
        if interior:
            sigma = 1.0 if ux * (cy - ys[b]) - uy * (cx - xs[b]) > 0 else -1.0
            for i in range(m):  # cross(c − P_l, u_b) for l = min(i, k)
                aux[i] = sigma * ((cx - xs[i]) * uy - (cy - ys[i]) * ux)
            for i in range(m):
                for k in range(m):
                    H[i, k] += two3 * gr[i] * gr[k] - inv2 * aux[min(i, k)]
        else:
            for i in range(m):
                aux[i] = ax[i] * wx + ay[i] * wy
            for i in range(m):
                for k in range(m):
                    hd = (ax[i] * ax[k] + ay[i] * ay[k] - gr[i] * gr[k]) / rho - aux[max(i, k)]
                    H[i, k] += two3 * gr[i] * gr[k] - inv2 * hd
    return dist, dg, H


@njit(cache=True)
def _extended(lengths, frame, guard_links, guard_offsets, guard_radius, cap_start, cap_end, q):
    """linalg.extended_system_small: pose ``(3,)``, distances ``(g,)``, f_c ``(r,)``, J_ext ``(n, n)``."""
    n = len(lengths)
    r = n - 3
    xs, ys, cs, ss, pose, J = _forward(lengths, frame, q)
    dist, dg, H = _objective(frame, guard_links, guard_offsets, guard_radius, cap_start, cap_end, xs, ys, cs, ss)
    a0, a1, a2 = J[0, 0], J[1, 0], J[2, 0]
    b0, b1, b2 = J[0, 1], J[1, 1], J[2, 1]
    c0, c1, c2 = J[0, 2], J[1, 2], J[2, 2]
    adj = np.empty((3, 3))  # rows b×c, c×a, a×b
    adj[0, 0], adj[0, 1], adj[0, 2] = b1 * c2 - b2 * c1, b2 * c0 - b0 * c2, b0 * c1 - b1 * c0
    adj[1, 0], adj[1, 1], adj[1, 2] = c1 * a2 - c2 * a1, c2 * a0 - c0 * a2, c0 * a1 - c1 * a0
    adj[2, 0], adj[2, 1], adj[2, 2] = a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0
    det = adj[0, 0] * a0 + adj[0, 1] * a1 + adj[0, 2] * a2
    N = np.zeros((n, r))
    for i in range(3):
        for jj in range(r):
            acc = 0.0
            for x in range(3):
                acc += adj[i, x] * J[x, 3 + jj]
            N[i, jj] = acc
    for ii in range(r):
        N[3 + ii, ii] = -det
    fc = np.empty(r)
    for jj in range(r):
        acc = 0.0
        for i in range(n):
            acc += N[i, jj] * dg[i]
        fc[jj] = acc
    lx, ly = np.empty(n), np.empty(n)
    for i in range(n):
        lx[i] = xs[n] - xs[i]
        ly[i] = ys[n] - ys[i]
    wsum = np.empty(r * n)
    for jj in range(r):
        for k in range(n):
            acc = 0.0
            for i in range(n):
                acc += N[i, jj] * H[i, k]
            wsum[jj * n + k] = acc
    Jx = np.zeros((n, n))
    Jx[:3] = J
    g0, g1, g2 = dg[0], dg[1], dg[2]
    for k in range(n):
        da0, da1 = -lx[k], -ly[k]
        if k >= 1:
            db0, db1 = -lx[k], -ly[k]
        else:
            db0, db1 = -lx[1], -ly[1]
        if k >= 2:
            dc0, dc1 = -lx[k], -ly[k]
        else:
            dc0, dc1 = -lx[2], -ly[2]
        r00, r01, r02 = db1 - dc1, dc0 - db0, db0 * c1 - db1 * c0 + b0 * dc1 - b1 * dc0
        r10, r11, r12 = dc1 - da1, da0 - dc0, dc0 * a1 - dc1 * a0 + c0 * da1 - c1 * da0
        r20, r21, r22 = da1 - db1, db0 - da0, da0 * b1 - da1 * b0 + a0 * db1 - a1 * db0
        ddet = (adj[0, 0] * da0 + adj[0, 1] * da1 + adj[1, 0] * db0 + adj[1, 1] * db1
                + adj[2, 0] * dc0 + adj[2, 1] * dc1)
        for jj in range(r):
            col = 3 + jj
            bj0, bj1 = J[0, col], J[1, col]
            m = max(col, k)
            dbj0, dbj1 = -lx[m], -ly[m]
            t0 = r00 * bj0 + r01 * bj1 + r02 + adj[0, 0] * dbj0 + adj[0, 1] * dbj1
            t1 = r10 * bj0 + r11 * bj1 + r12 + adj[1, 0] * dbj0 + adj[1, 1] * dbj1
            t2 = r20 * bj0 + r21 * bj1 + r22 + adj[2, 0] * dbj0 + adj[2, 1] * dbj1
            Jx[col, k] = g0 * t0 + g1 * t1 + g2 * t2 - ddet * dg[col] + wsum[jj * n + k]
    return pose, dist, fc, Jx


@njit(cache=True)
def _pose_error(pose, ref):
    """ejm._pose_error: ``x − x_d`` with the angle wrapped."""
    return np.array([pose[0] - ref[0], pose[1] - ref[1], (pose[2] - ref[2] + math.pi) % (2 * math.pi) - math.pi])


@njit(cache=True)
def _transpose_step(A, e, rows):
    """linalg.transpose_step_small: ``α Âᵀ ê`` on the first ``rows`` rows, equilibrated."""
    n = A.shape[1]
    Ah, eh = np.empty((rows, n)), np.empty(rows)
    used = 0
    for i in range(rows):
        acc = 0.0
        for c in range(n):
            acc += A[i, c] * A[i, c]
        size = math.sqrt(acc)
        if size > 0.0:
            for c in range(n):
                Ah[used, c] = A[i, c] / size
            eh[used] = e[i] / size
            used += 1
    g = np.empty(n)
    for c in range(n):
        acc = 0.0
        for i in range(used):
            acc += Ah[i, c] * eh[i]
        g[c] = acc
    Ag = np.empty(used)
    den = 0.0
    for i in range(used):
        acc = 0.0
        for c in range(n):
            acc += Ah[i, c] * g[c]
        Ag[i] = acc
    for i in range(used):
        den += Ag[i] * Ag[i]
    if den == 0.0:
        return np.zeros(n)
    num = 0.0
    for i in range(used):
        num += eh[i] * Ag[i]
    alpha = num / den
    return alpha * g


@njit(cache=True)
def _pinv_apply(J, v):
    """linalg.pinv_apply_small: ``J⁺ v`` for a 3-row J by Cramer's rule on ``J Jᵀ``."""
    n = J.shape[1]
    m00 = m01 = m02 = m11 = m12 = m22 = 0.0
    for i in range(n):
        m00 += J[0, i] * J[0, i]
    for i in range(n):
        m01 += J[0, i] * J[1, i]
    for i in range(n):
        m02 += J[0, i] * J[2, i]
    for i in range(n):
        m11 += J[1, i] * J[1, i]
    for i in range(n):
        m12 += J[1, i] * J[2, i]
    for i in range(n):
        m22 += J[2, i] * J[2, i]
    c00, c01, c02 = m11 * m22 - m12 * m12, m02 * m12 - m01 * m22, m01 * m12 - m02 * m11
    c11, c12, c22 = m00 * m22 - m02 * m02, m01 * m02 - m00 * m12, m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    y0 = (c00 * v[0] + c01 * v[1] + c02 * v[2]) / det
    y1 = (c01 * v[0] + c11 * v[1] + c12 * v[2]) / det
    y2 = (c02 * v[0] + c12 * v[1] + c22 * v[2]) / det
    out = np.empty(n)
    for i in range(n):
        out[i] = J[0, i] * y0 + J[1, i] * y1 + J[2, i] * y2
    return out


@njit(cache=True)
def transpose_correct(lengths, frame, guard_links, guard_offsets, guard_radius, cap_start, cap_end,
                      ref, prev, tolerance, transpose_iterations, max_reference_move, tol, max_iterations):
    """ejm._transpose_correct for reference ``ref`` ``(3,)`` from ``prev`` ``(n,)`` [rad]:
    (q ``(n,)``, iterations, status, iterations with the f_c row), status 0 done, 1 a guarded
    distance ≤ 0, 2 the transpose iteration missed ε_d (ejm.py words the failures)."""
    n = len(prev)
    q = prev.copy()
    rows, full_its, it = n, 0, 0
    while True:
        if rows == n:
            pose, dist, fc, A = _extended(lengths, frame, guard_links, guard_offsets, guard_radius, cap_start,
                                          cap_end, q)
            if dist.min() <= 0:
                return q, it, 1, full_its
        else:
            pose, A = _forward(lengths, frame, q)[4:]
            fc = np.empty(0)
        err = _pose_error(pose, ref)
        if abs(err[0]) <= tolerance[0] and abs(err[1]) <= tolerance[1] and abs(err[2]) <= tolerance[2]:
            break
        if it - full_its >= transpose_iterations:
            return q, it, 2, full_its
        e = np.empty(3 + len(fc))
        e[:3] = -err
        e[3:] = -fc
        dq = _transpose_step(A, e, rows)
        if rows == n:
            far = False
            for i in range(n):
                if abs(q[i] + dq[i] - prev[i]) > max_reference_move:
                    far = True
            if full_its >= transpose_iterations or far:
                rows = 3  # the pose rows (m = 3 for a planar chain)
                continue
        q = q + dq
        it += 1
        if rows == n:
            full_its += 1
    # ejm._finish_pose: pose corrections only, until within tol.
    for extra in range(max_iterations):
        pose, J = _forward(lengths, frame, q)[4:]
        err = _pose_error(pose, ref)
        if max(abs(err[0]), abs(err[1]), abs(err[2])) <= tol:
            return q, it + extra, 0, full_its
        q = q - _pinv_apply(J, err)
    return q, it + max_iterations, 0, full_its
