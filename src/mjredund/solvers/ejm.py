"""Extended Jacobian Method (paper §3.2): the pose task augmented with f_c = Nᵀ ∂g/∂θ = 0, eq. 15–19.

g = Σ 1/d over the guarded distances of the mode (``problem.distances``: CCPs, or links 1..n−1),
N the null-space basis of eq. 17 (any r = n − m ≥ 1), and f_c = 0 the condition that g is stationary
along every self-motion. The lower rows of the extended Jacobian J_ext = [J_E; ∂f_c/∂θ] (eq. 16),
(∂N/∂θ)ᵀ ∂g/∂θ + Nᵀ ∂²g/∂θ², are analytic (linalg: derivative of the adjugate form of eq. 17,
Hessians of the guarded distances); the tests check them against differences. Two readings of eq. 19:

``iteration="transpose"`` (default): eq. 19 as printed. ``δθ = α Ĵ_extᵀ ε̂`` with
ε = (x_Ed − f_E(θ); 0 − f_c(θ)), warm-started at the previous reference and iterated "until ε ≤ ε_d";
the paper gives ε_d for the pose only, so the loop stops when the pose is within ε_d and f_c is driven
toward 0 only as far as it gets meanwhile. Eq. 18's K is "eliminated"; in SI units K = I would weigh
metres against radians against the units of g (the f_c row then swamps the pose rows and the loop
misses ε_d in 2000 iterations at k = 1). So every row is divided by the norm of its J_ext row
(row equilibration: a scaled residual is the first-order joint distance [rad] to that row's level
set), which needs no constant and makes the step independent of the units of every row, including
the scale of g. α = ⟨ε̂, ĴĴᵀε̂⟩/‖ĴĴᵀε̂‖² is the step that minimises ‖ε̂ − α ĴĴᵀε̂‖ (Buss's survey).
The f_c row is dropped (pose alone, same iteration) for the rest of a reference when a step would move
a joint more than ``max_reference_move`` (6°) from the previous reference — θ0 is not on f_c = 0 and
reaching it at k = 1 would jump 22.8° — or after ``transpose_iterations`` (200) iterations, where the
extended system has no solution close by. Then the pose is polished to ``tol`` by Gauss–Newton steps
without self-motion (≲ 1 mm of tool motion): ε_d lets the tip sit 1 mm inside the contour, the tool
capsule may only go 0.5 mm in (mjredund.task).
Measured on the seed task (MuJoCo figures): ccp 17.46 rad, links 1–3 ≥ 5.1 mm (CCPs ≥ 15.2 mm);
links 17.94 rad, links 1–3 ≥ 14.1 mm; tool ≥ −0.001 mm; median 34 iterations (max 229): the transpose iteration
converges linearly, 1.5–2.5 ms per step in Python floats, ~50 µs compiled (ejm_kernel). The totals move by < 0.02 rad
for ``transpose_iterations`` 150–1000 (at 100, links mode misses ε_d at k = 66: there the pose alone
needs more than 100 transpose iterations) and span 16.9–18.0 rad (ccp) for ``max_reference_move`` 4–8°
(links mode at 4°: 9.8 mm, under the 10 mm requirement). In ccp mode, beyond k ≈ 80 the tracked minimum of g
reaches a fold, f_c stays off zero (cos∠(N, ∂g/∂θ) up to 0.11) and the CCPs come down to ≈ d0: that
is where this reading saves joint motion against the Newton reading. Without the f_c row (pose alone)
the links of the ccp task go 25 mm into the obstacle.

``iteration="newton"``: eq. 19 iterated with J_ext⁻¹ instead of J_extᵀ (Newton's method on the
augmented kinematics, eq. 16, until the pose is within ``tol`` and f_c ≈ 0): the same fixed point,
quadratic convergence, invariant to the scale of g, but g is held exactly at its minimum along the
self-motion at every step. Each Newton step is shortened to at most ``max_iteration_step`` per joint,
a trust region that keeps the iterate on the branch it starts on. Where the Newton step would move
*up* g along the self-motion (g curves down: near a fold where the tracked minimum of g meets a
maximum and vanishes, or far from f_c = 0), a modified Newton step is taken instead: pose correction
plus a self-motion down g, scaled by |curvature|. Each reference may move the joints at most
``max_reference_move``; when that budget is spent the pose is corrected without self-motion and
f_c = 0 is pursued again at the next reference. Each reference starts from the secant predictor
through the two previous configurations (a continuation method, one Newton iteration fewer).
Measured: ccp 22.45 rad (over the paper's 19.3), links 1–3 ≥ 26.5 mm; links 21.21 rad, ≥ 26.6 mm;
3 iterations and ~150 µs per step.

The iterations run on linalg's float path (``extended_system_small``, ``transpose_step_small``); the
numpy functions here are its tested reference. Where numba is installed, the transpose path runs
compiled (ejm_kernel: the same floating-point operations in the same order, so the same references
to the last bit, which matters because the iteration is chaotic).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mjredund.params import Params, choice, integer, number
from mjredund.solvers.base import Result, StepOutcome, walk
from mjredund.solvers.linalg import (
    Chain,
    evaluate,
    extended_system_small,
    forward_small,
    guards_small,
    null_basis,
    null_basis_derivative,
    pinv_apply_small,
    pose_jacobian_derivative,
    solve_small,
    transpose_step_small,
)
from mjredund.task import Problem

ITERATIONS = ("transpose", "newton")


@dataclass(frozen=True)
class EjmParams(Params):
    """EJM iteration settings.

    iteration: "transpose" (eq. 19 as printed) or "newton" (eq. 19 with J_ext⁻¹ in place of J_extᵀ).
    transpose_iterations: transpose iterations on the extended system per reference, at most; then
        the f_c row is dropped and the pose alone is iterated (at most as many again).
    tol: pose accuracy aimed at [m for x, y; rad for φ] (Newton; the transpose path's final polish).
    step_tol: a reference is done when the last Newton step moved no joint more than this [rad].
    max_iterations: Newton iterations per reference (transpose path: polish iterations), at most.
    max_iteration_step: largest joint change of one Newton iteration [rad].
    max_reference_move: largest joint change from one reference to the next [rad], below the 10° rule
        (transpose path: a step that would go beyond it drops the f_c row for that reference).
    """

    iteration: str = choice("transpose", ITERATIONS)
    transpose_iterations: int = integer(200, 1, 100_000)
    tol: float = number(1e-6, 0.0, 1e-2, low_open=True, unit="m, rad")
    step_tol: float = number(1e-4, 0.0, 1.0, low_open=True, unit="rad")
    max_iterations: int = integer(50, 1, 10_000)
    max_iteration_step: float = number(0.1, 0.0, math.pi, low_open=True, unit="rad")
    max_reference_move: float = number(math.radians(6.0), 0.0, math.pi, low_open=True, unit="rad")


def objective_terms(chain: Chain, q: np.ndarray, hessian: bool = False):
    """Terms at ``q`` with ∂g/∂θ ``(n,)`` [1/(m·rad)] and, if asked, ∂²g/∂θ² ``(n, n)``, g = Σ 1/d."""
    t = evaluate(chain, q, hessian)
    inv2 = 1.0 / t.d**2
    dg = -inv2 @ t.grad
    if not hessian:
        return t, dg, None
    # ∂²(1/d) = 2 ∇d ∇dᵀ / d³ − ∇²d / d².
    H = (t.grad.T * (2.0 * inv2 / t.d)) @ t.grad - np.tensordot(inv2, t.hess, axes=1)
    return t, dg, H


def objective_gradient(problem: Problem, q: np.ndarray) -> np.ndarray:
    """∂g/∂θ of g = Σ 1/d, ``(n,)`` [1/(m·rad)]."""
    return objective_terms(Chain.of(problem), q)[1]


def constraint(problem: Problem, q: np.ndarray) -> np.ndarray:
    """f_c = Nᵀ ∂g/∂θ, ``(r,)``: zero where g is stationary along the self-motion."""
    t, dg, _ = objective_terms(Chain.of(problem), q)
    return null_basis(t.J).T @ dg


def _extended(chain: Chain, q: np.ndarray):
    """Terms, N ``(n, r)``, f_c ``(r,)`` and J_ext ``(n, n)`` = [J_E; ∂f_c/∂θ] (eq. 16), analytic."""
    t, dg, H = objective_terms(chain, q, hessian=True)
    N = null_basis(t.J)
    dN = null_basis_derivative(t.J, pose_jacobian_derivative(t.joints))  # (k, n, r)
    m = len(t.J)
    Jx = np.empty((chain.n, chain.n))
    Jx[:m] = t.J
    # ∂(Nᵀ ∇g)/∂θ_k = (∂N/∂θ_k)ᵀ ∇g + Nᵀ ∇²g e_k.
    Jx[m:] = (dN.transpose(2, 0, 1) @ dg) + N.T @ H
    return t, N, N.T @ dg, Jx


def extended_jacobian(problem: Problem, q: np.ndarray) -> np.ndarray:
    """``[J_E; ∂f_c/∂θ]``, ``(n, n)`` (eq. 16)."""
    return _extended(Chain.of(problem), q)[3]


def solve(problem: Problem, params: EjmParams | None = None, rng=None) -> Result:
    """EJM (paper §3.2). ``rng`` is unused: the method is deterministic."""
    params = EjmParams() if params is None else params
    chain = Chain.of(problem)
    refs = problem.references
    tolerance = problem.tolerance.tolist()
    # The configuration reached before q_prev, when that step converged on f_c = 0: the secant
    # through the two predicts the next one (a continuation method; one Newton iteration fewer).
    before: list | None = None

    kernel = _compiled_transpose() if params.iteration == "transpose" else None
    if kernel is not None:
        arrays = kernel.chain_arrays(chain)
        tolerance_array = np.array(tolerance)
        settings = (params.transpose_iterations, params.max_reference_move, params.tol, params.max_iterations)
        # The first call compiles the kernel (~10 s) or loads it from numba's cache (~0.4 s): not in a step's time.
        kernel.transpose_correct(*arrays, refs[0], problem.arm.home.astype(float), tolerance_array, *settings)

    def step(k: int, q_prev: np.ndarray) -> StepOutcome:
        nonlocal before
        if kernel is not None:
            q, it, status, full_its = kernel.transpose_correct(*arrays, refs[k], q_prev, tolerance_array, *settings)
            return StepOutcome(q, it, _transpose_failure(status, it, full_its))
        prev = q_prev.tolist()
        if params.iteration == "transpose":  # numba is not installed
            q, it, failure = _transpose_correct(chain, refs[k].tolist(), prev, tolerance, params)
            return StepOutcome(np.array(q), it, failure)
        q, it, converged, failure = _correct(chain, refs[k].tolist(), prev, _predict(chain, prev, before, params),
                                             params)
        before = prev if converged else None
        return StepOutcome(np.array(q), it, failure)

    return walk(problem, "ejm", params.record(), step)


def _predict(chain: Chain, prev: list, before: list | None, params: EjmParams) -> list:
    if before is None:
        return prev
    move = [a - b for a, b in zip(prev, before, strict=True)]
    alpha = _reach([0.0] * len(prev), move, params.max_reference_move)
    guess = [a + alpha * m for a, m in zip(prev, move, strict=True)]
    xs, ys, us, _, _ = forward_small(chain, guess)
    return guess if min(guards_small(chain, xs, ys, us)[0]) > 0 else prev


def _pose_error(pose: list, ref: list) -> list:
    """``x − x_d`` with the angle wrapped (task.pose_error in floats)."""
    return [pose[0] - ref[0], pose[1] - ref[1], (pose[2] - ref[2] + math.pi) % (2 * math.pi) - math.pi]


def _correct(chain: Chain, ref: list, prev: list, q: list, params: EjmParams):
    """Newton iterations from ``q`` for reference ``ref``: (q, iterations, converged, failure)."""
    for it in range(1, params.max_iterations + 1):
        pose, J, d, N, fc, Jx = extended_system_small(chain, q)
        if min(d) <= 0:
            return q, it, False, "a guarded distance is ≤ 0: g = Σ 1/d is undefined"
        err = _pose_error(pose, ref)
        dq = _newton_or_descent(J, N, Jx, err, fc)
        size = max(abs(v) for v in dq)
        if size > params.max_iteration_step:
            dq = [v * (params.max_iteration_step / size) for v in dq]
        reach = _reach([a - b for a, b in zip(q, prev, strict=True)], dq, params.max_reference_move)
        if reach < 1.0:
            # The motion budget of this reference is spent: go to its edge, land on the pose
            # without self-motion, and pursue f_c = 0 again at the next reference.
            q = [a + reach * v for a, v in zip(q, dq, strict=True)]
            q, extra = _finish_pose(chain, ref, q, params)
            return q, it + extra, False, None
        q = [a + v for a, v in zip(q, dq, strict=True)]
        # Newton converges quadratically: after a step ≤ step_tol the iterate is ~step_tol² from
        # f_c = 0 (in rad); the pose is checked as it is.
        if size <= params.step_tol:
            err = _pose_error(forward_small(chain, q)[3], ref)
            if max(abs(v) for v in err) <= params.tol:
                return q, it, True, None
    return q, params.max_iterations, False, None


def _compiled_transpose():
    """The numba kernel of :func:`_transpose_correct` (module ejm_kernel, same results to the last bit),
    or None where numba is not installed: then the Python path runs, ~10× slower."""
    try:
        from mjredund.solvers import ejm_kernel
    except ImportError:
        return None
    return ejm_kernel


def _transpose_failure(status: int, it: int, full_its: int) -> str | None:
    """The failure message of ejm_kernel's status code (0: none), as :func:`_transpose_correct` words it."""
    if status == 1:
        return _DISTANCE_FAILURE
    if status == 2:
        return _missed_failure(full_its, it - full_its)
    return None


_DISTANCE_FAILURE = "a guarded distance is ≤ 0: g = Σ 1/d is undefined"


def _missed_failure(full_its: int, pose_its: int) -> str:
    return f"the transpose iteration missed ε_d after {full_its} iterations with f_c and {pose_its} without"


def _transpose_correct(chain: Chain, ref: list, prev: list, tolerance: list, params: EjmParams):
    """Eq. 19 from ``prev`` for reference ``ref``: (q, iterations, failure).

    ``δθ = α Ĵ_extᵀ ε̂`` (rows equilibrated, Buss's step length; linalg.transpose_step_small) while the
    pose misses ε_d. The f_c row is dropped (pose alone, same iteration) once a step would take a joint
    more than ``max_reference_move`` from ``prev`` or after ``transpose_iterations`` iterations (the
    extended system has no solution close by: near a fold of f_c = 0, Ĵᵀε̂ → 0 with ε ≠ 0).
    Then the pose is polished to ``tol`` without self-motion (a few Gauss–Newton steps, ≲ 1 mm of
    tool motion): ε_d lets the tip sit 1 mm inside the contour, the tool capsule may only go 0.5 mm.
    """
    n = len(prev)
    q = prev[:]
    rows, full_its, it = n, 0, 0
    while True:
        if rows == n:
            pose, _, d, _, fc, A = extended_system_small(chain, q)
            if min(d) <= 0:
                return q, it, _DISTANCE_FAILURE
        else:
            pose, A = forward_small(chain, q)[3:]
            fc = []
        err = _pose_error(pose, ref)
        if all(abs(v) <= t for v, t in zip(err, tolerance, strict=True)):
            break
        if it - full_its >= params.transpose_iterations:
            return q, it, _missed_failure(full_its, it - full_its)
        dq = transpose_step_small(A, [-v for v in err] + [-v for v in fc], rows)
        if rows == n and (full_its >= params.transpose_iterations or max(
                abs(a + v - b) for a, v, b in zip(q, dq, prev, strict=True)) > params.max_reference_move):
            rows = 3  # the pose rows (m = 3 for a planar chain)
            continue
        q = [a + v for a, v in zip(q, dq, strict=True)]
        it += 1
        if rows == n:
            full_its += 1
    q, extra = _finish_pose(chain, ref, q, params)
    return q, it + extra, None


def _newton_or_descent(J: list, N: list, Jx: list, err: list, fc: list) -> list:
    """The Newton step on [pose; f_c] (eq. 19 with J_ext⁻¹) when its self-motion goes down g.

    Otherwise (near a fold of f_c = 0, where g curves down along the self-motion, or J_ext is
    singular) a modified Newton step: pose correction plus self-motion ``N a`` with
    ``a = −|H_r|⁻¹ f_c``, H_r = (∂f_c/∂θ) N the curvature of g along the self-motion with its
    eigenvalues made positive, so the step goes down g at a Newton-like scale.
    """
    n, r = len(N), len(fc)
    try:
        dq = [-v for v in solve_small(Jx, err + fc)]
        # Self-motion coordinates a of dq (N has full column rank): descent iff f_cᵀ a < 0.
        NtN = [[sum(N[i][p] * N[i][s] for i in range(n)) for s in range(r)] for p in range(r)]
        a = solve_small(NtN, [sum(N[i][p] * dq[i] for i in range(n)) for p in range(r)])
        if sum(f * v for f, v in zip(fc, a, strict=True)) <= 0:
            return dq
    except ZeroDivisionError:
        pass
    Nn, Jxn = np.array(N), np.array(Jx)
    Hr = Jxn[3:] @ Nn
    w, V = np.linalg.eigh(0.5 * (Hr + Hr.T))
    w = np.maximum(np.abs(w), 1e-12 * max(float(np.abs(w).max()), 1e-300))
    a = -(V / w) @ (V.T @ np.array(fc))
    return (Nn @ a - np.array(pinv_apply_small(J, err))).tolist()


def _reach(offset: list, dq: list, budget: float) -> float:
    """Largest α ≤ 1 with ``|offset + α dq| ≤ budget`` for every joint (``|offset| ≤ budget``)."""
    alpha = 1.0
    for o, v in zip(offset, dq, strict=True):
        if v != 0:
            alpha = min(alpha, (math.copysign(budget, v) - o) / v)
    return max(0.0, alpha)


def _finish_pose(chain: Chain, ref: list, q: list, params: EjmParams) -> tuple[list, int]:
    """Pose corrections only (minimum norm, no self-motion) until within ``tol``."""
    for extra in range(params.max_iterations):
        _, _, _, pose, J = forward_small(chain, q)
        err = _pose_error(pose, ref)
        if max(abs(v) for v in err) <= params.tol:
            return q, extra
        q = [a - v for a, v in zip(q, pinv_apply_small(J, err), strict=True)]
    return q, params.max_iterations
