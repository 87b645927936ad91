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
dropped; a transition is allowed when every joint moves ≤ MAX_JOINT_STEP. Two kinds of off-grid
state join them. Where a label's state turns from allowed to dropped between two grid values, the
point between them on the allowed side, bisected to 1/``_BISECTION_CELLS`` of the spacing: a joint at
its limit, the clearance boundary, and the fold where two labels meet (the Panda's labels end there in
pairs, and a path round the fold passes from one to the other only there). And every cell of a label
whose ends differ by more than a quarter of the spacing in some joint is halved until they do not:
beside a singular configuration or a fold the joints move fast while the parameter barely does, and
there a grid alone leaves out the states a cheap path needs (on the Panda's flagship task the refined
optimum of the grid alone was 12.916 rad from grids of 90 to 360 nodes, 0.81 rad above the 12.102
that grids of 90 and 180 then agree on to 1e-9 rad). So the grid optimum is the least-displacement
path among these states, or the first step that no allowed path reaches (the failure names it and the
grid).

The refinement re-runs the programme in a tube: at each step the parameter ± ``tube`` nodes of a
finer spacing around the path's, every label, the path's own state kept whatever the rounding, so
the cost never rises; levels shrink the spacing by optimal's factor down to ``refine_tol``, each
re-centred until it gains less than optimal's least gain. The last level's gain is the ``bound``
the record gives: how much a finer grid could still be expected to gain (an estimate, not a proof:
it is what the last, finest refinement still found). ``certified`` says that every branch was
sampled by construction (the closed forms). An arm without a closed form takes its sets from
selfmotion7's continuation instead (restarts seeded by the step), its samples a continuation step
apart, without boundary points, subdivision or refinement, and is not certified: a curve no restart
found is missing.

The transitions are found by sorting the previous step's reached states along the joint they spread
most over and reading the window of ± MAX_JOINT_STEP about each state's value of that joint: the
edges tested are exactly those the rule allows on that joint, so none is missed. The programme, the
requirement and the closed forms (a mirror of selfmotion7's, held to it by tests/test_optimal7.py)
are compiled with numba.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mjredund import clearance, failures
from mjredund import core_kernels as ck
from mjredund import selfmotion7 as s7
from mjredund.core import core_of
from mjredund.errors import ParameterError
from mjredund.failures import FailureKind
from mjredund.kernel_support import compiled, inlined
from mjredund.requirements import REQUIREMENTS
from mjredund.solvers.optimal import _INSIDE, _LIMIT_SLACK, _MAX_PASSES, _MIN_GAIN, _TUBE_SHRINK, OptimalParams
from mjredund.spatial_task import SpatialProblem
from mjredund.task import MAX_JOINT_STEP, wrap_angle

MAX_PROGRAMME_BYTES = 2 * 1024 ** 3
# Per state slot of the programme, with the sampling's temporaries spread over them [bytes]: measured
# (tracemalloc) 1.4 kB on the Panda's flagship task at grid 90, 1.0 kB at 360.
_STATE_BYTES = 1400
_LABELS = 8  # (elbow, shoulder, wrist), each ±1
_BISECTION_CELLS = 1024  # a boundary point is bisected to spacing / this
# Halvings of a grid cell at most while its ends differ by more than the joint spacing: a cell
# still that far apart after them spans a singular configuration, where the parameter does not move.
_MAX_SUBDIVISIONS = 24
# Consecutive states of a label are at most the parameter's spacing / this apart in every joint: on the
# Panda's flagship task the grid optimum settles (to 1e-6 rad) from there, whatever the grid.
_JOINT_SUBDIVISION = 4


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
    apart: int | None  # cells of a label left further apart than the joint spacing (None: continuation)
    failed_step: int | None = None
    message: str = "ok"
    failure_kind: FailureKind | None = None


@dataclass(frozen=True, eq=False)
class _Task:
    """What the programme reads of a problem: the closed form, the references 1 … K as poses, the joint
    ranges, and the compiled requirement (two cores: the CCPs' and the guarded links')."""

    solver: s7.ArmAngleSolver | s7.Q7Solver | None  # None: the continuation's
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
    closed: _Closed | None  # the closed form as the kernels read it
    grid: np.ndarray  # (P,) the parameter's grid [rad]
    spacing: float  # [rad]
    cyclic: bool  # the parameter goes round (ψ), so the last grid cell joins the first

    @classmethod
    def of(cls, problem: SpatialProblem, params: OptimalParams) -> _Task:
        arm = problem.arm
        solver = s7.solver_for(arm.model, "ee")
        refs = problem.pose_references[1:]
        spacing = 2 * math.pi / params.grid
        cyclic = isinstance(solver, s7.ArmAngleSolver)
        if solver is None:  # the continuation's curves, sampled a step apart
            grid, spacing = np.empty(0), s7.ContinuationParams().step
        elif cyclic:
            grid = solver.grid(params.grid)
        else:
            low, high = solver.kin.ranges[6]
            width = high - low if np.isfinite(high - low) and high - low < 2 * math.pi else 2 * math.pi
            grid = solver.grid(max(2, math.ceil(width / spacing)))
            spacing = float(grid[1] - grid[0])
        links = core_of(replace(problem, clearance=REQUIREMENTS["links"]))
        point_need, link_need = problem.requirement.planned_needs(problem.d0)
        use_points = not problem.requirement.guards_links
        ranges = arm.joint_ranges
        wrap = ~(np.isfinite(ranges[:, 0]) & np.isfinite(ranges[:, 1]) & (ranges[:, 1] - ranges[:, 0] < 2 * math.pi))
        return cls(solver, refs[:, :3].copy(), refs[:, 3:].reshape(-1, 3, 3).copy(), arm.home.astype(float),
                   ranges, wrap, core_of(problem) if use_points else links, float(point_need), links,
                   float(link_need), use_points, None if solver is None else _Closed.of(solver), grid, spacing, cyclic)

    @property
    def method(self) -> str:
        """How the self-motion sets are sampled: selfmotion7's method name."""
        return "continuation" if self.solver is None else self.solver.method

    @property
    def steps(self) -> int:
        return len(self.pos)

    @property
    def joint_spacing(self) -> float:
        """[rad] the most consecutive states of a label may differ in any joint (the subdivision's aim)."""
        return self.spacing / _JOINT_SUBDIVISION

    def states(self, steps: np.ndarray, parameter: np.ndarray, label: np.ndarray | None = None
               ) -> tuple[np.ndarray, np.ndarray]:
        """Every label's configuration ``(M, 8, 7)`` [rad] at references ``steps (M,)`` (0: reference 1)
        and parameter values ``(M,)``, and whether each is allowed ``(M, 8)``: it exists, lies in the joint
        ranges and keeps the requirement by at least the planar optimum's inside margin. With ``label
        (M,)`` only that label's is asked whether it is allowed (the others are not)."""
        q = np.empty((len(steps), _LABELS, 7))
        ok = np.empty((len(steps), _LABELS), bool)
        _closed_states(*self.closed.fields(), self.pos, self.rot, np.ascontiguousarray(steps, dtype=np.int64),
                       np.ascontiguousarray(parameter, dtype=float), q, ok)
        if label is not None:
            ok &= np.arange(_LABELS) == np.asarray(label)[:, None]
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
    """ParameterError, before the grid is sampled, when its programme would pass MAX_PROGRAMME_BYTES."""
    states = task.steps * _LABELS * len(task.grid) * 2  # the grid's nodes and at most one boundary point a cell
    need = states * _STATE_BYTES
    if need > MAX_PROGRAMME_BYTES:
        raise ParameterError(f"the optimum's programme would take about {need / 2 ** 30:.1f} GiB ({task.steps} "
                             f"steps × {_LABELS} branches × {len(task.grid)} grid values), at most 2 GiB: lower `grid`")


def _gap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The largest joint difference [rad] between configurations ``a`` and ``b`` ``(..., 7)``, each the
    shorter way round: a joint's value jumps by a turn where it passes the end of the representatives
    (selfmotion7.into_range's), outside its range, and that is no gap in the set."""
    d = np.mod(np.abs(a - b), 2 * math.pi)
    return np.minimum(d, 2 * math.pi - d).max(axis=-1)


def _cells(task: _Task, ks: np.ndarray, bs: np.ndarray, par: np.ndarray):
    """The order that sorts states (step ``ks``, label ``bs``, parameter ``par``) along each label, and the
    sorted indices of each cell's two ends with the parameter of its upper end (a cyclic label's last cell
    closes on its first value a turn on)."""
    order = np.lexsort((par, bs, ks))
    ks, bs, par = ks[order], bs[order], par[order]
    same = (ks[1:] == ks[:-1]) & (bs[1:] == bs[:-1])
    lo = np.flatnonzero(same)
    hi = lo + 1
    if task.cyclic:
        first = np.flatnonzero(np.concatenate([[True], ~same]))
        last = np.concatenate([first[1:] - 1, [len(ks) - 1]])
        lo, hi = np.concatenate([lo, last]), np.concatenate([hi, first])
    return order, lo, hi, np.where(hi > lo, par[hi], par[hi] + 2 * math.pi)


def _grid_states(task: _Task) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """The grid's states, its boundary points and subdivisions: q ``(K, S, 7)``, live, parameter and label
    ``(K, S)``, the allowed states of a step in no particular order (unused slots not live), and the
    cells still further apart than the joint spacing after _MAX_SUBDIVISIONS halvings."""
    steps, grid = task.steps, task.grid
    p = len(grid)
    q, live = task.states(np.repeat(np.arange(steps), p), np.tile(grid, steps))
    ks = np.repeat(np.arange(steps), p * _LABELS)
    bs = np.tile(np.arange(_LABELS), steps * p)
    par = np.tile(np.repeat(grid, _LABELS), steps)
    q, live = q.reshape(-1, 7), live.ravel()
    # Where consecutive states of a label differ in being allowed, the point between them on the allowed
    # side: a joint at its limit, the clearance boundary, the fold where the label ends.
    order, lo, hi, t_hi = _cells(task, ks, bs, par)
    ks, bs, par, q, live = ks[order], bs[order], par[order], q[order], live[order]
    flip = live[lo] != live[hi]
    lo, hi, t_hi = lo[flip], hi[flip], t_hi[flip]
    inside, outside = np.where(live[lo], par[lo], t_hi), np.where(live[lo], t_hi, par[lo])
    fk, fb = ks[lo], bs[lo]
    rows = np.arange(len(fk))
    for _ in range(int(math.log2(_BISECTION_CELLS))):
        mid = 0.5 * (inside + outside)
        ok = task.states(fk, mid, fb)[1][rows, fb]
        inside, outside = np.where(ok, mid, inside), np.where(ok, outside, mid)
    qb, lb = task.states(fk, inside, fb)
    new = [(ks, bs, par, q, live), (fk, fb, inside, qb[rows, fb], lb[rows, fb])]
    ks, bs, par, q, live = (np.concatenate(x) for x in zip(*new, strict=True))
    # Then every cell of a label whose ends are further apart than the spacing in some joint is halved
    # until they are not: where the parameter moves little and the joints much (beside a singular
    # configuration, or a fold), the grid alone would leave out the states a path needs.
    order, lo, hi, t_hi = _cells(task, ks, bs, par)
    a_k, a_b, a_t, a_q = ks[order][lo], bs[order][lo], par[order][lo], q[order][lo]
    b_t, b_q = t_hi, q[order][hi]

    def too_far(a, b):  # the cells whose ends both exist and are further apart than the joint spacing
        return np.isfinite(a).all(-1) & np.isfinite(b).all(-1) & (_gap(a, b) > task.joint_spacing)

    for _ in range(_MAX_SUBDIVISIONS):
        split = too_far(a_q, b_q)
        if not split.any():
            break
        a_k, a_b, a_t, a_q, b_t, b_q = a_k[split], a_b[split], a_t[split], a_q[split], b_t[split], b_q[split]
        mid = 0.5 * (a_t + b_t)
        qm, lm = task.states(a_k, mid, a_b)
        rows = np.arange(len(mid))
        qm, lm = qm[rows, a_b], lm[rows, a_b]
        new.append((a_k, a_b, mid, qm, lm))
        a_k, a_b = np.concatenate([a_k, a_k]), np.concatenate([a_b, a_b])
        a_t, b_t = np.concatenate([a_t, mid]), np.concatenate([mid, b_t])
        a_q, b_q = np.concatenate([a_q, qm]), np.concatenate([qm, b_q])
    apart = int(too_far(a_q, b_q).sum())
    ks, bs, par, q, live = (np.concatenate(x) for x in zip(*new, strict=True))
    ks, bs, par, q = ks[live], bs[live], par[live], q[live]  # a state not allowed takes no part
    count = np.bincount(ks, minlength=steps)
    size = max(1, int(count.max(initial=0)))
    _check_slots(steps, size)
    order = np.argsort(ks, kind="stable")
    ks, bs, par, q = ks[order], bs[order], par[order], q[order]
    slot = np.arange(len(ks)) - np.concatenate([[0], np.cumsum(count)[:-1]])[ks]
    q_all = np.full((steps, size, 7), np.nan)
    live_all = np.zeros((steps, size), bool)
    par_all = np.full((steps, size), np.nan)
    lab_all = np.zeros((steps, size), np.int64)
    q_all[ks, slot], live_all[ks, slot], par_all[ks, slot], lab_all[ks, slot] = q, True, par, bs
    return q_all, live_all, par_all, lab_all, apart


def _continuation_states(problem: SpatialProblem, task: _Task) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                                          np.ndarray, None]:
    """Without a closed form, the states are the samples of the curves :func:`selfmotion7.continuation`
    finds at each reference (its random restarts seeded by the step): the layout of :func:`_grid_states`,
    the parameter the arc length along a curve and the label its index."""
    sets = [s7.continuation(problem.arm.model, task.pos[k], task.rot[k], "ee", rng=np.random.default_rng(k))
            for k in range(task.steps)]
    size = max(1, max(len(m.q) for m in sets))
    _check_slots(task.steps, size)
    q = np.full((task.steps, size, 7), np.nan)
    live = np.zeros((task.steps, size), bool)
    par = np.full((task.steps, size), np.nan)
    lab = np.zeros((task.steps, size), np.int64)
    for k, m in enumerate(sets):
        n = len(m.q)
        q[k, :n], par[k, :n], lab[k, :n] = m.q, m.parameter, m.branch
        live[k, :n] = task.margins(m.q) >= _INSIDE if n else False
    return q, live, par, lab, None


def _check_slots(steps: int, size: int) -> None:
    """ParameterError, before the programme's arrays are made, when ``steps × size`` slots would pass
    MAX_PROGRAMME_BYTES."""
    if steps * size * _STATE_BYTES > MAX_PROGRAMME_BYTES:
        raise ParameterError(f"the optimum's programme would take about {steps * size * _STATE_BYTES / 2 ** 30:.1f} "
                             f"GiB ({steps} steps × {size} states, the grid subdivided), at most 2 GiB: lower `grid`")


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


def _sampling(task: _Task, size: int) -> str:
    """How the programme sampled the self-motion sets, in words."""
    if task.closed is None:
        return f"the curves the continuation found, up to {size} samples a step: not certified complete"
    return f"{task.method} grid {len(task.grid)}, every branch"


def _requirement(problem: SpatialProblem) -> str:
    """The requirement the programme's states meet, in words (a spatial arm's guarded links are its
    ``guarded_link_geom_ids``: every link when it has a tool capsule)."""
    guarded = len(problem.arm.guarded_link_geom_ids)
    return problem.requirement.planned_words(guarded + 1, problem.d0) + " inside the joint ranges"


def plan(problem: SpatialProblem, params: OptimalParams | None = None) -> Plan7:
    """The least-displacement path from home through every reference, with its cost, refinement and bound."""
    params = OptimalParams() if params is None else params
    r = problem.arm.n - len(problem.rows)
    if r != 1:
        raise ParameterError(f"the optimum searches one degree of redundancy (n − m = 1); the task has {r}")
    task = _Task.of(problem, params)
    _check_memory(task)
    certified = task.closed is not None
    words = dict(parameter=task.method, certified=certified, spacing=task.spacing)
    q, live, parameter, label, apart = _grid_states(task) if certified else _continuation_states(problem, task)
    words["apart"] = apart
    path_q, path_par, path_lab, grid_cost, reached = _best_path(task, q, live, parameter, label)
    if reached < task.steps:
        step = reached + 1
        failure = failures.OPTIMUM7_DEAD_END(requirement=_requirement(problem), limit=math.degrees(MAX_JOINT_STEP),
                                             reached=reached, sampling=_sampling(task, q.shape[1]))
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
    while params.refine and certified and spacing >= params.refine_tol:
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


def sampled_sets(solver: s7.ArmAngleSolver | s7.Q7Solver, pos: np.ndarray, rot: np.ndarray,
                 parameter: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The compiled closed form at tool poses ``pos (K, 3)``, ``rot (K, 3, 3)`` and parameter values
    ``(P,)``: every label's configuration ``(K, P, 8, 7)`` [rad] and whether it lies inside the joint
    ranges ``(K, P, 8)``, as the solver's ``at`` gives them (held to it by the tests), about ten times
    faster."""
    parameter = np.asarray(parameter, dtype=float)
    k, p = len(pos), len(parameter)
    q = np.empty((k * p, _LABELS, 7))
    ok = np.empty((k * p, _LABELS), bool)
    _closed_states(*_Closed.of(solver).fields(), np.ascontiguousarray(pos, dtype=float),
                   np.ascontiguousarray(rot, dtype=float), np.repeat(np.arange(k, dtype=np.int64), p),
                   np.tile(parameter, k), q, ok)
    return q.reshape(k, p, _LABELS, 7), ok.reshape(k, p, _LABELS)


_kernels_loaded = False


def load_kernels(problem: SpatialProblem) -> None:
    """Run the compiled programme once in this process (on the task's first step alone), so that the
    optimal method's time leaves out numba's compilation or cache loading."""
    global _kernels_loaded
    if not _kernels_loaded:
        plan(replace(problem, clearance=problem.requirement, pose_references=problem.pose_references[:2]),
             OptimalParams(refine=False))
        _kernels_loaded = True


def record(out: Plan7, params: OptimalParams) -> dict:
    """The optimal method's record of ``out``: the parameters, and whether the closed form sampled every
    branch (``certified``), the grid's parameter spacing and the joints' (``grid_spacing``,
    ``joint_spacing``) with the cells the subdivision left further apart (``cells_apart``: singular
    passages), the refinement's finest spacing and its last level's gain (``bound``) [rad]."""
    return {**params.record(), "parameter": out.parameter, "certified": out.certified, "grid_spacing": out.spacing,
            "joint_spacing": out.spacing / _JOINT_SUBDIVISION if out.certified else out.spacing,
            "cells_apart": out.apart, "finest_spacing": out.finest,
            "grid_cost": out.grid_cost, "bound": out.bound}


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


# --- compiled: selfmotion7's closed forms, one configuration at a time ------------------------------------
# The same steps as ArmAngleSolver.solve and Q7Solver.solve (tests/test_optimal7.py holds them to those);
# the numpy forms spend ~50 µs a parameter value on the small stacked matrices, these ~2 µs.

_TWO_PI = 2.0 * math.pi
ARM_ANGLE, Q7 = 0, 1  # _Closed.kind


@dataclass(frozen=True, eq=False)
class _Closed:
    """A closed form's numbers as the kernels read them: ``kind``; the axes and anchors ``(7, 3)``, the tool
    frame at the reference angles, qpos0 and the ranges' ends (−π, +inf where a joint has none);
    ``points (3, 3)``: S, E, W of the arm angle or O2, O6 (and zeros) of q7; ``bend (4,)``: joint 4's
    straight angle [rad], the lever lengths lu, lv [m] and the offset along its axis [m] (selfmotion7._bend's)."""

    kind: int
    axes: np.ndarray
    anchors: np.ndarray
    tool_pos: np.ndarray
    tool_rot: np.ndarray
    qpos0: np.ndarray
    low: np.ndarray
    high: np.ndarray
    points: np.ndarray
    bend: np.ndarray

    @classmethod
    def of(cls, solver) -> _Closed:
        k = solver.kin
        if isinstance(solver, s7.ArmAngleSolver):
            g = solver.geometry
            kind, points, anchor, moving, fixed = ARM_ANGLE, np.stack([g.shoulder, g.elbow, g.wrist]), g.elbow, \
                g.wrist, g.shoulder
        else:
            kind, points = Q7, np.stack([solver.shoulder, solver.o6, np.zeros(3)])
            anchor, moving, fixed = k.anchors[3], solver.o6, solver.shoulder
        axis = k.axes[3]
        u, v = s7._perp(moving - anchor, axis), s7._perp(fixed - anchor, axis)
        straight = math.atan2(float(axis @ np.cross(u, v)), float(u @ v)) + math.pi
        bend = np.array([straight, np.linalg.norm(u), np.linalg.norm(v), float(axis @ (moving - fixed))])
        low = np.where(np.isfinite(k.ranges[:, 0]), k.ranges[:, 0], -math.pi)
        return cls(kind, np.ascontiguousarray(k.axes), np.ascontiguousarray(k.anchors), k.tool_pos.copy(),
                   np.ascontiguousarray(k.tool_rot), k.chain.qpos0.astype(float), low, k.ranges[:, 1].copy(),
                   np.ascontiguousarray(points), bend)

    def fields(self) -> tuple:
        return (self.kind, self.axes, self.anchors, self.tool_pos, self.tool_rot, self.qpos0, self.low, self.high,
                self.points, self.bend)


# Vectors are 3-tuples and matrices 3-tuples of rows: numba keeps them off the heap (arrays here cost more
# in allocation than in arithmetic).

@inlined
def _v(a):
    return a[0], a[1], a[2]


@inlined
def _add(a, b):
    return a[0] + b[0], a[1] + b[1], a[2] + b[2]


@inlined
def _sub(a, b):
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


@inlined
def _scale(s, a):
    return s * a[0], s * a[1], s * a[2]


@inlined
def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@inlined
def _cross(a, b):
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@inlined
def _unit(a):
    return _scale(1.0 / math.sqrt(_dot(a, a)), a)


@inlined
def _perp(v, axis):
    return _sub(v, _scale(_dot(v, axis), axis))


@inlined
def _mv(m, v):
    return _dot(m[0], v), _dot(m[1], v), _dot(m[2], v)


@inlined
def _mt(m):
    return (m[0][0], m[1][0], m[2][0]), (m[0][1], m[1][1], m[2][1]), (m[0][2], m[1][2], m[2][2])


@inlined
def _mm(a, b):
    c = _mt(b)
    return _mv(c, a[0]), _mv(c, a[1]), _mv(c, a[2])


@inlined
def _m(a):
    return _v(a[0]), _v(a[1]), _v(a[2])


@inlined
def _rot(axis, angle):
    """Rodrigues: the rotation by ``angle`` about unit ``axis``."""
    x, y, z = axis
    s, c = math.sin(angle), math.cos(angle)
    t = 1.0 - c
    return ((c + t * x * x, t * x * y - s * z, t * x * z + s * y),
            (t * x * y + s * z, c + t * y * y, t * y * z - s * x),
            (t * x * z - s * y, t * y * z + s * x, c + t * z * z))


@inlined
def _turn_angle(axis, p, q):
    pp, qp = _perp(p, axis), _perp(q, axis)
    return math.atan2(_dot(axis, _cross(pp, qp)), _dot(pp, qp))


@inlined
def _frame(x, hint):
    """The rotation whose columns are x, the unit part of hint perpendicular to it, and their cross product."""
    y = _unit(_perp(hint, x))
    return _mt((x, y, _cross(x, y)))


@inlined
def _spherical(w1, w2, w3, r, sign):
    """Root ``sign`` (+1: selfmotion7.spherical_angles' first) of Rot(w1, a) Rot(w2, b) Rot(w3, c) = r."""
    p, q = w3, _mv(r, w3)
    k = _dot(w1, w2)
    a2, a1 = _dot(w2, p), _dot(w1, q)
    alpha = (k * a2 - a1) / (k * k - 1.0)
    beta = (k * a1 - a2) / (k * k - 1.0)
    n = _cross(w1, w2)
    g = math.sqrt(max((_dot(p, p) - alpha ** 2 - beta ** 2 - 2.0 * alpha * beta * k) / _dot(n, n), 0.0))
    c = _sub(_add(_scale(alpha, w1), _scale(beta, w2)), _scale(sign * g, n))
    b = _turn_angle(w2, p, c)
    a = _turn_angle(w1, c, q)
    rest = _mm(_mt(_mm(_rot(w1, a), _rot(w2, b))), r)
    return a, b, _turn_angle(w3, w2, _mv(rest, w2))


@inlined
def _bends(bend, distance):
    """Joint 4's two offsets (bend ±1) that put the moving point at ``distance`` [m] (NaN: none)."""
    straight, lu, lv, offset = bend[0], bend[1], bend[2], bend[3]
    c = (lu * lu + lv * lv - (distance * distance - offset * offset)) / (2.0 * lu * lv)
    b = math.pi - math.acos(c) if abs(c) <= 1.0 else math.nan
    return straight + b, straight - b


@inlined
def _tool_point(tool_pos, tool_rot, point0, pos, rot):
    return _add(pos, _mv(rot, _mv(_mt(tool_rot), _sub(point0, tool_pos))))


@inlined
def _put(row, d123, d4, d5, d6, d7):
    row[0], row[1], row[2], row[3], row[4], row[5], row[6] = d123[0], d123[1], d123[2], d4, d5, d6, d7


@compiled
def _closed_form(kind, axes, anchors, tool_pos, tool_rot, qpos0, points, bend, pos, rot, t, out):
    """The 8 labels' joint offsets from qpos0 ``out (8, 7)`` (label order as selfmotion7's results
    sorted, NaN rows without a solution) at tool pose (pos, rot) and parameter ``t`` (ψ or q7 [rad])."""
    w0, w1, w2, w3, w4, w5, w6 = (_v(axes[0]), _v(axes[1]), _v(axes[2]), _v(axes[3]), _v(axes[4]), _v(axes[5]),
                                  _v(axes[6]))
    tp, tr, p, r = _v(tool_pos), _m(tool_rot), _v(pos), _m(rot)
    if kind == ARM_ANGLE:
        s, e, w = _v(points[0]), _v(points[1]), _v(points[2])
        b = _sub(_tool_point(tp, tr, w, p, r), s)
        b_unit = _unit(b)
        lean = _perp(w0, b_unit)
        base = w0 if math.sqrt(_dot(lean, lean)) > 1e-12 else (1.0, 0.0, 0.0)
        ref = _unit(_perp(base, b_unit))
        elbow_y = _add(_scale(math.cos(t), ref), _scale(math.sin(t), _cross(b_unit, ref)))
        bends = _bends(bend, math.sqrt(_dot(b, b)))
        rg = _mm(r, _mt(tr))
        for ei in range(2):
            d4 = bends[ei]
            turn4 = _rot(w3, d4)
            a = _sub(_add(_mv(turn4, _sub(w, e)), e), s)
            rs = _mm(_frame(b_unit, elbow_y), _mt(_frame(_unit(a), _sub(e, s))))
            for si in range(2):
                d123 = _spherical(w0, w1, w2, rs, 1.0 if si == 0 else -1.0)
                r123 = _mm(_mm(_rot(w0, d123[0]), _rot(w1, d123[1])), _rot(w2, d123[2]))
                rw = _mm(_mt(_mm(r123, turn4)), rg)
                for wi in range(2):
                    d567 = _spherical(w4, w5, w6, rw, 1.0 if wi == 0 else -1.0)
                    _put(out[4 * ei + 2 * si + wi], d123, d4, d567[0], d567[1], d567[2])
        return
    o2, o6, a3, a6 = _v(points[0]), _v(points[1]), _v(anchors[3]), _v(anchors[6])
    d7 = t - qpos0[6]
    back7 = _mt(_rot(w6, d7))
    r_g = _mm(_mm(r, _mt(tr)), back7)
    b = _sub(_tool_point(tp, tr, _add(_mv(back7, _sub(o6, a6)), a6), p, r), o2)
    b_unit = _unit(b)
    bends = _bends(bend, math.sqrt(_dot(b, b)))
    n6 = _mv(r_g, w5)
    v = _unit(_cross(w5, w4))
    for ei in range(2):
        d4 = bends[ei]
        turn4 = _rot(w3, d4)
        a = _sub(_add(_mv(turn4, _sub(o6, a3)), a3), o2)
        r0 = _mm(_frame(b_unit, w0), _mt(_frame(_unit(a), w0)))
        m = _mv(r0, _mv(turn4, w4))
        m_par = _scale(_dot(m, b_unit), b_unit)
        big_a = _dot(_sub(m, m_par), n6)
        big_b = _dot(_cross(b_unit, m), n6)
        big_c = _dot(w4, w5) - _dot(m_par, n6)
        ratio = big_c / math.hypot(big_a, big_b)
        half = math.acos(ratio) if abs(ratio) <= 1.0 else math.nan
        for fi in range(2):
            phi = math.atan2(big_b, big_a) + (half if fi == 0 else -half)
            rs = _mm(_rot(b_unit, phi), r0)
            for si in range(2):
                d123 = _spherical(w0, w1, w2, rs, 1.0 if si == 0 else -1.0)
                r123 = _mm(_mm(_rot(w0, d123[0]), _rot(w1, d123[1])), _rot(w2, d123[2]))
                x = _mm(_mt(_mm(r123, turn4)), r_g)
                d5 = _turn_angle(w4, w5, _mv(x, w5))
                d6 = _turn_angle(w5, v, _mv(_mt(_rot(w4, d5)), _mv(x, v)))
                _put(out[4 * ei + 2 * si + fi], d123, d4, d5, d6, d7)


@compiled
def _closed_states(kind, axes, anchors, tool_pos, tool_rot, qpos0, low, high, points, bend, pos, rot, steps, t,
                   q, ok):
    """Every label's configuration ``q (M, 8, 7)`` [rad] at references ``steps (M,)`` and parameters ``t
    (M,)``, each joint's value in its range (selfmotion7.into_range), and whether it exists in range
    ``ok (M, 8)``."""
    d = np.empty((8, 7))
    for i in range(steps.shape[0]):
        _closed_form(kind, axes, anchors, tool_pos, tool_rot, qpos0, points, bend, pos[steps[i]],
                     rot[steps[i]], t[i], d)
        for b in range(8):
            good = True
            for j in range(7):
                x = qpos0[j] + d[b, j]
                x = low[j] + (x - low[j]) % _TWO_PI
                q[i, b, j] = x
                good = good and x <= high[j]
            ok[i, b] = good
