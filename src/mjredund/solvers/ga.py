"""The GA strategy (paper §4): one genetic algorithm per reference step, fitness eq. 22, constraints eq. 23.

At step k the variables are the joint angles (eq. 20) inside the box θ_{k−1} ± Δθ (eq. 21); the fitness
is the joint displacement Σ|θ − θ_{k−1}| (eq. 22); the constraints (eq. 23, componentwise, as ε_d
is read everywhere here) are

- pose: |x − x_d| ≤ 1 mm, |y − y_d| ≤ 1 mm, |φ − φ_d| ≤ 0.1° (``problem.tolerance``);
- clearance: min of ``problem.distances`` ≥ ``problem.d0`` (ccp: the CCPs' d_p ≥ 15 mm; links: surface
  clearance of links 1 … n−1 ≥ 10 mm);
- tool: the tool capsule's surface distance ≥ −0.5 mm (``task.TOOL_CLEARANCE``). The pose tolerance alone does
  not give this: a tip 1 mm inside the contour puts the tool's rounded end 1 mm into the obstacle. So it is a third
  constraint, in both modes.

Constraint handling is Deb's rules (feasible before infeasible; feasible by fitness, infeasible by total
violation, each constraint normalised by its own tolerance). Each generation keeps ``elite`` individuals
unchanged, fills the rest with tournament winners' children: a ``crossover_fraction`` by single-point
crossover, the others by Gaussian mutation whose σ shrinks linearly with the generation (MATLAB's
``mutationgaussian``), bounced back into the box. A step stops on ``max_generations`` or when the best
feasible fitness has improved by less than ``stall_tolerance`` over ``stall_generations`` generations. If no
individual is feasible when it stops, the run stops at that step and names the violated constraints.

Lamarckian repair (``repair=True``, the default; ``repair=False`` is the pure GA). The feasible set of a
step is a 2 mm × 2 mm × 0.2° tube around a 1-D self-motion curve inside the 4-D box: a uniform sample of
the box lands in it with probability 7e-5 (seed task, step 1). With repair, every new individual (initial,
crossover or mutation child) is first moved toward the task manifold by ``repair_iterations`` Gauss–Newton
steps Δθ = −J⁺ e (the pose Jacobian's pseudoinverse, batched over the population) and the repaired genes
replace the child's; selection, elitism, crossover and mutation are unchanged, and the GA searches the
self-motion curve for the least displacement under the clearance constraints. Seed task, seed 1: with
repair ccp 13.22 rad / links 13.92 rad, all 120 steps, median 9 generations; without, the GA creeps onto the
tube by selection alone (median 24 generations) but its solutions are far from the least displacement, and
it stops infeasible at step 11 (100 generations) or step 54 (1000 generations, 8.4 rad by then against 5.6
with repair), in a corner of the box from which no configuration within Δθ meets the pose.

Cost per generation: one batched FK of the children for the scores, plus ``repair_iterations`` batched FK
and Jacobians for the repair; elites keep their scores.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from mjredund.errors import ParameterError
from mjredund.params import Params, angles, flag, integer, number
from mjredund.solvers import ga_operators as ops
from mjredund.solvers.base import Result, StepOutcome, walk
from mjredund.task import MAX_JOINT_STEP, TOOL_CLEARANCE, Problem

# Paper §5: the GA's box half-widths for the 4-DOF seed arm.
PAPER_DELTA_THETA = tuple(math.radians(d) for d in (4.0, 7.0, 8.0, 4.0))
# Any other n: the same half-width for every joint, the mean of the paper's (5.75°), unless set.
DEFAULT_DELTA_THETA = math.radians(5.75)
DEFAULT_SEED = 0  # used when solve() gets no rng
_DAMPING = 1e-12 * np.eye(3)  # [m², m, 1] added to J Jᵀ in the repair


@dataclass(frozen=True)
class GAParams(Params):
    """Settings of the per-step GA. Angles in [rad].

    ``delta_theta``: box half-widths Δθ (eq. 21), one per joint; None = the paper's [4°, 7°, 8°, 4°] for
    n = 4, else DEFAULT_DELTA_THETA for every joint.
    ``mutation_scale``: σ at generation 0 as a fraction of the box width 2Δθ; σ shrinks linearly to 0 at
    ``max_generations``. ``mutation_rate``: probability of each further gene mutating (one always does).
    """

    population: int = integer(50, 2, 10_000)
    tournament: int = integer(4, 1, 10_000)
    elite: int = integer(5, 0, 10_000)
    crossover_fraction: float = number(0.8, 0.0, 1.0)
    mutation_scale: float = number(0.1, 0.0, 10.0)
    mutation_rate: float = number(0.25, 0.0, 1.0)
    max_generations: int = integer(100, 1, 10_000)
    stall_generations: int = integer(5, 1, 10_000)
    stall_tolerance: float = number(1e-5, 0.0, 1.0, unit="rad")
    delta_theta: tuple[float, ...] | None = angles(None, 0.0, MAX_JOINT_STEP)
    repair: bool = flag(True)
    repair_iterations: int = integer(2, 0, 100)

    def check(self) -> None:
        if self.elite >= self.population:
            raise ParameterError(f"`elite` must be smaller than `population` ({self.population}), "
                                 f"it is {self.elite}")

    def box(self, n: int) -> np.ndarray:
        """Half-widths Δθ for an n-joint arm, ``(n,)`` [rad]."""
        if self.delta_theta is None:
            return np.array(PAPER_DELTA_THETA if n == 4 else (DEFAULT_DELTA_THETA,) * n)
        if len(self.delta_theta) != n:
            raise ParameterError(f"`delta_theta` has {len(self.delta_theta)} entries, the arm has {n} joints")
        return np.array(self.delta_theta)


class StepEvaluator:
    """Fitness, constraints and repair of one step, for a whole population in one batched FK.

    It computes what ``problem.pose_error``, ``problem.distances`` and the link capsule distances compute
    (tests/test_ga.py checks them against each other), fused to one cos/sin of the population per call.
    """

    def __init__(self, problem: Problem, k: int, centre: np.ndarray):
        arm = problem.arm
        self.arm = arm
        self.centre = np.asarray(centre, dtype=float)
        self.ref = problem.references[k]
        self.tol = problem.tolerance
        self.d0 = problem.d0
        self.ccp_mode = problem.clearance == "ccp"
        # constraint scales: ε_d per pose component, d0, and the tool's 0.5 mm.
        self.scale = np.concatenate([self.tol, [self.d0, -TOOL_CLEARANCE]])

    def _fk(self, x: np.ndarray):
        """Link angles ``(P, n)``, their cos and sin, joint x and y ``(P, n + 1)`` (x and y apart: no stacking)."""
        arm = self.arm
        s = arm.base_yaw + np.cumsum(x, axis=1)
        c, sn = np.cos(s), np.sin(s)
        jx = np.empty((len(x), arm.n + 1))
        jy = np.empty((len(x), arm.n + 1))
        jx[:, 0], jy[:, 0] = arm.base
        np.cumsum(arm.lengths * c, axis=1, out=jx[:, 1:])
        np.cumsum(arm.lengths * sn, axis=1, out=jy[:, 1:])
        jx[:, 1:] += arm.base[0]
        jy[:, 1:] += arm.base[1]
        return s, c, sn, jx, jy

    def _pose_error(self, s, jx, jy) -> np.ndarray:
        err = np.empty((len(s), 3))
        err[:, 0] = jx[:, -1] - self.ref[0]
        err[:, 1] = jy[:, -1] - self.ref[1]
        err[:, 2] = (s[:, -1] - self.ref[2] + np.pi) % (2 * np.pi) - np.pi
        return err

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fitness ``(P,)`` [rad] and constraints g ≤ 0 ``(P, 5)``: |e| − ε_d (3), d0 − min d, −0.5 mm − d_tool."""
        arm = self.arm
        s, c, sn, jx, jy = self._fk(x)
        g = np.empty((len(x), 5))
        g[:, :3] = np.abs(self._pose_error(s, jx, jy)) - self.tol
        ox, oy = arm.obstacle_centre
        rx, ry = ox - jx[:, :-1], oy - jy[:, :-1]  # obstacle centre from each joint, (P, n)
        t = np.clip(rx * c + ry * sn, arm.capsule_start, arm.capsule_end)  # closest point on each capsule axis
        link_d = np.hypot(rx - t * c, ry - t * sn) - arm.capsule_radius - arm.obstacle_radius
        if self.ccp_mode:
            cl, off = arm.ccp_links, arm.ccp_offsets
            guarded = np.hypot(rx[:, cl] - off * c[:, cl], ry[:, cl] - off * sn[:, cl]) - arm.obstacle_radius
        else:
            guarded = link_d[:, :-1]
        g[:, 3] = self.d0 - np.min(guarded, axis=1)
        g[:, 4] = TOOL_CLEARANCE - link_d[:, -1]
        return np.sum(np.abs(x - self.centre), axis=1), g

    def repair(self, x: np.ndarray, iterations: int) -> np.ndarray:
        """Gauss–Newton toward the reference pose: x ← x − J⁺ e, ``iterations`` times, ``(P, n)``."""
        jac = np.empty((len(x), 3, self.arm.n))
        jac[:, 2] = 1.0
        for _ in range(iterations):
            s, _, _, jx, jy = self._fk(x)
            err = self._pose_error(s, jx, jy)
            jac[:, 0] = jy[:, :-1] - jy[:, -1:]  # ∂x/∂θ_i = −(y_tip − y_i)
            jac[:, 1] = jx[:, -1:] - jx[:, :-1]  # ∂y/∂θ_i = x_tip − x_i
            jt = np.swapaxes(jac, 1, 2)
            # A whisker of damping keeps J Jᵀ invertible at a stretched-out singularity; elsewhere it is nil.
            x = x - (jt @ np.linalg.solve(jac @ jt + _DAMPING, err[..., None]))[..., 0]
        return x


@dataclass(frozen=True)
class Generation:
    """One generation: the population and its scores. ``violation`` 0 means feasible."""

    index: int
    x: np.ndarray  # (pop, n) [rad]
    fitness: np.ndarray  # (pop,) [rad]
    g: np.ndarray  # (pop, 5) constraint values, ≤ 0 when met
    violation: np.ndarray  # (pop,)
    rank: np.ndarray  # (pop,) Deb rank, 0 = best


def evolve(ev: StepEvaluator, lower: np.ndarray, upper: np.ndarray, params: GAParams,
           rng: np.random.Generator) -> Iterator[Generation]:
    """The GA of one step as an endless stream of generations (the caller decides when to stop)."""
    p = params
    n_child = p.population - p.elite
    n_cross = int(round(p.crossover_fraction * n_child))
    width = upper - lower

    def score(x):
        f, g = ev.evaluate(x)
        return f, g, ops.constraint_violation(g, ev.scale)

    def fix(x):
        if p.repair and p.repair_iterations:
            # A repaired child that left the box is bounced back; it may then miss ε_d and rank low.
            x = ops.bounce_back(ev.repair(x, p.repair_iterations), lower, upper)
        return x

    x = fix(ops.uniform_population(lower, upper, p.population, rng))
    f, g, cv = score(x)
    gen = 0
    while True:
        rank = ops.deb_rank(f, cv)
        yield Generation(gen, x, f, g, cv, rank)
        gen += 1
        order = np.argsort(rank)
        elite = order[:p.elite]
        win = ops.tournament(rank, n_cross * 2 + (n_child - n_cross), p.tournament, rng)
        kids_x = ops.crossover_single_point(x[win[:n_cross]], x[win[n_cross:2 * n_cross]], rng)
        sigma = p.mutation_scale * width * max(0.0, 1.0 - gen / p.max_generations)
        kids_m = ops.mut_gauss(x[win[2 * n_cross:]], sigma, p.mutation_rate, lower, upper, rng)
        kids = fix(np.concatenate([kids_x, kids_m]))
        kf, kg, kcv = score(kids)
        x = np.concatenate([x[elite], kids])
        f = np.concatenate([f[elite], kf])
        g = np.concatenate([g[elite], kg])
        cv = np.concatenate([cv[elite], kcv])


def run_step(ev: StepEvaluator, lower: np.ndarray, upper: np.ndarray, params: GAParams,
             rng: np.random.Generator) -> tuple[Generation, int]:
    """Evolve until max generations or stall; the last generation and the generations run."""
    best_hist: list[float] = []
    for gen in evolve(ev, lower, upper, params, rng):
        b = int(np.argmin(gen.rank))
        best_hist.append(gen.fitness[b] if gen.violation[b] <= 0 else math.inf)
        if gen.index >= params.max_generations:
            break
        s = params.stall_generations
        if len(best_hist) > s and math.isfinite(best_hist[-1]) \
                and best_hist[-1 - s] - best_hist[-1] <= params.stall_tolerance:
            break
    return gen, gen.index


def describe_violation(g: np.ndarray, ev: StepEvaluator) -> str:
    """Which constraints the constraint vector ``g`` (5,) breaks, in words."""
    parts = []
    if np.any(g[:3] > 0):
        e = g[:3] + ev.tol
        parts.append(f"pose outside ε_d (|e| = {e[0] * 1e3:.3f} mm, {e[1] * 1e3:.3f} mm, "
                     f"{math.degrees(e[2]):.3f}°)")
    if g[3] > 0:
        what = "CCP clearance" if ev.ccp_mode else "link clearance"
        parts.append(f"{what} {(ev.d0 - g[3]) * 1e3:.2f} mm < d0 = {ev.d0 * 1e3:g} mm")
    if g[4] > 0:
        parts.append(f"tool clearance {(TOOL_CLEARANCE - g[4]) * 1e3:.2f} mm < {TOOL_CLEARANCE * 1e3:g} mm")
    return "; ".join(parts)


def solve(problem: Problem, params: GAParams | None = None, rng: np.random.Generator | None = None) -> Result:
    """Run one GA per reference step; ``rng`` None means ``np.random.default_rng(DEFAULT_SEED)``."""
    params = GAParams() if params is None else params
    if not isinstance(params, GAParams):
        raise ParameterError(f"ga takes GAParams, not {type(params).__name__}")
    rng = np.random.default_rng(DEFAULT_SEED) if rng is None else rng
    half = params.box(problem.arm.n)

    def step(k: int, q_prev: np.ndarray) -> StepOutcome:
        ev = StepEvaluator(problem, k, q_prev)
        last, gens = run_step(ev, q_prev - half, q_prev + half, params, rng)
        b = int(np.argmin(last.rank))
        if last.violation[b] > 0:
            return StepOutcome(last.x[b], gens, f"no individual satisfies the constraints after {gens} "
                                                f"generations; the best breaks: {describe_violation(last.g[b], ev)}")
        return StepOutcome(last.x[b].copy(), gens)

    record = params.record()
    record["delta_theta"] = half.tolist()
    return walk(problem, "ga", record, step)
