"""The GA strategy (paper §4): one genetic algorithm per reference step, fitness eq. 22, constraints eq. 23.

At step k the variables are the joint angles (eq. 20) inside the box θ_{k−1} ± Δθ (eq. 21), cut to the
joints' ranges where the arm has them (the paper's arm has none); the fitness
is the joint displacement Σ|θ − θ_{k−1}| (eq. 22); the constraints (eq. 23, componentwise, as ε_d
is read everywhere here) are

- pose: |x − x_d| ≤ 1 mm, |y − y_d| ≤ 1 mm, |φ − φ_d| ≤ 0.1° (``problem.tolerance``);
- clearance: min of ``problem.distances`` ≥ ``problem.d0`` (ccp: the CCPs' d_p ≥ 15 mm; links: surface
  clearance of links 1 … n−1 ≥ 10 mm);
- tool: the tool capsule's surface distance ≥ −0.5 mm (the requirement's ``tool_allowance``). The pose tolerance
  alone does not give this: a tip 1 mm inside the contour puts the tool's rounded end 1 mm into the obstacle. So it
  is a third constraint, in both modes.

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
repair ccp 13.22 rad / links 13.93 rad, all 120 steps, median 8 generations; without, the GA creeps onto the
tube by selection alone (median 30 generations) but its solutions are far from the least displacement, and
it stops infeasible at step 46 (100 generations, 7.4 rad by then against 4.7 with repair) or step 53 (1000
generations, 8.5 rad against 5.5), in a corner of the box from which no configuration within Δθ meets the pose.

A step's whole generation loop runs compiled (``evolve_step``): scores and repair from core_kernels,
the operators of ga_operators, randomness drawn from ``rng`` itself, so the same seed gives the same
result bit for bit. Per generation: one pass over the children for the scores, plus ``repair_iterations``
Gauss–Newton passes; elites keep their scores.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from mjredund import chain, failures
from mjredund import core_kernels as ck
from mjredund.core import core_of
from mjredund.errors import ParameterError
from mjredund.params import Params, angles, flag, integer, number
from mjredund.solvers import ga_operators as ops
from mjredund.solvers.base import Result, StepOutcome, walk
from mjredund.task import MAX_JOINT_STEP, Problem

# Paper §5: the GA's box half-widths for the 4-DOF seed arm.
PAPER_DELTA_THETA = tuple(math.radians(d) for d in (4.0, 7.0, 8.0, 4.0))
# Any other planar n: the same half-width for every joint, the mean of the paper's (5.75°), unless set.
DEFAULT_DELTA_THETA = math.radians(5.75)
# A spatial arm (all six pose rows): the task's own per-step limit, 10°. The paper sized its boxes for a
# planar arm whose joints each turn about 3° a step; on the Panda's flagship task joint 5 turns 6.4° a step
# in every method that completes it, so no box narrower than that holds a solution, and a box wider than
# 10° only adds moves the contract forbids.
SPATIAL_DELTA_THETA = MAX_JOINT_STEP
DEFAULT_SEED = 0  # used when solve() gets no rng
_DAMPING = 1e-12  # [m², m, 1] added to the diagonal of J Jᵀ in the repair


@dataclass(frozen=True)
class GAParams(Params):
    """Settings of the per-step GA. Angles in [rad].

    ``delta_theta``: box half-widths Δθ (eq. 21), one per joint; None = the paper's [4°, 7°, 8°, 4°] for
    the planar n = 4, DEFAULT_DELTA_THETA for every joint of another planar arm, SPATIAL_DELTA_THETA for
    every joint of a spatial one. The box is cut to the joints' ranges.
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

    def box(self, n: int, spatial: bool = False) -> np.ndarray:
        """Half-widths Δθ for an n-joint arm, planar or ``spatial``, ``(n,)`` [rad]."""
        if self.delta_theta is None:
            if spatial:
                return np.full(n, SPATIAL_DELTA_THETA)
            return np.array(PAPER_DELTA_THETA if n == 4 else (DEFAULT_DELTA_THETA,) * n)
        if len(self.delta_theta) != n:
            raise ParameterError(f"`delta_theta` has {len(self.delta_theta)} entries, the arm has {n} joints")
        return np.array(self.delta_theta)




class GASettings(NamedTuple):
    """What one step's compiled GA reads of the problem and the parameters."""

    tol: np.ndarray  # (m,) ε_d per pose row
    d0: float  # [m]
    scale: np.ndarray  # (m + 2,) of the constraints: ε_d, d0, the tool's allowance
    population: int
    elite: int
    n_cross: int  # crossover children per generation
    tournament: int
    mutation_scale: float
    mutation_rate: float
    max_generations: int
    stall_generations: int
    stall_tolerance: float
    repair_iterations: int  # 0: no repair
    low: np.ndarray  # (n,) joint ranges [rad], −inf/inf where a joint has none
    high: np.ndarray


@dataclass(frozen=True)
class Generation:
    """One generation: the population and its scores. ``violation`` 0 means feasible."""

    index: int
    x: np.ndarray  # (pop, n) [rad]
    fitness: np.ndarray  # (pop,) [rad]
    g: np.ndarray  # (pop, m + 2) constraint values, ≤ 0 when met
    violation: np.ndarray  # (pop,)
    rank: np.ndarray  # (pop,) Deb rank, 0 = best


@ck.compiled
def _fix(core, w, x, ref, repair_iterations, lower, upper):
    """Lamarckian repair in place; a repaired child that left the box is bounced back (it may then
    miss ε_d and rank low)."""
    if repair_iterations > 0:
        ck.repair_into(core, w, x, ref, repair_iterations, _DAMPING)
        ops.bounce_back(x, lower, upper)


@ck.compiled
def _scores(core, w, x, centre, ref, tol, d0, scale):
    f, g = ck.population_scores(core, w, x, centre, ref, tol, d0)
    return f, g, ops.constraint_violation(g, scale)


@ck.compiled
def evolve_step(core, w, ref, centre, half, settings, trace, rng):
    """The GA of one step around ``centre`` (n,) toward ``ref`` (12,), every generation compiled, until
    ``max_generations`` or a stall; ``settings`` a :class:`GASettings`.

    Returns the last generation (x, fitness, g, violation, rank), its index, and, if ``trace``, every
    generation's x, fitness, g, violation and rank stacked ``(generations + 1, pop, …)`` (else empty).
    """
    (tol, d0, scale, population, elite, n_cross, tournament, mutation_scale, mutation_rate, max_generations,
     stall_generations, stall_tolerance, repair_iterations, low, high) = settings
    n = len(centre)
    c = scale.shape[0]
    # A joint's range is a hard limit of the task: the box stops at it.
    lower, upper = np.maximum(centre - half, low), np.minimum(centre + half, high)
    width = upper - lower
    n_child = population - elite
    x = ops.uniform_population(lower, upper, population, rng)
    _fix(core, w, x, ref, repair_iterations, lower, upper)
    f, g, cv = _scores(core, w, x, centre, ref, tol, d0, scale)
    size = max_generations + 1 if trace else 0
    tx, tf, tg = np.empty((size, population, n)), np.empty((size, population)), np.empty((size, population, c))
    tcv, trank = np.empty((size, population)), np.empty((size, population), dtype=np.int64)
    best = np.full(max_generations + 1, np.inf)  # best feasible fitness of each generation
    gen = 0
    while True:
        rank = ops.deb_rank(f, cv)
        b = np.argmin(rank)
        if cv[b] <= 0:
            best[gen] = f[b]
        if trace:
            tx[gen], tf[gen], tg[gen], tcv[gen], trank[gen] = x, f, g, cv, rank
        if gen >= max_generations:
            break
        s = stall_generations
        if gen >= s and np.isfinite(best[gen]) and best[gen - s] - best[gen] <= stall_tolerance:
            break
        gen += 1
        keep = np.argsort(rank)[:elite]
        win = ops.tournament(rank, n_cross * 2 + (n_child - n_cross), tournament, rng)
        kids = np.empty((n_child, n))
        kids[:n_cross] = ops.crossover_single_point(x[win[:n_cross]], x[win[n_cross:2 * n_cross]], rng)
        sigma = mutation_scale * width * max(0.0, 1.0 - gen / max_generations)
        kids[n_cross:] = ops.mut_gauss(x[win[2 * n_cross:]], sigma, mutation_rate, lower, upper, rng)
        _fix(core, w, kids, ref, repair_iterations, lower, upper)
        kf, kg, kcv = _scores(core, w, kids, centre, ref, tol, d0, scale)
        x = np.concatenate((x[keep], kids))
        f = np.concatenate((f[keep], kf))
        g = np.concatenate((g[keep], kg))
        cv = np.concatenate((cv[keep], kcv))
    return x, f, g, cv, rank, gen, tx[:gen + 1], tf[:gen + 1], tg[:gen + 1], tcv[:gen + 1], trank[:gen + 1]


class StepGA:
    """The per-step GA of one problem and parameter set; ``run(k, centre, rng)`` evolves step k."""

    def __init__(self, problem: Problem, params: GAParams):
        p = params
        self.problem = problem
        self.core = core_of(problem)
        self.work = ck.core_work(self.core)
        self.refs = list(problem.pose_references)  # rows taken once: an index per step costs a view
        self.half = p.box(problem.arm.n, spatial=len(problem.rows) == len(chain.POSE_ROWS))
        self.tol = np.asarray(problem.tolerance, dtype=float)
        # constraint scales: ε_d per pose row, d0, and the tool's 0.5 mm.
        scale = np.concatenate([self.tol, [problem.d0, -problem.requirement.tool_allowance]])
        n_child = p.population - p.elite
        self.settings = GASettings(self.tol, float(problem.d0), scale, p.population, p.elite,
                                   int(round(p.crossover_fraction * n_child)), p.tournament, p.mutation_scale,
                                   p.mutation_rate, p.max_generations, p.stall_generations, p.stall_tolerance,
                                   p.repair_iterations if p.repair else 0,
                                   *np.ascontiguousarray(problem.arm.joint_ranges.T, dtype=float))

    def run(self, k: int, centre: np.ndarray, rng: np.random.Generator,
            trace: bool = False) -> tuple[Generation, list[Generation]]:
        """The last generation of step k around ``centre`` ``(n,)`` and, if ``trace``, all of them."""
        out = evolve_step(self.core, self.work, self.refs[k], centre, self.half, self.settings, trace, rng)
        last = Generation(out[5], *out[:5])
        history = [Generation(i, *(a[i] for a in out[6:])) for i in range(len(out[6]))]
        return last, history


def describe_violation(g: np.ndarray, problem: Problem) -> str:
    """Which constraints the constraint vector ``g`` (m + 2,) breaks, in words."""
    parts = []
    m = len(problem.rows)
    if np.any(g[:m] > 0):
        e = g[:m] + problem.tolerance
        words = ", ".join(f"{v * 1e3:.3f} mm" if row in chain.POSE_ROWS[:3] else f"{math.degrees(v):.3f}°"
                          for row, v in zip(problem.rows, e, strict=True))
        parts.append(f"pose outside ε_d (|e| = {words})")
    if g[m] > 0:
        parts.append(f"{problem.requirement.guard.noun} clearance {(problem.d0 - g[m]) * 1e3:.2f} mm "
                     f"< d0 = {problem.d0 * 1e3:g} mm")
    if g[m + 1] > 0:
        tool = problem.requirement.tool_allowance
        parts.append(f"tool clearance {(tool - g[m + 1]) * 1e3:.2f} mm < {tool * 1e3:g} mm")
    return "; ".join(parts)


def solve(problem: Problem, params: GAParams | None = None, rng: np.random.Generator | None = None) -> Result:
    """Run one GA per reference step; ``rng`` None means ``np.random.default_rng(DEFAULT_SEED)``."""
    params = GAParams() if params is None else params
    if not isinstance(params, GAParams):
        raise ParameterError(f"ga takes GAParams, not {type(params).__name__}")
    rng = np.random.default_rng(DEFAULT_SEED) if rng is None else rng
    ga = StepGA(problem, params)
    # The first call loads the kernels from numba's cache (or compiles them): not in a step's time, and
    # on a Generator of its own, so ``rng``'s stream is untouched.
    ga.run(problem.steps, problem.arm.home.astype(float), np.random.default_rng(0))

    def step(k: int, q_prev: np.ndarray) -> StepOutcome:
        last, _ = ga.run(k, q_prev, rng)
        b = int(np.argmin(last.rank))
        if last.violation[b] > 0:
            return StepOutcome(last.x[b], last.index,
                               failures.GA_STALL(generations=last.index,
                                                 broken=describe_violation(last.g[b], problem)))
        return StepOutcome(last.x[b].copy(), last.index)

    record = params.record()
    record["delta_theta"] = ga.half.tolist()
    return walk(problem, "ga", record, step)
