"""Gradient Projection Method (paper §3.1), eq. 8 closed-loop, with the MXDC or the RPF criterion.

Per reference k the step is eq. 8 once, ``dθ = J⁺ dx + (I − J⁺J) z`` with ``dx = x_d(k) − x(θ)`` (the
error against the pose actually reached, so errors do not accumulate), followed by pure pose
corrections ``dθ = J⁺ dx`` (z = 0: minimum norm, so they do not undo the self-motion to first order)
until the pose is within ``tol`` of x_d(k). The null-space term is applied once per reference, so
the criterion's gain means the same whatever number of corrections follow. It is scaled down,
direction kept, to move no joint more than ``max_null_step`` (6°): 1/d and 1/ρ grow without bound
near the obstacle, and a reference step must stay under the 10° rule (mjredund.task). On the seed task the
cap acts only in links mode with MXDC (16.015 → 15.907 rad); a 5-link arm needs it (a 12.5° jump).

Reading of the paper's constants (docs/paper-corrections.md; the printed values taken in SI units would give a
null-space step of 10²–10⁴ rad):

- The guarded distances d (CCP or link surface, ``problem.distances``) enter each criterion in units
  of that criterion's own reference length, so F and U are dimensionless and z = gain · ∂(·)/∂θ is in
  rad for a dimensionless gain:
- MXDC (eq. 10–11): ``F = Σ d_ref/d``, d_ref the clearance the mode guards (``problem.d0``: 15 mm
  from a CCP, 10 mm link surface) unless given; ``z = −ψ ∂F/∂θ`` with ψ = ψ_max·k/n_g, ψ_max = 0.4.
  The sign is the one that *increases* distance ("maximum distance"; eq. 11 as printed would
  maximise Σ 1/d and pull the links onto the obstacle).
- RPF (eq. 12–14): ``U = Σ ½ η (ρ0/ρ − 1)²`` for ρ ≤ ρ0, else 0 — the paper's potential with lengths in
  units of its distance of influence ρ0 = 0.02 m; η = 0.3; ``z = Σ R_p = −∂U/∂θ``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mjredund.params import Params, choice, integer, number
from mjredund.solvers.base import Result, StepOutcome, walk
from mjredund.solvers.linalg import Chain, forward_small, gpm_step_small, guards_small, pinv_apply_small
from mjredund.task import Problem

# Largest joint move of the null-space term in one reference [rad]: near the obstacle 1/d and 1/ρ
# grow without bound, and with the pose part (≤ ~3.5° here) a step must stay under the 10° rule.
MAX_NULL_STEP = math.radians(6.0)

# z(d, grad_d, k) -> [n] [rad]: the null-space input of eq. 8 at reference k, from the guarded
# distances [g] [m] and their gradient [g][n] [m/rad] (Python floats: see linalg's small path).
Criterion = Callable[[list, list, int], list]


@dataclass(frozen=True)
class MxdcParams(Params):
    """GPM with the Maximum Distance Criterion.

    psi_max: ψ at k = n_g; ψ = psi_max·k/n_g (paper: 0.4), dimensionless (F is dimensionless).
    psi_schedule: ramp, the paper's ψ = psi_max·k/n_g; constant, ψ = psi_max at every k.
    d_ref: length [m] that makes F = Σ d_ref/d dimensionless; None: the mode's d0.
    tol: pose accuracy aimed at within a step [m for x, y; rad for φ], well inside ε_d.
    max_iterations: eq. 8 plus pose corrections per step, at most.
    max_null_step: the null-space term (I − J⁺J) z is scaled down to move no joint more than this [rad].
    """

    psi_max: float = number(0.4, 0.0, 1e3)
    psi_schedule: str = choice("ramp", ("ramp", "constant"))
    d_ref: float | None = number(None, 0.0, 10.0, low_open=True, unit="m", optional=True)
    tol: float = number(1e-6, 0.0, 1e-2, low_open=True, unit="m, rad")
    max_iterations: int = integer(20, 1, 10_000)
    max_null_step: float = number(MAX_NULL_STEP, 0.0, math.pi, low_open=True, unit="rad")


@dataclass(frozen=True)
class RpfParams(Params):
    """GPM with the Repulsive Potential Field.

    eta: scaling factor η of the dimensionless potential (paper: 0.3).
    rho0: distance of influence ρ0 [m] (paper: 0.02).
    tol, max_iterations, max_null_step: as for MxdcParams.
    """

    eta: float = number(0.3, 0.0, 1e3)
    rho0: float = number(0.02, 0.0, 10.0, low_open=True, unit="m")
    tol: float = number(1e-6, 0.0, 1e-2, low_open=True, unit="m, rad")
    max_iterations: int = integer(20, 1, 10_000)
    max_null_step: float = number(MAX_NULL_STEP, 0.0, math.pi, low_open=True, unit="rad")


def mxdc_criterion(d, grad_d, d_ref: float) -> tuple[float, list]:
    """F = Σ d_ref/d (eq. 10, dimensionless) and ∂F/∂θ ``[n]`` from distances ``[g]`` [m] and
    their gradient ``[g][n]`` [m/rad]. Distances must be > 0. (Python floats: the hot path.)"""
    n = len(grad_d[0])
    F, dF = 0.0, [0.0] * n
    for dj, gj in zip(d, grad_d, strict=True):
        F += d_ref / dj
        w = d_ref / (dj * dj)
        for i in range(n):
            dF[i] -= w * gj[i]
    return F, dF


def rpf_potential(d, grad_d, eta: float, rho0: float) -> tuple[float, list]:
    """U = Σ ½η(ρ0/ρ − 1)² over ρ ≤ ρ0 (eq. 12, dimensionless) and ∂U/∂θ ``[n]``. ρ must be > 0."""
    n = len(grad_d[0])
    U, dU = 0.0, [0.0] * n
    for dj, gj in zip(d, grad_d, strict=True):
        if dj > rho0:
            continue
        excess = rho0 / dj - 1.0
        U += 0.5 * eta * excess * excess
        w = eta * excess * rho0 / (dj * dj)
        for i in range(n):
            dU[i] -= w * gj[i]
    return U, dU


def mxdc(params: MxdcParams, problem: Problem) -> Criterion:
    """z = −ψ_k ∂F/∂θ (eq. 11 with the sign that increases distance)."""
    d_ref = problem.d0 if params.d_ref is None else params.d_ref

    def z(d: list, grad: list, k: int) -> list:
        psi = params.psi_max * (k / problem.steps if params.psi_schedule == "ramp" else 1.0)
        return [-psi * v for v in mxdc_criterion(d, grad, d_ref)[1]]

    return z


def rpf(params: RpfParams, problem: Problem) -> Criterion:
    """z = Σ R_p = −∂U/∂θ (eq. 13–14)."""

    def z(d: list, grad: list, k: int) -> list:
        return [-v for v in rpf_potential(d, grad, params.eta, params.rho0)[1]]

    return z


def _pose_change(pose: list, ref: list) -> list:
    """``x_d − x`` with the angle wrapped (task.pose_error, negated, in floats)."""
    dphi = (ref[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi
    return [ref[0] - pose[0], ref[1] - pose[1], dphi]


def solve_gpm(problem: Problem, criterion: Criterion, tol: float, max_iterations: int,
              max_null_step: float, method: str, params: dict) -> Result:
    """Walk the references with eq. 8 closed-loop and the null-space input ``criterion``."""
    chain = Chain.of(problem)
    refs = problem.references

    def step(k: int, q_prev: np.ndarray) -> StepOutcome:
        ref = refs[k].tolist()
        q = q_prev.tolist()
        xs, ys, us, pose, J = forward_small(chain, q)
        d, grad = guards_small(chain, xs, ys, us)
        if min(d) <= 0:
            return StepOutcome(q_prev, 0, f"guarded distance {min(d) * 1e3:.2f} mm ≤ 0 at the start of "
                                          f"the step: the criterion is undefined inside the obstacle")
        dq = gpm_step_small(J, _pose_change(pose, ref), criterion(d, grad, k), max_null_step)
        q = [a + b for a, b in zip(q, dq, strict=True)]
        for it in range(1, max_iterations + 1):
            _, _, _, pose, J = forward_small(chain, q)
            dx = _pose_change(pose, ref)
            if max(abs(v) for v in dx) <= tol or it == max_iterations:
                return StepOutcome(np.array(q), it)
            q = [a + b for a, b in zip(q, pinv_apply_small(J, dx), strict=True)]
        raise AssertionError("unreachable")

    return walk(problem, method, params, step)


def solve_mxdc(problem: Problem, params: MxdcParams | None = None, rng=None) -> Result:
    """GPM with MXDC (paper §3.1.1). ``rng`` is unused: the method is deterministic."""
    params = MxdcParams() if params is None else params
    record = {**params.record(), "d_ref": problem.d0 if params.d_ref is None else params.d_ref}
    return solve_gpm(problem, mxdc(params, problem), params.tol, params.max_iterations,
                     params.max_null_step, "gpm-mxdc", record)


def solve_rpf(problem: Problem, params: RpfParams | None = None, rng=None) -> Result:
    """GPM with RPF (paper §3.1.2). ``rng`` is unused: the method is deterministic."""
    params = RpfParams() if params is None else params
    return solve_gpm(problem, rpf(params, problem), params.tol, params.max_iterations,
                     params.max_null_step, "gpm-rpf", params.record())
