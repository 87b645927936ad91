"""Pure math of the linearised strategies: pseudoinverse, projector, eq. 8 step, eq. 17 basis and its
derivative, and a one-pass evaluation of a chain (pose, Jacobian, guarded distances and derivatives).

Shapes: ``J`` is the ``(m, n)`` pose Jacobian with m < n and full row rank; r = n − m. Each quantity
exists twice: in numpy (the reference, readable, tested against kinematics.py / clearance.py and
finite differences) and, suffixed ``_small``, in plain Python floats for the solvers' inner loops,
where n ≈ 4 and a numpy call costs more than its arithmetic (tested equal to the numpy path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


def pseudoinverse(J: np.ndarray) -> np.ndarray:
    """Moore–Penrose pseudoinverse of a full-row-rank ``J``, eq. 5: ``Jᵀ (J Jᵀ)⁻¹``, ``(n, m)``."""
    return np.linalg.solve(J @ J.T, J).T


def null_projector(J: np.ndarray, J_pinv: np.ndarray | None = None) -> np.ndarray:
    """The projector ``I − J⁺J`` of eq. 8, ``(n, n)``: it keeps only self-motion."""
    J_pinv = pseudoinverse(J) if J_pinv is None else J_pinv
    return np.eye(J.shape[1]) - J_pinv @ J


def gpm_step(J: np.ndarray, dx: np.ndarray, z: np.ndarray, max_null_step: float = np.inf) -> np.ndarray:
    """Eq. 8: ``dθ = J⁺ dx + (I − J⁺J) z`` [rad]; ``dx`` ``(m,)`` pose change, ``z`` ``(n,)`` [rad].

    The null-space term is scaled down (direction kept) to move no joint more than ``max_null_step``.
    """
    J_pinv = pseudoinverse(J)
    null = z - J_pinv @ (J @ z)
    size = float(np.max(np.abs(null)))
    if size > max_null_step:
        null *= max_null_step / size
    return J_pinv @ dx + null


def null_basis(J: np.ndarray) -> np.ndarray:
    """Eq. 17 for any r ≥ 1: ``N = det(J_a) [J_a⁻¹ J_b; −I_r]`` = ``[adj(J_a) J_b; −det(J_a) I_r]``, ``(n, r)``.

    ``J = (J_a J_b)`` with ``J_a`` its first m columns. Written with the adjugate, N is a polynomial
    in the entries of J: smooth everywhere, and zero (not undefined) where ``J_a`` is singular.
    """
    m, n = J.shape
    Ja, Jb = J[:, :m], J[:, m:]
    N = np.zeros((n, n - m))
    if m == 3:
        # Rows of the adjugate are cross products of the columns: exact even when J_a is singular.
        adj = np.empty((3, 3))
        a, b, c = Ja[:, 0], Ja[:, 1], Ja[:, 2]
        adj[0], adj[1], adj[2] = _cross3(b, c), _cross3(c, a), _cross3(a, b)
        det = float(adj[0] @ a)
    else:
        det = float(np.linalg.det(Ja))
        adj = det * np.linalg.inv(Ja)
    N[:m] = adj @ Jb
    N[m:].flat[:: n - m + 1] = -det
    return N


# --- A fused small-matrix path for one configuration (the solvers' inner loop) -----------------------
# The batch functions of kinematics.py / clearance.py each redo the forward kinematics; a step of the
# linearised methods needs pose, Jacobian, guarded distances and their derivatives at the same q, so
# they are computed here from one pass (cross-checked against those modules in the tests).


@dataclass(frozen=True, eq=False)
class Chain:
    """What the fused path needs of an arm and a clearance mode (SI units).

    Guard j is a point on link ``guard_links[j]`` at ``guard_offsets[j]`` from its joint (ccp mode) or
    the capsule-axis point of that link closest to the obstacle centre, clipped to
    ``[cap_start, cap_end]`` (links mode, ``guard_offsets`` None); ``guard_radius`` is subtracted
    from the centre distance (obstacle radius, plus the capsule's in links mode).
    """

    lengths: np.ndarray  # (n,)
    base: np.ndarray  # (2,)
    base_yaw: float
    centre: np.ndarray  # (2,)
    guard_links: np.ndarray  # (g,)
    guard_offsets: np.ndarray | None  # (g,) or None
    guard_radius: np.ndarray  # (g,)
    cap_start: np.ndarray  # (g,)
    cap_end: np.ndarray  # (g,)

    @classmethod
    def of(cls, problem) -> Chain:
        arm = problem.arm
        if problem.clearance == "ccp":
            links = np.asarray(arm.ccp_links)
            offsets = np.asarray(arm.ccp_offsets, dtype=float)
            radius = np.full(len(links), arm.obstacle_radius)
        else:
            links = np.arange(arm.n - 1)
            offsets = None
            radius = arm.obstacle_radius + arm.capsule_radius[links]
        return cls(np.asarray(arm.lengths, float), np.asarray(arm.base, float), float(arm.base_yaw),
                   np.asarray(arm.obstacle_centre, float), links, offsets, radius,
                   arm.capsule_start[links], arm.capsule_end[links])

    @property
    def n(self) -> int:
        return len(self.lengths)

    @cached_property
    def _lengths(self) -> list:
        return [float(v) for v in self.lengths]

    @cached_property
    def _base(self) -> tuple[float, float]:
        return float(self.base[0]), float(self.base[1])

    @cached_property
    def _centre(self) -> tuple[float, float]:
        return float(self.centre[0]), float(self.centre[1])

    @cached_property
    def _guard_links(self) -> list:
        return [int(v) for v in self.guard_links]

    @cached_property
    def _guard_offsets(self) -> list:
        return [float(v) for v in self.guard_offsets]

    @cached_property
    def _guard_radius(self) -> list:
        return [float(v) for v in self.guard_radius]

    @cached_property
    def _cap_start(self) -> list:
        return [float(v) for v in self.cap_start]

    @cached_property
    def _cap_end(self) -> list:
        return [float(v) for v in self.cap_end]

    @cached_property
    def _mask(self) -> np.ndarray:
        # Joint i moves guard j iff i ≤ its link.
        return np.arange(self.n)[None, :] <= self.guard_links[:, None]

    @cached_property
    def _mask2(self) -> np.ndarray:
        return self._mask[:, :, None] & self._mask[:, None, :]

    @cached_property
    def _max_index(self) -> np.ndarray:
        idx = np.arange(self.n)
        return np.maximum.outer(idx, idx)

    @cached_property
    def _min_index(self) -> np.ndarray:
        idx = np.arange(self.n)
        return np.minimum.outer(idx, idx)


@dataclass(frozen=True, eq=False)
class Terms:
    """Everything of one configuration: tool pose ``(3,)``, pose Jacobian ``(3, n)``, joint positions
    ``(n + 1, 2)`` [m], guarded distances ``(g,)`` [m], their gradient ``(g, n)`` [m/rad] and, if asked,
    their Hessian ``(g, n, n)`` [m/rad²]."""

    pose: np.ndarray
    J: np.ndarray
    joints: np.ndarray
    d: np.ndarray
    grad: np.ndarray
    hess: np.ndarray | None


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _forward(chain: Chain, q: np.ndarray):
    n = chain.n
    s = chain.base_yaw + np.cumsum(q)
    u = np.empty((n, 2))
    u[:, 0] = np.cos(s)
    u[:, 1] = np.sin(s)
    P = np.empty((n + 1, 2))
    P[0] = chain.base
    np.cumsum(chain.lengths[:, None] * u, axis=0, out=P[1:])
    P[1:] += chain.base
    lever = P[n] - P[:n]
    J = np.empty((3, n))
    J[0] = -lever[:, 1]
    J[1] = lever[:, 0]
    J[2] = 1.0
    return u, P, np.array([P[n, 0], P[n, 1], s[-1]]), J


def evaluate(chain: Chain, q: np.ndarray, hessian: bool = False) -> Terms:
    """Pose, Jacobian, guarded distances and derivatives at ``q`` ``(n,)`` [rad], from one pass."""
    n = chain.n
    u, P, pose, J = _forward(chain, q)
    b = chain.guard_links
    ub, Pb = u[b], P[b]
    if chain.guard_offsets is None:
        t = np.clip(np.sum((chain.centre - Pb) * ub, axis=1), chain.cap_start, chain.cap_end)
    else:
        t = chain.guard_offsets
    p = Pb + t[:, None] * ub
    rel = p - chain.centre
    rho = np.sqrt(np.sum(rel * rel, axis=1))
    w = rel / rho[:, None]
    A = p[:, None, :] - P[None, :n, :]  # (g, n, 2): guard point relative to each joint
    # ∂p/∂q_i = perp(p − P_i) for i ≤ b; ∂d/∂q_i = w · perp(p − P_i) (envelope theorem in links mode).
    grad = _cross2(A, w[:, None, :]) * chain._mask
    hess = None
    if hessian:
        hess = _distance_hessian(chain, P, ub, t, A, w, rho, grad)
    return Terms(pose, J, P, rho - chain.guard_radius, grad, hess)


def _distance_hessian(chain, P, ub, t, A, w, rho, grad) -> np.ndarray:
    """∂²d/∂q², ``(g, n, n)``: fixed guard points (CCPs, clipped link ends), or the perpendicular
    distance to the link's axis line where the closest point is inside the capsule segment."""
    n = chain.n
    mask2 = chain._mask2
    # Fixed point: ∂²p/∂q_i∂q_k = −(p − P_max(i,k)); d = ‖p − c‖ − R.
    AA = A @ A.transpose(0, 2, 1)
    Aw = A @ w[:, :, None]  # (g, n, 1): w · (p − P_i)
    fixed = (AA - grad[:, :, None] * grad[:, None, :]) / rho[:, None, None] - Aw[:, chain._max_index, 0]
    hess = fixed
    if chain.guard_offsets is None:
        interior = (t > chain.cap_start) & (t < chain.cap_end)
        if np.any(interior):
            # d = σ (c − P_b)·n_b − R: ∂²d/∂q_i∂q_k = σ cross(c − P_min(i,k), u_b).
            c_rel = chain.centre - P[:n]  # (n, 2)
            sigma = np.sign(_cross2(ub, chain.centre - P[chain.guard_links]))
            line = sigma[:, None, None] * _cross2(c_rel[chain._min_index][None], ub[:, None, None, :])
            hess = np.where(interior[:, None, None], line, fixed)
    return hess * mask2


def pose_jacobian_derivative(joints: np.ndarray) -> np.ndarray:
    """∂J/∂q_k, ``(n, 3, n)`` (k first): column j's lever arm (tip − P_j) turns about joint max(j, k)."""
    n = len(joints) - 1
    lever = joints[n] - joints[:n]
    idx = np.arange(n)
    M = np.maximum.outer(idx, idx)  # (k, j)
    out = np.zeros((n, 3, n))
    out[:, 0, :] = -lever[M][..., 0]
    out[:, 1, :] = -lever[M][..., 1]
    return out


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def null_basis_derivative(J: np.ndarray, dJ: np.ndarray) -> np.ndarray:
    """∂N/∂q_k of :func:`null_basis` for m = 3, ``(n, n, r)`` (k first), given ``dJ`` ``(n, 3, n)``."""
    m, n = J.shape
    if m != 3:
        raise ValueError(f"null_basis_derivative needs a 3-row Jacobian, not {m}")
    cols = J[:, :3].T  # a, b, c
    dcols = dJ[:, :, :3].transpose(2, 0, 1)  # (3, n, 3): da, db, dc per k
    # adj rows b×c, c×a, a×b and their derivatives db×c + b×dc, …, in two batched cross products.
    nxt, nxt2 = [1, 2, 0], [2, 0, 1]
    adj = _cross3(cols[nxt], cols[nxt2])
    dadj = (_cross3(dcols[nxt], cols[nxt2][:, None, :]) + _cross3(cols[nxt][:, None, :], dcols[nxt2]))
    dadj = dadj.transpose(1, 0, 2)  # (n, 3, 3)
    ddet = np.einsum("ikx,ix->k", dcols, adj)  # Σ_i adj_i · dcol_i
    out = np.zeros((n, n, n - m))
    out[:, :m] = dadj @ J[:, m:] + adj @ dJ[:, :, m:]
    out[:, m:] = -ddet[:, None, None] * np.eye(n - m)
    return out


# --- The same in plain Python floats: for n ≈ 4 a numpy call costs more than the arithmetic ----------
# (one numpy evaluate() ≈ 40 µs, forward_small + guards_small ≈ 6 µs on the project machine).


def forward_small(chain: Chain, q) -> tuple[list, list, list, list, list]:
    """Joint x, y ``[n + 1]``, link directions ``[n]`` of (cos, sin), tool pose ``[3]`` and pose
    Jacobian rows ``[3][n]``, as Python floats."""
    n = chain.n
    lengths = chain._lengths
    s = chain.base_yaw
    x, y = chain._base
    xs, ys, us = [x], [y], []
    for i in range(n):
        s += q[i]
        c, sn = math.cos(s), math.sin(s)
        us.append((c, sn))
        x += lengths[i] * c
        y += lengths[i] * sn
        xs.append(x)
        ys.append(y)
    J = [[ys[i] - y for i in range(n)], [x - xs[i] for i in range(n)], [1.0] * n]
    return xs, ys, us, [x, y, s], J


def guards_small(chain: Chain, xs: list, ys: list, us: list) -> tuple[list, list]:
    """Guarded distances ``[g]`` [m] and their gradient ``[g][n]`` (as :func:`evaluate`)."""
    cx, cy = chain._centre
    n = chain.n
    d, grad = [], []
    for j, b in enumerate(chain._guard_links):
        ux, uy = us[b]
        if chain.guard_offsets is None:
            t = min(max((cx - xs[b]) * ux + (cy - ys[b]) * uy, chain._cap_start[j]), chain._cap_end[j])
        else:
            t = chain._guard_offsets[j]
        px, py = xs[b] + t * ux, ys[b] + t * uy
        rho = math.hypot(px - cx, py - cy)
        wx, wy = (px - cx) / rho, (py - cy) / rho
        d.append(rho - chain._guard_radius[j])
        grad.append([(px - xs[i]) * wy - (py - ys[i]) * wx if i <= b else 0.0 for i in range(n)])
    return d, grad


def pinv_apply_small(J: list, v: list) -> list:
    """``J⁺ v`` for a 3-row ``J`` (eq. 5), by Cramer's rule on ``J Jᵀ``."""
    a, b, c = J
    n = len(a)
    m00 = sum(a[i] * a[i] for i in range(n))
    m01 = sum(a[i] * b[i] for i in range(n))
    m02 = sum(a[i] * c[i] for i in range(n))
    m11 = sum(b[i] * b[i] for i in range(n))
    m12 = sum(b[i] * c[i] for i in range(n))
    m22 = sum(c[i] * c[i] for i in range(n))
    c00, c01, c02 = m11 * m22 - m12 * m12, m02 * m12 - m01 * m22, m01 * m12 - m02 * m11
    c11, c12, c22 = m00 * m22 - m02 * m02, m01 * m02 - m00 * m12, m00 * m11 - m01 * m01
    det = m00 * c00 + m01 * c01 + m02 * c02
    y0 = (c00 * v[0] + c01 * v[1] + c02 * v[2]) / det
    y1 = (c01 * v[0] + c11 * v[1] + c12 * v[2]) / det
    y2 = (c02 * v[0] + c12 * v[1] + c22 * v[2]) / det
    return [a[i] * y0 + b[i] * y1 + c[i] * y2 for i in range(n)]


def gpm_step_small(J: list, dx: list, z: list, max_null_step: float = math.inf) -> list:
    """:func:`gpm_step` in Python floats."""
    n = len(z)
    Jz = [sum(row[i] * z[i] for i in range(n)) for row in J]
    back = pinv_apply_small(J, Jz)
    null = [z[i] - back[i] for i in range(n)]
    size = max(abs(v) for v in null)
    if size > max_null_step:
        null = [v * (max_null_step / size) for v in null]
    move = pinv_apply_small(J, dx)
    return [move[i] + null[i] for i in range(n)]


def _cross_small(a, b) -> list:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def objective_small(chain: Chain, xs: list, ys: list, us: list) -> tuple[list, list, list]:
    """Guarded distances ``[g]``, ∂g/∂θ ``[n]`` and ∂²g/∂θ² ``[n][n]`` of g = Σ 1/d (EJM), floats.

    Distance Hessians as in :func:`_distance_hessian`: fixed points (CCPs, clipped link ends), or
    the perpendicular distance to the link's axis line where the closest point is interior.
    """
    n = chain.n
    cx, cy = chain._centre
    dist, dg = [], [0.0] * n
    H = [[0.0] * n for _ in range(n)]
    for j, b in enumerate(chain._guard_links):
        ux, uy = us[b]
        interior = False
        if chain.guard_offsets is None:
            t0 = (cx - xs[b]) * ux + (cy - ys[b]) * uy
            t = min(max(t0, chain._cap_start[j]), chain._cap_end[j])
            interior = chain._cap_start[j] < t0 < chain._cap_end[j]
        else:
            t = chain._guard_offsets[j]
        px, py = xs[b] + t * ux, ys[b] + t * uy
        rho = math.hypot(px - cx, py - cy)
        wx, wy = (px - cx) / rho, (py - cy) / rho
        d = rho - chain._guard_radius[j]
        dist.append(d)
        m = b + 1  # joints 0..b move this guard
        ax = [px - xs[i] for i in range(m)]
        ay = [py - ys[i] for i in range(m)]
        gr = [ax[i] * wy - ay[i] * wx for i in range(m)]
        inv2 = 1.0 / (d * d)
        two3 = 2.0 * inv2 / d
        for i in range(m):
            dg[i] -= inv2 * gr[i]
        if interior:
            sigma = 1.0 if ux * (cy - ys[b]) - uy * (cx - xs[b]) > 0 else -1.0
            # cross(c − P_l, u_b) for l = min(i, k)
            line = [sigma * ((cx - xs[i]) * uy - (cy - ys[i]) * ux) for i in range(m)]
            for i in range(m):
                Hi, gi = H[i], gr[i]
                for k in range(m):
                    Hi[k] += two3 * gi * gr[k] - inv2 * line[min(i, k)]
        else:
            aw = [ax[i] * wx + ay[i] * wy for i in range(m)]
            for i in range(m):
                Hi, gi, axi, ayi = H[i], gr[i], ax[i], ay[i]
                for k in range(m):
                    hd = (axi * ax[k] + ayi * ay[k] - gi * gr[k]) / rho - aw[max(i, k)]
                    Hi[k] += two3 * gi * gr[k] - inv2 * hd
    return dist, dg, H


def extended_system_small(chain: Chain, q) -> tuple[list, list, list, list, list, list]:
    """Pose ``[3]``, J ``[3][n]``, distances ``[g]``, N ``[n][r]`` (eq. 17), f_c ``[r]`` and the
    extended Jacobian ``[n][n]`` (eq. 16) at ``q``, in floats (see ejm.py for the formulas)."""
    n = chain.n
    r = n - 3
    xs, ys, us, pose, J = forward_small(chain, q)
    dist, dg, H = objective_small(chain, xs, ys, us)
    cols = [[J[0][i], J[1][i], J[2][i]] for i in range(n)]
    a, b, c = cols[0], cols[1], cols[2]
    adj = [_cross_small(b, c), _cross_small(c, a), _cross_small(a, b)]
    det = adj[0][0] * a[0] + adj[0][1] * a[1] + adj[0][2] * a[2]
    N = [[sum(adj[i][x] * cols[3 + jj][x] for x in range(3)) for jj in range(r)] for i in range(3)]
    N += [[-det if jj == ii else 0.0 for jj in range(r)] for ii in range(r)]
    fc = [sum(N[i][jj] * dg[i] for i in range(n)) for jj in range(r)]
    # Lower rows: (∂N/∂q_k)ᵀ ∂g/∂θ + Nᵀ ∂²g/∂θ² e_k. ∂J/∂q_k has column j = (−lever_max(j,k), 0): the
    # angle row is constant, so with J's columns a, b, c = (a0, a1, 1), … and their derivatives
    # (da0, da1, 0), … the adjugate rows b×c, c×a, a×b differentiate as below (written out: this is
    # the innermost loop of EJM).
    lx = [xs[n] - xs[i] for i in range(n)]
    ly = [ys[n] - ys[i] for i in range(n)]
    a0, a1, b0, b1, c0, c1 = a[0], a[1], b[0], b[1], c[0], c[1]
    wsum = [sum(N[i][jj] * H[i][k] for i in range(n)) for jj in range(r) for k in range(n)]
    Jx = [J[0][:], J[1][:], J[2][:]] + [[0.0] * n for _ in range(r)]
    g0, g1, g2 = dg[0], dg[1], dg[2]
    for k in range(n):
        # d(col j)/dq_k = (−lever_max(j,k), 0)
        da0, da1 = -lx[k], -ly[k]  # j = 0 ≤ k
        db0, db1 = (-lx[k], -ly[k]) if k >= 1 else (-lx[1], -ly[1])
        dc0, dc1 = (-lx[k], -ly[k]) if k >= 2 else (-lx[2], -ly[2])
        # d(b×c) = db×c + b×dc, with third components b2 = c2 = 1, db2 = dc2 = 0.
        r0 = (db1 - dc1, dc0 - db0, db0 * c1 - db1 * c0 + b0 * dc1 - b1 * dc0)
        r1 = (dc1 - da1, da0 - dc0, dc0 * a1 - dc1 * a0 + c0 * da1 - c1 * da0)
        r2 = (da1 - db1, db0 - da0, da0 * b1 - da1 * b0 + a0 * db1 - a1 * db0)
        ddet = (adj[0][0] * da0 + adj[0][1] * da1 + adj[1][0] * db0 + adj[1][1] * db1
                + adj[2][0] * dc0 + adj[2][1] * dc1)
        for jj in range(r):
            col = 3 + jj
            bj0, bj1 = J[0][col], J[1][col]
            m = max(col, k)
            dbj0, dbj1 = -lx[m], -ly[m]
            t0 = r0[0] * bj0 + r0[1] * bj1 + r0[2] + adj[0][0] * dbj0 + adj[0][1] * dbj1
            t1 = r1[0] * bj0 + r1[1] * bj1 + r1[2] + adj[1][0] * dbj0 + adj[1][1] * dbj1
            t2 = r2[0] * bj0 + r2[1] * bj1 + r2[2] + adj[2][0] * dbj0 + adj[2][1] * dbj1
            Jx[col][k] = g0 * t0 + g1 * t1 + g2 * t2 - ddet * dg[col] + wsum[jj * n + k]
    return pose, J, dist, N, fc, Jx


def solve_small(A: list, b: list) -> list:
    """``A⁻¹ b`` for a small square ``A`` by Gaussian elimination with partial pivoting;
    ZeroDivisionError if A is singular."""
    n = len(b)
    M = [row[:] + [b[i]] for i, row in enumerate(A)]
    for col in range(n):
        piv = max(range(col, n), key=lambda i: abs(M[i][col]))
        if M[piv][col] == 0.0:
            raise ZeroDivisionError("singular matrix")
        M[col], M[piv] = M[piv], M[col]
        pc = M[col]
        for i in range(col + 1, n):
            f = M[i][col] / pc[col]
            if f:
                Mi = M[i]
                for k in range(col, n + 1):
                    Mi[k] -= f * pc[k]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        x[i] = (M[i][n] - sum(M[i][k] * x[k] for k in range(i + 1, n))) / M[i][i]
    return x


def transpose_step_small(A: list, e: list, rows: int | None = None) -> list:
    """One transpose-Jacobian step ``α Âᵀ ê`` for the system ``A δθ ≈ e`` (eq. 18 with K eliminated),
    on its first ``rows`` rows (all by default), in floats.

    Rows are equilibrated (``Â = D A``, ``ê = D e``, ``D = diag(1/‖A_i‖)``): each scaled residual is the
    first-order joint distance [rad] to that row's level set, so the step does not depend on the units
    of any row. ``α = ⟨ê, ÂÂᵀê⟩ / ‖ÂÂᵀê‖²`` minimises ``‖ê − α ÂÂᵀê‖`` (Buss, "Introduction to inverse
    kinematics with Jacobian transpose, pseudoinverse and damped least squares methods", §4).
    Zero rows of ``A`` are left out; a zero step is returned where ``Âᵀê = 0``.
    """
    rows = len(A) if rows is None else rows
    n = len(A[0])
    Ah, eh = [], []
    for i in range(rows):
        row = A[i]
        size = math.sqrt(sum(v * v for v in row))
        if size > 0.0:
            Ah.append([v / size for v in row])
            eh.append(e[i] / size)
    g = [sum(Ah[i][c] * eh[i] for i in range(len(Ah))) for c in range(n)]
    Ag = [sum(row[c] * g[c] for c in range(n)) for row in Ah]
    den = sum(v * v for v in Ag)
    if den == 0.0:
        return [0.0] * n
    alpha = sum(a * b for a, b in zip(eh, Ag, strict=True)) / den
    return [alpha * v for v in g]
