"""The globally least total joint displacement path: dynamic programming on the self-motion curves.

Beyond the paper. Every step's configurations that meet the pose exactly form a curve, parameterised by
θ1 and the elbow branch (:mod:`mjredund.selfmotion`). A dynamic programme over a grid of θ1 on both
branches, nodes that break the clearance mode's requirement dropped and every joint limited to
MAX_JOINT_STEP per step, finds the path from θ0 of least Σ_k Σ_i |θ_i(k) − θ_i(k−1)|: the global
optimum up to the discretisation.
The requirement a node must meet is the mode's whole one (``Requirement.planned_needs``): ccp, every CCP
≥ d0 and links 1..n−1 clear of the obstacle (≥ LINK_TOUCH_MARGIN); links, links 1..n−1 ≥ d0. Its
margin, the least of (distance − what it must keep) over those guards, is ≥ 0 exactly when the node is
allowed. A joint range narrower than a full turn is kept too (each wrapped angle has one representative
inside it, and a move may not cross its gap); a wider one is only checked on the result.
A pure grid would be biased: the least L1 move between two poses holds one joint still (or rides the
clearance boundary), which a grid can only approximate, paying up to a cell's worth of motion at every
step. So besides its nodes the programme keeps exact off-grid states: the points that hold a joint of a
state still, and the points on the clearance boundary, each cell keeping the cheapest one nearest it.
The refinement re-runs the same programme in a tube of θ1 around the path with ever finer spacing until
``refine_tol``; the tube contains the path, so the cost never rises, and since the whole path moves at
once (not one step at a time) the L1 cost's kinks do not stall it. Every configuration is computed in
closed form, so the pose is met to rounding error (~1e-15).
The programme itself (a loop over steps, states and transitions) is compiled with numba: the section at
the bottom of this file mirrors selfmotion's closed forms and clearance's distances for one
configuration at a time (tests/test_optimal.py holds them to the numpy originals).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from mjredund import chain_kernels as ck
from mjredund import clearance, failures, selfmotion
from mjredund.errors import ParameterError
from mjredund.failures import FailureKind
from mjredund.params import Params, flag, integer, number
from mjredund.solvers.base import Result
from mjredund.spatial_task import SpatialProblem
from mjredund.task import MAX_JOINT_STEP, Problem, wrap_angle

# The programme keeps ~150 bytes per (step, θ1 node, off-grid slot), measured: this bounds it near 2 GiB.
MAX_PROGRAMME_CELLS = 12_000_000
_TUBE_SHRINK = 4.0  # each refinement level divides the θ1 spacing by this (8: 15 % faster, but on rough
# landscapes it settles in worse local optima, e.g. 0.04 rad above 4 on a generated task)
_MIN_GAIN = 1e-9  # [rad] a pass that gains less ends its level
_MAX_PASSES = 30  # re-centred tube programmes per refinement level, at most
_TUBE_SUBSLOTS = 4  # off-grid slots per tube cell
_FOLD_SIN = math.sin(math.radians(30.0))  # |sin θ3| below which a tube holds both branches' nodes
_LIMIT_SLACK = 1e-12  # [rad] so that a grid move of exactly MAX_JOINT_STEP counts as allowed
# Every state of the programme (node, hold or boundary point) keeps at least this margin [m], so that
# rounding in numpy's recomputation of the path cannot push it out.
_INSIDE = 1e-12
_BOUNDARY_TOL = 2e-13  # [rad] boundary points are bisected to this far from the clearance boundary


@dataclass(frozen=True)
class OptimalParams(Params):
    """Discretisation and refinement of the dynamic programme.

    grid: θ1 nodes over a full turn (spacing 2π / grid [rad]), one at θ0's θ1; ≥ 36 so that one
        grid move fits in MAX_JOINT_STEP.
    subslots: off-grid states kept per grid cell (their θ1 resolution is 2π / (grid · subslots)).
    refine: whether to refine the grid optimum continuously (the tube programmes).
    refine_tol: finest θ1 spacing of the refinement [rad], below the first tube's (π / grid). At 1e-9
        the refined cost is the same from grids of 45, 90 and 180 nodes to ~1e-8 rad; at 1e-6 it still
        differs by ~5e-6 rad.
    tube: tube half-width in nodes; a level of spacing s spans ±tube · s around the path, and the
        next level's spacing is s / 4.
    """

    grid: int = integer(90, 36, 720)
    subslots: int = integer(16, 1, 64)
    refine: bool = flag(True)
    refine_tol: float = number(1e-9, 0.0, math.pi / 36, low_open=True, unit="rad")
    tube: int = integer(8, 1, 64)

    def check(self) -> None:
        if self.refine_tol > math.pi / self.grid:
            raise ParameterError(f"`refine_tol` must be at most half the grid spacing, π/grid = "
                                 f"{math.pi / self.grid:.4g} rad, it is {self.refine_tol!r}")


@dataclass(frozen=True, eq=False)
class Plan:
    """The optimum and how it was found; ``q`` is the unwrapped path ``(k + 1, n)``, k = 0 first."""

    q: np.ndarray
    cost: float  # [rad] Σ|Δθ| as the last programme accumulated it (the tests recompute it from q)
    grid_cost: float  # [rad] the grid programme's optimum, before refinement
    passes: int  # tube programmes run by the refinement
    failed_step: int | None = None
    message: str = "ok"
    failure_kind: FailureKind | None = None


class _Task(NamedTuple):
    """The problem as the compiled programme reads it (one record of arrays and numbers).

    geometry: l1..l4, base x, y [m], base yaw [rad], obstacle centre x, y and radius [m], ``(10,)``;
    ccp_links, ccp_offsets ``(c,)``: the CCPs guarded (none in links mode) and ccp_need [m] each must
    keep; caps ``(3, n − 1)``: capsule start, end and radius [m] of links 1..n−1, and link_need [m]
    each must keep; wrists ``(K, 3)``: for steps 1 … K the wrist point (the last joint) relative to the
    base [m] and the tool angle φ [rad], which fix the step's self-motion curve; ranges ``(2, 4)``: low
    and high end of each joint range the programme models [rad] (those narrower than a full turn, where
    a wrapped angle has one representative inside; −inf, inf for the others), ``(2, 0)`` if none.
    """

    geometry: np.ndarray
    ccp_links: np.ndarray
    ccp_offsets: np.ndarray
    ccp_need: float
    caps: np.ndarray
    link_need: float
    wrists: np.ndarray
    home: np.ndarray
    ranges: np.ndarray

    @classmethod
    def of(cls, problem: Problem) -> _Task:
        arm = problem.arm
        geometry = np.array([*arm.lengths, *arm.base, arm.base_yaw, *arm.obstacle_centre, arm.obstacle_radius])
        guarded = slice(0, arm.n - 1)
        caps = np.stack([arm.capsule_start[guarded], arm.capsule_end[guarded], arm.capsule_radius[guarded]])
        ccp_links, ccp_offsets = problem.requirement.planned_points(arm)
        ccp_need, link_need = problem.requirement.planned_needs(problem.d0)
        ranges = _modelled_ranges(arm)
        refs = problem.references[1:]
        wrists = np.column_stack([selfmotion.wrist_points(arm, refs) - arm.base, refs[:, 2]])
        return cls(geometry, ccp_links, ccp_offsets, float(ccp_need), np.ascontiguousarray(caps),
                   float(link_need), np.ascontiguousarray(wrists), arm.home.astype(float),
                   ranges if np.isfinite(ranges[0]).any() else np.zeros((2, 0)))

    def margin(self, q: np.ndarray) -> np.ndarray:
        """The requirement's margin [m] at configurations ``(P, 4)``, ``(P,)``: ≥ 0 where it holds."""
        q = np.ascontiguousarray(np.atleast_2d(q), dtype=float)
        return ck.requirement_margins(self.geometry, self.ccp_links, self.ccp_offsets, self.ccp_need, self.caps,
                                      self.link_need, q)


class _Grid(NamedTuple):
    """One programme's states as :func:`_dp` reads them (:func:`_programme` says what each is)."""

    origin: np.ndarray  # (K,) θ1 of node 0 at each step [rad]
    spacing: float  # [rad] between nodes
    nodes: int
    subslots: int
    cyclic: bool
    band: int
    allow: np.ndarray  # (K, 2·nodes) bool
    keep: np.ndarray  # (K, 2·nodes) bool
    limit: float  # [rad] the largest joint move of a step, with rounding's slack
    inside_margin: float  # [m] every state keeps at least this margin
    bisections: int  # of a clearance-boundary point


def _programme(task: _Task, origin: np.ndarray, spacing: float, nodes: int, subslots: int, cyclic: bool,
               band: int = 0, allow: np.ndarray | None = None, keep: np.ndarray | None = None):
    """The dynamic programme over θ1 nodes ``origin[k] + spacing · j``, j = 0 … nodes − 1, on both
    branches, with exact off-grid states beside them (:func:`_dp`).

    ``cyclic``: the nodes go once round (the global grid) and a state reaches the nodes within ``band``
    of its own; otherwise (a tube) it may reach them all. ``allow (K, 2·nodes)`` limits the nodes used;
    ``keep`` marks nodes to hold feasible whatever the rounding (the tube's current path).
    Returns θ1 ``(k,)`` and elbow ``(k,)`` of the best path over the steps reached, its cost as the
    programme accumulated it [rad], and the first step with no reachable state (or None).
    """
    steps = len(task.wrists)
    allow = np.ones((steps, 2 * nodes), bool) if allow is None else allow
    keep = np.zeros((steps, 2 * nodes), bool) if keep is None else keep
    grid = _Grid(np.ascontiguousarray(origin, dtype=float), float(spacing), int(nodes), int(subslots), bool(cyclic),
                 int(band), np.ascontiguousarray(allow), np.ascontiguousarray(keep), MAX_JOINT_STEP + _LIMIT_SLACK,
                 _INSIDE, max(1, math.ceil(math.log2(spacing / _BOUNDARY_TOL))))
    theta1, elbow, cost, reached = _dp(task, grid)
    failed = None if reached == steps else reached + 1
    return theta1, elbow, float(cost), failed


def _modelled_ranges(arm) -> np.ndarray:
    """The joint ranges narrower than a full turn, low and high ``(2, n)`` [rad]; −inf, inf for the others."""
    low, high = arm.joint_ranges[:, 0], arm.joint_ranges[:, 1]
    narrow = np.isfinite(low) & np.isfinite(high) & (high - low < 2 * np.pi)
    return np.ascontiguousarray(np.where(narrow, arm.joint_ranges.T, [[-np.inf], [np.inf]]))


def _unwrap_path(home: np.ndarray, q: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """The joint path from θ0 through configurations ``q (K, n)``: each angle's representative inside
    its modelled range (``ranges`` of :func:`_modelled_ranges`), or else the one nearest the previous step's (the
    displacement is the wrapped one), ``(K + 1, n)``."""
    path = np.empty((len(q) + 1, len(home)))
    path[0] = home
    for k in range(len(q)):
        path[k + 1] = path[k] + wrap_angle(q[k] - path[k])
    low = ranges[0]
    inside = np.isfinite(low)
    path[1:, inside] = low[inside] + np.mod(q[:, inside] - low[inside], 2 * np.pi)
    return path


def _cost(path: np.ndarray) -> float:
    return float(np.abs(np.diff(path, axis=0)).sum())


def _grid_programme(problem: Problem, task: _Task, params: OptimalParams):
    """The programme on the global θ1 grid (centred on θ0's θ1), band |Δθ1| ≤ MAX_JOINT_STEP."""
    spacing = 2 * math.pi / params.grid
    return _programme(task, np.full(problem.steps, problem.arm.home[0]), spacing, params.grid, params.subslots,
                      True, band=int(math.floor(MAX_JOINT_STEP / spacing + 1e-9)))


def _tube_programme(problem: Problem, task: _Task, theta1: np.ndarray, elbow: np.ndarray, spacing: float,
                    half: int, subslots: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The programme in a tube ``theta1 ± half · spacing`` around a path, all transitions; its nodes
    include the path, so the result is never worse. Returns the new θ1 and elbow ``(K,)`` and cost."""
    steps, own = np.arange(len(theta1)), np.where(elbow > 0, 0, 1)
    keep = np.zeros((len(theta1), 2, 2 * half + 1), dtype=bool)
    keep[steps, own, half] = True
    # The other branch's nodes only near the fold, where the branches meet (θ3 near 0 or π).
    q, _ = selfmotion.configurations(problem.arm, problem.references[1:], theta1, elbow)
    allow = np.ones_like(keep)
    allow[steps, 1 - own, :] = (np.abs(np.sin(q[:, 2])) < _FOLD_SIN)[:, None]
    theta_new, elbow_new, cost, failed = _programme(task, theta1 - half * spacing, spacing, 2 * half + 1,
                                                    subslots, False, allow=allow.reshape(len(theta1), -1),
                                                    keep=keep.reshape(len(theta1), -1))
    if failed is not None:  # the tube holds the path itself, so this would be a bug
        raise RuntimeError(f"tube programme lost the path at step {failed}")
    return theta_new, elbow_new, cost


def _path(problem: Problem, theta1: np.ndarray, elbow: np.ndarray) -> np.ndarray:
    q, _ = selfmotion.configurations(problem.arm, problem.references[1:len(theta1) + 1], theta1, elbow)
    return _unwrap_path(problem.arm.home, q, _modelled_ranges(problem.arm))


def _requirement(problem: Problem) -> str:
    """The requirement the programme's states meet, in words."""
    text = problem.requirement.planned_words(problem.arm.n, problem.d0)
    if np.isfinite(_modelled_ranges(problem.arm)[0]).any():
        text += " inside the joint ranges"
    return text


def plan(problem: Problem, params: OptimalParams | None = None) -> Plan:
    """The least-displacement path from θ0 through every reference, with its cost and refinement."""
    params = OptimalParams() if params is None else params
    selfmotion.check_one_redundancy(problem.arm)
    cells = problem.steps * params.grid * params.subslots
    if cells > MAX_PROGRAMME_CELLS:
        raise ParameterError(f"the optimum's programme would hold {cells:,} states (contour steps × grid × "
                             f"subslots), at most {MAX_PROGRAMME_CELLS:,} (about 2 GiB): lower `grid` or `subslots`")
    task = _Task.of(problem)
    theta1, elbow, grid_cost, failed = _grid_programme(problem, task, params)
    path = _path(problem, theta1, elbow)
    if failed is not None:
        return _failed(path, grid_cost, grid_cost, 0, failed, failures.OPTIMUM_DEAD_END(
            requirement=_requirement(problem), limit=math.degrees(MAX_JOINT_STEP), reached=failed - 1,
            grid=params.grid))
    tool = clearance.link_distances(problem.arm, path[1:])[:, -1]  # the same for any path: the pose fixes it
    allowance = problem.requirement.tool_allowance
    if np.any(tool < allowance):
        k = int(np.argmax(tool < allowance)) + 1
        return _failed(path[:k], _cost(path[:k]), grid_cost, 0, k,
                       failures.OPTIMUM_TOOL(depth=-tool[k - 1] * 1e3, allowed=-allowance * 1e3))
    passes = 0
    cost = grid_cost
    spacing = math.pi / params.grid  # the first tube: half the grid spacing
    while params.refine and spacing >= params.refine_tol:
        for _ in range(_MAX_PASSES):
            passes += 1
            theta1_new, elbow_new, cost_new = _tube_programme(problem, task, theta1, elbow, spacing,
                                                              params.tube, _TUBE_SUBSLOTS)
            gain = cost - cost_new
            if gain > 0:
                theta1, elbow, cost = theta1_new, elbow_new, cost_new
            if gain < _MIN_GAIN:
                break
        spacing /= _TUBE_SHRINK
    path = _path(problem, theta1, elbow)
    low, high = problem.arm.joint_ranges.T
    out = (path[1:] < low) | (path[1:] > high)  # only a range of a full turn or more, not modelled
    if out.any():
        k, j = (int(v) for v in np.argwhere(out)[0])
        return _failed(path[:k + 1], _cost(path[:k + 1]), grid_cost, passes, k + 1,
                       failures.OPTIMUM_RANGE(joint=j + 1, low=low[j], high=high[j]))
    return Plan(path, cost, grid_cost, passes)


def _failed(q, cost, grid_cost, passes, step: int, failure: failures.Failure) -> Plan:
    """The plan that stops at ``step`` for ``failure``, its message naming the step."""
    return Plan(q, cost, grid_cost, passes, step, failures.step_prefix(step) + failure.text, failure.kind)


_kernel_loaded = False


def _load_kernel(problem: Problem) -> None:
    """Run the compiled programme once in this process (on the task's first step alone)."""
    global _kernel_loaded
    if not _kernel_loaded:
        plan(replace(problem, clearance=problem.requirement, references=problem.references[:2]),
             OptimalParams(refine=False))
        _kernel_loaded = True


def solve(problem: Problem, params: OptimalParams | None = None, rng: np.random.Generator | None = None
          ) -> Result:
    """The optimum as a Result. Deterministic: ``rng`` is accepted for the common signature and unused.

    A global method has no per-step time: the circle's solve time is spread evenly over the steps, and
    ``iterations`` holds the refinement's tube programmes (the same for every step). The first call in a
    process compiles the programme (~15 s) or loads it from numba's cache (~0.4 s): not in the time.
    A spatial arm's problem goes to the seven-joint programme (:mod:`mjredund.solvers.optimal7`).
    """
    params = OptimalParams() if params is None else params
    if isinstance(problem, SpatialProblem):
        from mjredund.solvers import optimal7  # it builds on this module's parameters and constants

        optimal7.load_kernels(problem)
        planner, record = optimal7.plan, optimal7.record
    else:
        _load_kernel(problem)
        planner, record = plan, lambda out, params: params.record()
    t0 = time.perf_counter()
    out = planner(problem, params)
    elapsed = time.perf_counter() - t0
    steps_done = len(out.q) - 1 if out.failed_step is None else out.failed_step
    times = np.full(steps_done, elapsed / max(steps_done, 1))
    iterations = np.full(steps_done, 1 + out.passes)
    return Result("optimal", out.q, out.failed_step is None, out.message, iterations, times,
                  record(out, params), failed_step=out.failed_step, failure_kind=out.failure_kind)


# --- compiled inner loops: the programme (the closed forms it evaluates are in chain_kernels) ---------

_TWO_PI = 2.0 * math.pi


@ck.compiled
def _in_range(x, low):
    """The representative of angle ``x`` in [low, low + 2π) [rad]."""
    return x - _TWO_PI * math.floor((x - low) / _TWO_PI)


@ck.compiled
def _ranges_hold(q, ranges):
    """Whether wrapped ``q (4,)`` has a representative inside every modelled joint range (_Task.ranges)."""
    for i in range(ranges.shape[1]):
        if ranges[0, i] > -math.inf and _in_range(q[i], ranges[0, i]) > ranges[1, i]:
            return False
    return True


@ck.compiled
def _move(a, b, limit):
    """Σ|a − b| the shorter way round of wrapped configurations ``(4,)``, inf if a joint moves > limit."""
    total = 0.0
    for i in range(4):
        d = abs(a[i] - b[i])
        d = min(d, _TWO_PI - d)
        if d > limit:
            return math.inf
        total += d
    return total


@ck.compiled
def _stays_inside(a, b, limit, ranges):
    """Whether a move of at most ``limit`` per joint between wrapped ``a`` and ``b`` ``(4,)`` (as
    :func:`_move` measures it) is one inside every modelled range, not one across its gap."""
    for i in range(ranges.shape[1]):
        if ranges[0, i] > -math.inf and abs(_in_range(a[i], ranges[0, i]) - _in_range(b[i], ranges[0, i])) > limit:
            return False
    return True


@ck.compiled
def _arrival(q_to, theta_to, value, q_state, n_prev_b, org_prev, spacing, g, subslots, slots, cyclic, band,
             limit, ranges):
    """The cheapest way into configuration ``q_to`` (at θ1 ``theta_to``) from the previous step's states
    (:func:`_dp`'s layout): its cost to come and the state it comes from (inf, 0 if none)."""
    n_nodes = 2 * g
    first_b = n_nodes + 2 * slots
    best, arg = math.inf, 0
    if cyclic:  # the band of nodes and of slots on both branches, and every boundary point
        j = np.int64(np.rint((theta_to - org_prev) / spacing))
        jf = np.int64(np.rint((theta_to - org_prev) * (subslots / spacing)))
        for o in range(-band, band + 1):
            for c in ((j - o) % g, g + (j - o) % g):
                if value[c] < math.inf:
                    v = value[c] + _move(q_to, q_state[c], limit)
                    if v < best and _stays_inside(q_to, q_state[c], limit, ranges):
                        best, arg = v, c
        for o in range(-band * subslots, band * subslots + 1):
            for c in (n_nodes + (jf - o) % slots, n_nodes + slots + (jf - o) % slots):
                if value[c] < math.inf:
                    v = value[c] + _move(q_to, q_state[c], limit)
                    if v < best and _stays_inside(q_to, q_state[c], limit, ranges):
                        best, arg = v, c
        lo = first_b
    else:
        lo = 0
    for c in range(lo, first_b + n_prev_b):
        if value[c] < math.inf:
            v = value[c] + _move(q_to, q_state[c], limit)
            if v < best and _stays_inside(q_to, q_state[c], limit, ranges):
                best, arg = v, c
    return best, arg



@ck.compiled
def _dp(task, grid):
    """The programme of :func:`_programme` on a :class:`_Task` and a :class:`_Grid`; returns θ1, elbow
    ``(k,)`` of the best path over the k steps reached, its cost [rad] and k.

    States of a step, in order: the 2·g nodes (branch-major), the 2·S off-grid slots (S per branch), the
    step's clearance-boundary points (at most 2·g). A node or boundary point takes the cheapest arrival
    from the previous step's candidates (cyclic: nodes and slots within the band, and every boundary
    point; tube: every state); the slots are filled from every live state of the previous step with the
    curve points holding one of its joints still, each slot keeping the cheapest feasible arrival nearest
    it. At step 0 the only state is θ0 (as the previous step's first boundary point).
    """
    # Taken out of the records once: in the loops below each use would count a reference.
    geometry, ccp_links, ccp_offsets, ccp_need, caps, link_need, wrists, home, ranges = task
    origin, spacing, g, subslots, cyclic, band, allow, keep, limit, inside_margin, bisections = grid
    steps = len(wrists)
    slots = g * subslots if cyclic else (g - 1) * subslots + 1
    n_nodes, n_slots = 2 * g, 2 * slots
    first_b = n_nodes + n_slots
    size = first_b + 2 * g
    theta_h = np.full((steps, size), np.nan)
    elbow_h = np.zeros((steps, size))
    back_h = np.zeros((steps, size), np.int64)
    value = np.full(size, np.inf)
    q_state = np.full((size, 4), np.nan)
    for i in range(4):
        q_state[first_b, i] = ck.wrap_angle(home[i])
    value[first_b] = 0.0
    n_prev_b = 1
    new_value = np.empty(size)
    new_q = np.empty((size, 4))
    node_margin = np.empty(n_nodes)
    node_reach = np.zeros(n_nodes, np.bool_)
    q_tmp = np.empty(4)
    t_hold, e_hold = np.empty(2), np.empty(2)
    reached = 0
    for k in range(steps):
        wrist = wrists[k]
        org_prev = origin[k - 1] if k > 0 else origin[0]
        new_value[:] = np.inf
        new_q[:] = np.nan
        theta_k, elbow_k, back_k = theta_h[k], elbow_h[k], back_h[k]
        for b in range(2):
            el = 1.0 if b == 0 else -1.0
            for j in range(g):
                t = b * g + j
                theta_k[t], elbow_k[t] = origin[k] + spacing * j, el
                node_reach[t] = ck.selfmotion_configuration(geometry, wrist, theta_k[t], el, new_q[t])
                node_margin[t] = (ck.requirement_margin(geometry, ccp_links, ccp_offsets, ccp_need, caps, link_need,
                                                         new_q[t])
                                  if node_reach[t] else np.nan)
        # Points on the clearance boundary between neighbouring nodes, on its feasible side: where a path
        # rides the obstacle it runs along them.
        n_b = 0
        for b in range(2):
            el = 1.0 if b == 0 else -1.0
            for j in range(g):
                jn = j + 1
                if jn == g:
                    if not cyclic:
                        continue
                    jn = 0
                t0, t1 = b * g + j, b * g + jn
                if not (node_reach[t0] and node_reach[t1]):
                    continue
                in0 = node_margin[t0] >= inside_margin
                if in0 == (node_margin[t1] >= inside_margin):
                    continue
                lo = origin[k] + spacing * j
                inside, outside = (lo, lo + spacing) if in0 else (lo + spacing, lo)
                for _ in range(bisections):
                    mid = 0.5 * (inside + outside)
                    if (ck.selfmotion_configuration(geometry, wrist, mid, el, q_tmp)
                            and ck.requirement_margin(geometry, ccp_links, ccp_offsets, ccp_need, caps, link_need,
                                                     q_tmp)
                            >= inside_margin):
                        inside = mid
                    else:
                        outside = mid
                s = first_b + n_b
                ck.selfmotion_configuration(geometry, wrist, inside, el, new_q[s])
                if not _ranges_hold(new_q[s], ranges):
                    new_q[s, :] = np.nan
                    continue
                theta_k[s], elbow_k[s] = inside, el
                n_b += 1
        # Nodes and boundary points: the cheapest arrival.
        for t in range(n_nodes):
            if (node_reach[t] and node_margin[t] >= inside_margin and allow[k, t]
                    and _ranges_hold(new_q[t], ranges)) or keep[k, t]:
                new_value[t], back_k[t] = _arrival(new_q[t], theta_k[t], value, q_state, n_prev_b, org_prev,
                                                   spacing, g, subslots, slots, cyclic, band, limit, ranges)
        for t in range(first_b, first_b + n_b):
            new_value[t], back_k[t] = _arrival(new_q[t], theta_k[t], value, q_state, n_prev_b, org_prev,
                                               spacing, g, subslots, slots, cyclic, band, limit, ranges)
        # Off-grid slots: the points holding a joint of a live state still.
        centre = origin[k] + 0.5 * (g - 1) * spacing
        for c in range(first_b + n_prev_b):
            if not value[c] < math.inf:
                continue
            for joint in range(4):
                for m in range(ck.selfmotion_holding(geometry, wrist, joint, q_state[c, joint], q_state[c, 0], limit,
                                        t_hold, e_hold)):
                    th, el = t_hold[m], e_hold[m]
                    if not cyclic:  # the representative of θ1 inside the tube
                        th = centre + ck.wrap_angle(th - centre)
                    jf = np.int64(np.rint((th - origin[k]) * (subslots / spacing)))
                    if cyclic:
                        jf %= slots
                    elif jf < 0 or jf >= slots:
                        continue
                    s = n_nodes + (0 if el > 0 else slots) + jf
                    if not ck.selfmotion_configuration(geometry, wrist, th, el, q_tmp):
                        continue
                    v = value[c] + _move(q_tmp, q_state[c], limit)
                    if v < new_value[s] and _ranges_hold(q_tmp, ranges) and _stays_inside(
                            q_tmp, q_state[c], limit, ranges) and (
                            ck.requirement_margin(geometry, ccp_links, ccp_offsets, ccp_need, caps, link_need, q_tmp)
                            >= inside_margin):
                        new_value[s], back_k[s] = v, c
                        theta_k[s], elbow_k[s] = th, el
                        new_q[s, :] = q_tmp
        if not np.any(new_value < math.inf):
            break
        reached = k + 1
        value, new_value = new_value, value
        q_state, new_q = new_q, q_state
        n_prev_b = n_b
    idx = np.empty(reached, np.int64)
    cost = 0.0
    if reached:
        idx[reached - 1] = np.argmin(value)
        cost = value[idx[reached - 1]]
    for k in range(reached - 1, 0, -1):
        idx[k - 1] = back_h[k, idx[k]]
    theta1, elbow = np.empty(reached), np.empty(reached)
    for k in range(reached):
        theta1[k], elbow[k] = theta_h[k, idx[k]], elbow_h[k, idx[k]]
    return theta1, elbow, cost, reached
