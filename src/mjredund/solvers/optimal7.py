"""The least total joint displacement path of a seven-joint spatial arm: dynamic programming on its self-motion set.

Beyond the paper; the spatial counterpart of :mod:`mjredund.solvers.optimal`, with the same cost
Σ_k Σ_i |θ_i(k) − θ_i(k−1)| from θ0 = the arm's home. With all six pose rows fixed a seven-joint chain
has one degree of redundancy, and :mod:`mjredund.selfmotion7` gives every branch of each reference's
self-motion set in closed form: 8 labels at each value of the curve parameter, the arm angle ψ over a
full turn (an SRS arm, the iiwa) or joint 7 over its range (a Panda-like arm). The closed forms are
solved for the site ``ee`` the task fixes (any frame fixed to the last link serves them).

The programme's states at a step are every label at a grid of the parameter, spacing 2π / ``grid``
[rad], those outside the joint ranges, without a solution or breaking the mode's whole requirement
(``Requirement.planned_needs``, the planar optimum's: ccp, every CCP ≥ d0 and the guarded links ≥
LINK_TOUCH_MARGIN; links, the guarded links ≥ d0, from the solver core's compiled guard distances)
dropped; a transition is allowed when every joint moves ≤ MAX_JOINT_STEP. Where a label's state
turns from allowed to dropped between two grid values, the point between them on the allowed side is
bisected to 1/``_BISECTION_CELLS`` of the spacing and kept as one more state: a joint at its limit,
the clearance boundary, and the fold where two labels meet (the Panda's labels end there in pairs,
and a path that runs round the fold passes from one to the other only through such points). Closer
boundary points are left to the refinement. So the grid optimum is the least-displacement path
among these states, or the first step that no allowed path reaches (the failure names it and the grid).

The refinement re-runs the programme in a tube: at each step the parameter ± ``tube`` nodes of a
finer spacing around the path's, every label, the path's own state kept whatever the rounding, so
the cost never rises; levels shrink the spacing by optimal's factor down to ``refine_tol``, each
re-centred until it gains less than optimal's least gain. The last level's gain is the ``bound``
the record gives: how much a finer grid could still be expected to gain (an estimate, not a proof:
it is what the last, finest refinement still found). ``certified`` says that every branch was
sampled by construction (the closed forms); an arm without one is refused.

The transitions are found by sorting the previous step's reached states along the joint they spread
most over and reading the window of ± MAX_JOINT_STEP about each state's value of that joint: the
edges tested are exactly those the rule allows on that joint, so none is missed. The programme is
compiled with numba; the closed forms are numpy, one call for all the states of a programme.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from mjredund import clearance, failures
from mjredund import core_kernels as ck
from mjredund import selfmotion7 as s7
from mjredund.core import core_of
from mjredund.errors import ParameterError
from mjredund.failures import FailureKind
from mjredund.kernel_support import compiled
from mjredund.requirements import REQUIREMENTS
from mjredund.solvers.base import Result
from mjredund.solvers.optimal import _INSIDE, _LIMIT_SLACK, _MAX_PASSES, _MIN_GAIN, _TUBE_SHRINK, OptimalParams
from mjredund.spatial_task import SpatialProblem
from mjredund.task import MAX_JOINT_STEP, wrap_angle

MAX_PROGRAMME_BYTES = 2 * 1024 ** 3
# Per state of the programme: the configuration, its value, back pointer, parameter, label and masks,
# and the closed forms' temporaries (computed in chunks of _CHUNK values) spread over them [bytes].
_STATE_BYTES = 160
_CHUNK = 8192  # parameter values of one call of the closed forms (bounds their temporaries)
_LABELS = 8  # (elbow, shoulder, wrist), each ±1
_BISECTION_CELLS = 1024  # a boundary point is bisected to spacing / this


@dataclass(frozen=True, eq=False)
class Plan7:
    """The optimum and how it was found; ``q`` is the path ``(k + 1, 7)``, k = 0 first."""

    q: np.ndarray
    cost: float  # [rad] Σ|Δθ| as the last programme accumulated it
    grid_cost: float  # [rad] the grid programme's optimum, before refinement
    passes: int  # tube programmes run by the refinement
    bound: float | None  # [rad] the last refinement level's gain (None without refinement)
    spacing: float  # [rad] of the grid's parameter
    finest: float | None  # [rad] the last refinement level's spacing
    parameter: str  # the closed form's curve parameter: "arm angle" or "q7"
    certified: bool
    failed_step: int | None = None
    message: str = "ok"
    failure_kind: FailureKind | None = None


@dataclass(frozen=True, eq=False)
class _Task:
    """What the programme reads of a problem: the closed form, the references 1 … K as poses, the joint
    ranges, and the compiled requirement (two cores: the CCPs' and the guarded links')."""

    solver: s7.ArmAngleSolver | s7.Q7Solver
    pos: np.ndarray  # (K, 3) [m]
    rot: np.ndarray  # (K, 3, 3)
    home: np.ndarray  # (7,) [rad]
    ranges: np.ndarray  # (7, 2) [rad]
    wrap: np.ndarray  # (7,) bool: joints whose range is not narrower than a turn (moves measured wrapped)
    points: ck.Core  # the CCPs (the links' core again when they are not guarded)
    point_need: float  # [m]
    links: ck.Core
    link_need: float  # [m]
    use_points: bool
    grid: np.ndarray  # (P,) the parameter's grid [rad]
    spacing: float  # [rad]
    cyclic: bool  # the parameter goes round (ψ), so the last grid cell joins the first

    @classmethod
    def of(cls, problem: SpatialProblem, params: OptimalParams) -> _Task:
        arm = problem.arm
        solver = s7.solver_for(arm.model, "ee")
        if solver is None:
            raise ParameterError(f"the optimum needs a closed-form self-motion (an SRS arm or a Panda-like one); "
                                 f"{arm.name}'s chain has neither")
        refs = problem.pose_references[1:]
        spacing = 2 * math.pi / params.grid
        cyclic = isinstance(solver, s7.ArmAngleSolver)
        if cyclic:
            grid = solver.grid(params.grid)
        else:
            low, high = solver.kin.ranges[6]
            width = high - low if np.isfinite(high - low) and high - low < 2 * math.pi else 2 * math.pi
            grid = solver.grid(max(2, math.ceil(width / spacing)))
            spacing = float(grid[1] - grid[0])
        links = core_of(replace(problem, clearance=REQUIREMENTS["links"]))
        point_need, link_need = problem.requirement.planned_needs(problem.d0)
        use_points = not problem.requirement.guards_links
        ranges = solver.kin.ranges
        wrap = ~(np.isfinite(ranges[:, 0]) & np.isfinite(ranges[:, 1]) & (ranges[:, 1] - ranges[:, 0] < 2 * math.pi))
        return cls(solver, refs[:, :3].copy(), refs[:, 3:].reshape(-1, 3, 3).copy(), arm.home.astype(float),
                   ranges, wrap, core_of(problem) if use_points else links, float(point_need), links,
                   float(link_need), use_points, grid, spacing, cyclic)

    @property
    def steps(self) -> int:
        return len(self.pos)

    def states(self, steps: np.ndarray, parameter: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Every label's configuration ``(M, 8, 7)`` [rad] at references ``steps (M,)`` (0: reference 1)
        and parameter values ``(M,)``, and whether each is allowed ``(M, 8)``: it exists, lies in the joint
        ranges and keeps the requirement by at least the planar optimum's inside margin."""
        qpos0 = self.solver.kin.chain.qpos0
        q = np.empty((len(steps), _LABELS, 7))
        for start in range(0, len(steps), _CHUNK):
            part = slice(start, start + _CHUNK)
            offsets = self.solver.solve(self.pos[steps[part]], self.rot[steps[part]], parameter[part])
            for b, label in enumerate(sorted(offsets, reverse=True)):
                q[part, b] = qpos0 + offsets[label]
        q, ok = s7.into_range(q, self.ranges)
        return q, ok & (self.margins(q.reshape(-1, 7), ok.ravel()).reshape(ok.shape) >= _INSIDE)

    def margins(self, q: np.ndarray, ok: np.ndarray | None = None) -> np.ndarray:
        """The requirement's margin [m] at configurations ``(M, 7)`` (−inf where not ``ok``): ≥ 0 where
        it holds."""
        q = np.ascontiguousarray(q, dtype=float)
        ok = np.ones(len(q), bool) if ok is None else np.ascontiguousarray(ok)
        out = np.empty(len(q))
        _margins(self.points, self.point_need, self.links, self.link_need, self.use_points, q, ok, out)
        return out


def _check_memory(task: _Task) -> None:
    states = task.steps * _LABELS * len(task.grid) * 2  # the grid's nodes and at most one boundary point a cell
    need = states * _STATE_BYTES
    if need > MAX_PROGRAMME_BYTES:
        raise ParameterError(f"the optimum's programme would take about {need / 2 ** 30:.1f} GiB ({task.steps} "
                             f"steps × {_LABELS} branches × {len(task.grid)} grid values), at most 2 GiB: lower `grid`")


def _grid_states(task: _Task) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The grid's states and its boundary points: q ``(K, S, 7)``, live, parameter and label ``(K, S)``."""
    steps, grid = task.steps, task.grid
    p = len(grid)
    q, live = task.states(np.repeat(np.arange(steps), p), np.tile(grid, steps))
    q, live = q.reshape(steps, p, _LABELS, 7), live.reshape(steps, p, _LABELS)
    # Cells whose ends differ: the cyclic grid's last cell runs to the first value a turn on.
    after = np.concatenate([grid[1:], grid[:1] + 2 * math.pi]) if task.cyclic else grid[1:]
    nxt = np.roll(live, -1, axis=1) if task.cyclic else live[:, 1:]
    ks, js, bs = np.nonzero(live[:, :len(after)] != nxt)
    inside = np.where(live[ks, js, bs], grid[js], after[js])
    outside = np.where(live[ks, js, bs], after[js], grid[js])
    rows = np.arange(len(ks))
    for _ in range(int(math.log2(_BISECTION_CELLS))):
        mid = 0.5 * (inside + outside)
        ok = task.states(ks, mid)[1][rows, bs]
        inside, outside = np.where(ok, mid, inside), np.where(ok, outside, mid)
    qb, lb = task.states(ks, inside)
    qb, lb = qb[rows, bs], lb[rows, bs]
    count = np.bincount(ks, minlength=steps)
    size = p * _LABELS + int(count.max(initial=0))
    q_all = np.full((steps, size, 7), np.nan)
    live_all = np.zeros((steps, size), bool)
    par_all = np.full((steps, size), np.nan)
    lab_all = np.zeros((steps, size), np.int64)
    q_all[:, :p * _LABELS] = q.reshape(steps, -1, 7)
    live_all[:, :p * _LABELS] = live.reshape(steps, -1)
    par_all[:, :p * _LABELS] = np.repeat(grid, _LABELS)
    lab_all[:, :p * _LABELS] = np.tile(np.arange(_LABELS), p)
    slot = p * _LABELS + (np.arange(len(ks)) - np.concatenate([[0], np.cumsum(count)[:-1]])[ks])
    q_all[ks, slot], live_all[ks, slot], par_all[ks, slot], lab_all[ks, slot] = qb, lb, inside, bs
    return q_all, live_all, par_all, lab_all


def _best_path(task: _Task, q, live, parameter, label) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, int]:
    """The programme on states ``q (K, S, 7)``, ``live (K, S)``: the best path's configurations ``(k, 7)``,
    parameters and labels ``(k,)`` over the k steps reached, its cost [rad] and k."""
    value, back, reached = _programme(np.ascontiguousarray(q), np.ascontiguousarray(live), task.home,
                                      MAX_JOINT_STEP + _LIMIT_SLACK, task.wrap)
    if reached == 0:
        return np.empty((0, 7)), np.empty(0), np.empty(0, np.int64), 0.0, 0
    idx = np.empty(reached, np.int64)
    idx[-1] = int(np.argmin(value[reached - 1]))
    for k in range(reached - 1, 0, -1):
        idx[k - 1] = back[k, idx[k]]
    steps = np.arange(reached)
    return (q[steps, idx], parameter[steps, idx], label[steps, idx], float(value[reached - 1, idx[-1]]),
            int(reached))


def _tube(task: _Task, parameter: np.ndarray, label: np.ndarray, spacing: float, half: int):
    """The programme in a tube ``parameter ± half · spacing`` around a path, every label; the path's own
    state is kept allowed, so the result is never worse. Returns configurations, parameters, labels and
    cost."""
    steps = task.steps
    offsets = spacing * np.arange(-half, half + 1)
    values = parameter[:, None] + offsets
    q, live = task.states(np.repeat(np.arange(steps), len(offsets)), values.ravel())
    q, live = q.reshape(steps, len(offsets), _LABELS, 7), live.reshape(steps, len(offsets), _LABELS)
    live[np.arange(steps), half, label] = True
    path_q, path_par, path_lab, cost, reached = _best_path(
        task, q.reshape(steps, -1, 7), live.reshape(steps, -1), np.repeat(values, _LABELS, axis=1),
        np.tile(np.arange(_LABELS), (steps, len(offsets))))
    if reached != steps:  # the tube holds the path itself, so this would be a bug
        raise RuntimeError(f"tube programme lost the path at step {reached + 1}")
    return path_q, path_par, path_lab, cost


def _unwrapped(task: _Task, q: np.ndarray) -> np.ndarray:
    """The path from home through configurations ``q (k, 7)``: a wrapped joint's angle the one nearest the
    previous step's, ``(k + 1, 7)``."""
    path = np.vstack([task.home, q])
    for k in range(len(q)):
        path[k + 1, task.wrap] = path[k, task.wrap] + wrap_angle(q[k, task.wrap] - path[k, task.wrap])
    return path


def _requirement(problem: SpatialProblem) -> str:
    return problem.requirement.planned_words(problem.arm.n, problem.d0) + " inside the joint ranges"


def plan(problem: SpatialProblem, params: OptimalParams | None = None) -> Plan7:
    """The least-displacement path from home through every reference, with its cost, refinement and bound."""
    params = OptimalParams() if params is None else params
    r = problem.arm.n - len(problem.rows)
    if r != 1:
        raise ParameterError(f"the optimum searches one degree of redundancy (n − m = 1); the task has {r}")
    task = _Task.of(problem, params)
    _check_memory(task)
    words = dict(parameter=task.solver.method, certified=True, spacing=task.spacing)
    q, live, parameter, label = _grid_states(task)
    path_q, path_par, path_lab, grid_cost, reached = _best_path(task, q, live, parameter, label)
    if reached < task.steps:
        step = reached + 1
        failure = failures.OPTIMUM7_DEAD_END(requirement=_requirement(problem), limit=math.degrees(MAX_JOINT_STEP),
                                             reached=reached, parameter=task.solver.method, grid=len(task.grid))
        return Plan7(_unwrapped(task, path_q), grid_cost, grid_cost, 0, None, finest=None, failed_step=step,
                     message=failures.step_prefix(step) + failure.text, failure_kind=failure.kind, **words)
    arm = problem.arm
    tool = clearance.link_distances(arm, path_q)[:, -1]  # the same for any path: the pose fixes it
    allowance = problem.requirement.tool_allowance
    if np.any(tool < allowance):
        k = int(np.argmax(tool < allowance)) + 1
        failure = failures.OPTIMUM_TOOL(depth=-tool[k - 1] * 1e3, allowed=-allowance * 1e3)
        path = _unwrapped(task, path_q[:k - 1])
        return Plan7(path, float(np.abs(np.diff(path, axis=0)).sum()), grid_cost, 0, None, finest=None,
                     failed_step=k, message=failures.step_prefix(k) + failure.text, failure_kind=failure.kind,
                     **words)
    passes, cost, bound, finest = 0, grid_cost, None, None
    spacing = task.spacing / 2
    while params.refine and spacing >= params.refine_tol:
        before = cost
        for _ in range(_MAX_PASSES):
            passes += 1
            new_q, new_par, new_lab, new_cost = _tube(task, path_par, path_lab, spacing, params.tube)
            gain = cost - new_cost
            if gain > 0:
                path_q, path_par, path_lab, cost = new_q, new_par, new_lab, new_cost
            if gain < _MIN_GAIN:
                break
        bound, finest = before - cost, spacing
        spacing /= _TUBE_SHRINK
    path = _unwrapped(task, path_q)
    low, high = arm.joint_ranges.T
    out = (path[1:] < low) | (path[1:] > high)  # only a wrapped joint's (a range of a turn or more)
    if out.any():
        k, j = (int(v) for v in np.argwhere(out)[0])
        failure = failures.OPTIMUM_RANGE(joint=j + 1, low=low[j], high=high[j])
        return Plan7(path[:k + 1], float(np.abs(np.diff(path[:k + 1], axis=0)).sum()), grid_cost, passes, bound,
                     finest=finest, failed_step=k + 1, message=failures.step_prefix(k + 1) + failure.text,
                     failure_kind=failure.kind, **words)
    return Plan7(path, cost, grid_cost, passes, bound, finest=finest, **words)


_kernel_loaded = False


def _load_kernel(problem: SpatialProblem) -> None:
    """Run the compiled programme once in this process (on the task's first step alone)."""
    global _kernel_loaded
    if not _kernel_loaded:
        plan(replace(problem, clearance=problem.requirement, pose_references=problem.pose_references[:2]),
             OptimalParams(refine=False))
        _kernel_loaded = True


def record(out: Plan7, params: OptimalParams) -> dict:
    """The parameters and what the record says of the optimum: certified, the grid's spacing, the
    refinement's finest spacing and bound [rad]."""
    return {**params.record(), "parameter": out.parameter, "certified": out.certified, "grid_spacing": out.spacing,
            "finest_spacing": out.finest, "grid_cost": out.grid_cost, "bound": out.bound}


def solve(problem: SpatialProblem, params: OptimalParams | None = None) -> Result:
    """The optimum as a Result, as :func:`mjredund.solvers.optimal.solve` makes the planar one's (the
    solve time spread evenly over the steps, ``iterations`` the tube programmes + 1)."""
    params = OptimalParams() if params is None else params
    _load_kernel(problem)
    t0 = time.perf_counter()
    out = plan(problem, params)
    elapsed = time.perf_counter() - t0
    steps_done = len(out.q) - 1 if out.failed_step is None else out.failed_step
    times = np.full(steps_done, elapsed / max(steps_done, 1))
    iterations = np.full(steps_done, 1 + out.passes)
    return Result("optimal", out.q, out.failed_step is None, out.message, iterations, times, record(out, params),
                  failed_step=out.failed_step, failure_kind=out.failure_kind)


# --- compiled: the requirement's margin and the programme ------------------------------------------------

@compiled
def _margins(points, point_need, links, link_need, use_points, q, ok, out):
    """The margin of each configuration of ``q (M, 7)`` into ``out (M,)``: the least guarded link distance
    less ``link_need`` and, if ``use_points``, the least CCP distance less ``point_need`` [m]."""
    wl = ck.core_work(links)
    wp = ck.core_work(points)
    for i in range(q.shape[0]):
        if not ok[i]:
            out[i] = -np.inf
            continue
        ck.pose_into(links, q[i], wl)
        m = ck.guard_distances_into(links, wl) - link_need
        if use_points:
            ck.pose_into(points, q[i], wp)
            m = min(m, ck.guard_distances_into(points, wp) - point_need)
        out[i] = m


@compiled
def _move(a, b, limit, wrap):
    """Σ|a − b| [rad] (a wrapped joint's the shorter way round), inf if a joint moves more than ``limit``."""
    total = 0.0
    for i in range(a.shape[0]):
        d = abs(a[i] - b[i])
        if wrap[i]:
            d = min(d, 2.0 * math.pi - d)
        if d > limit:
            return math.inf
        total += d
    return total


@compiled
def _programme(q, live, home, limit, wrap):
    """Least cost to come ``(K, S)`` [rad] of every state (inf: unreached) from ``home``, the state each
    comes from ``(K, S)``, and the steps reached. A state's predecessors are read from the previous step's
    reached states sorted along the joint they spread most over, in the window ± ``limit`` about its own
    value of it: exactly those that joint allows."""
    steps, size, n = q.shape
    value = np.full((steps, size), np.inf)
    back = np.full((steps, size), -1, np.int64)
    found = False
    for t in range(size):
        if live[0, t]:
            value[0, t] = _move(home, q[0, t], limit, wrap)
            found = found or value[0, t] < math.inf
    if not found:
        return value, back, 0
    reached = 1
    prev = np.empty(size, np.int64)
    keys = np.empty(size)
    for k in range(1, steps):
        m = 0
        for s in range(size):
            if value[k - 1, s] < math.inf:
                prev[m] = s
                m += 1
        axis, spread = -1, -1.0
        for j in range(n):
            if wrap[j]:
                continue
            lo, hi = math.inf, -math.inf
            for i in range(m):
                x = q[k - 1, prev[i], j]
                lo, hi = min(lo, x), max(hi, x)
            if hi - lo > spread:
                axis, spread = j, hi - lo
        order = prev[:m].copy()
        sorted_keys = keys[:0]
        if axis >= 0:
            for i in range(m):
                keys[i] = q[k - 1, prev[i], axis]
            sort = np.argsort(keys[:m], kind="mergesort")
            order = order[sort]
            sorted_keys = keys[:m][sort]
        found = False
        for t in range(size):
            if not live[k, t]:
                continue
            a, b = 0, m
            if axis >= 0:
                x = q[k, t, axis]
                a = np.searchsorted(sorted_keys, x - limit, side="left")
                b = np.searchsorted(sorted_keys, x + limit, side="right")
            best, arg = math.inf, -1
            for i in range(a, b):
                s = order[i]
                v = value[k - 1, s] + _move(q[k - 1, s], q[k, t], limit, wrap)
                if v < best:
                    best, arg = v, s
            value[k, t], back[k, t] = best, arg
            found = found or best < math.inf
        if not found:
            break
        reached = k + 1
    return value, back, reached
