"""The globally least total joint displacement path: dynamic programming on the self-motion curves.

Beyond the paper. Every step's configurations that meet the pose exactly form a curve,
parameterised by θ1 and the elbow branch (:mod:`mjredund.selfmotion`). A dynamic programme over a grid of
θ1 on both branches, infeasible nodes dropped and every joint limited to MAX_JOINT_STEP per step, finds
the path from θ0 of least Σ_k Σ_i |θ_i(k) − θ_i(k−1)|: the global optimum up to the discretisation.
A pure grid would be biased: the least L1 move between two poses holds one joint still (or rides the
clearance boundary), which a grid can only approximate, paying up to a cell's worth of motion at every
step. So besides its nodes the programme keeps exact off-grid states: the points that hold a joint of a
state still, and the points on the clearance boundary, each cell keeping the cheapest one nearest it.
The refinement re-runs the same programme in a tube of θ1 around the path with ever finer spacing until
``refine_tol``; the tube contains the path, so the cost never rises, and since the whole path moves at
once (not one step at a time) the L1 cost's kinks do not stall it. Every configuration is computed in
closed form, so the pose is met to rounding error (~1e-15).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from mjredund import clearance, selfmotion
from mjredund.errors import ParameterError
from mjredund.params import Params, flag, integer, number
from mjredund.solvers.base import Result
from mjredund.task import MAX_JOINT_STEP, TOOL_CLEARANCE, Problem

_TUBE_SHRINK = 4.0  # each refinement level divides the θ1 spacing by this
_MIN_GAIN = 1e-9  # [rad] a pass that gains less ends its level
_MAX_PASSES = 30  # re-centred tube programmes per refinement level, at most
_TUBE_SUBSLOTS = 4  # off-grid slots per tube cell
_FOLD_SIN = math.sin(math.radians(30.0))  # |sin θ3| below which a tube holds both branches' nodes
_RANKS = 4  # arrivals per slot whose clearance is checked
_LIMIT_SLACK = 1e-12  # [rad] so that a grid move of exactly MAX_JOINT_STEP counts as allowed
# Boundary points stay this far inside [m], so that rounding in a recomputation cannot push them out.
_BOUNDARY_MARGIN = 1e-12
_BISECTIONS = 40  # a 10° cell halved 40 times: 2e-13 rad from the clearance boundary


@dataclass(frozen=True)
class OptimalParams(Params):
    """Discretisation and refinement of the dynamic programme.

    grid: θ1 nodes over a full turn (spacing 2π / grid [rad]), one at θ0's θ1; ≥ 36 so that one
        grid move fits in MAX_JOINT_STEP.
    subslots: off-grid states kept per grid cell (their θ1 resolution is 2π / (grid · subslots)).
    refine: whether to refine the grid optimum continuously (the tube programmes).
    refine_tol: finest θ1 spacing of the refinement [rad], below the first tube's (π / grid).
    tube: tube half-width in nodes; a level of spacing s spans ±tube · s around the path, and the
        next level's spacing is s / 4.
    """

    grid: int = integer(90, 36, 720)
    subslots: int = integer(16, 1, 64)
    refine: bool = flag(True)
    refine_tol: float = number(1e-6, 0.0, math.pi / 36, low_open=True, unit="rad")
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


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def _angle_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """|a − b| the shorter way round, for angles in [−π, π)."""
    diff = np.abs(a - b)
    return np.minimum(diff, 2 * np.pi - diff)


def _margin(problem: Problem, q: np.ndarray, reachable: np.ndarray) -> np.ndarray:
    """Least guarded distance less d0 [m] (≥ 0: the clearance constraint holds); NaN if unreachable."""
    safe = np.where(reachable[..., None], q, 0.0)
    return np.where(reachable, problem.distances(safe).min(axis=-1) - problem.d0, np.nan)


def _feasible(problem: Problem, q: np.ndarray, reachable: np.ndarray) -> np.ndarray:
    """Nodes that meet the clearance mode's constraint. (The tool's clearance depends on the pose
    alone, so it is checked once, on the path.)"""
    with np.errstate(invalid="ignore"):
        return _margin(problem, q, reachable) >= 0.0


@dataclass(frozen=True)
class _Layout:
    """Where the θ1 nodes of every step lie: ``origin[k] + spacing · j``, j = 0 … nodes − 1, on both
    branches. ``cyclic``: the nodes go once round (the global grid), and a state reaches the nodes
    within ``band`` of its own; otherwise (a tube) it may reach them all."""

    origin: np.ndarray  # (K,) [rad]
    spacing: float  # [rad]
    nodes: int
    subslots: int
    cyclic: bool
    band: int = 0

    @property
    def slots(self) -> int:
        """Off-grid slots per branch."""
        return self.nodes * self.subslots if self.cyclic else (self.nodes - 1) * self.subslots + 1

    def slot(self, k: int, theta1: np.ndarray, elbow: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Off-grid slot (branch-major) nearest each θ1 at step k, and whether it exists."""
        j = np.rint((theta1 - self.origin[k]) * (self.subslots / self.spacing)).astype(np.intp)
        if self.cyclic:
            j %= self.slots
            inside = np.ones(j.shape, dtype=bool)
        else:
            inside = (j >= 0) & (j < self.slots)
        return np.where(elbow > 0, 0, self.slots) + np.clip(j, 0, self.slots - 1), inside


def _boundary_nodes(problem: Problem, theta1: np.ndarray, margin: np.ndarray, cyclic: bool
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Points on the clearance boundary between neighbouring nodes, on its feasible side
    (within _BISECTIONS halvings of a cell): where a path rides the obstacle it runs along them.

    ``theta1 (K, G)`` the nodes, ``margin (K, 2, G)`` their margins per branch. Returns the step
    (0-based), θ1 and elbow of each point, ``(E,)``.
    """
    nxt = np.roll(margin, -1, axis=2)
    with np.errstate(invalid="ignore"):
        cross = (margin >= _BOUNDARY_MARGIN) != (nxt >= _BOUNDARY_MARGIN)
    cross &= np.isfinite(margin) & np.isfinite(nxt)
    if not cyclic:
        cross[..., -1] = False
    k, b, j = np.nonzero(cross)
    elbow = np.array(selfmotion.BRANCHES)[b]
    spacing = theta1[0, 1] - theta1[0, 0]
    first_in = margin[k, b, j] >= _BOUNDARY_MARGIN
    inside = np.where(first_in, theta1[k, j], theta1[k, j] + spacing)  # the feasible end
    outside = np.where(first_in, theta1[k, j] + spacing, theta1[k, j])
    refs = problem.references[1:][k]
    for _ in range(_BISECTIONS if k.size else 0):
        mid = 0.5 * (inside + outside)
        q, reach = selfmotion.configurations(problem.arm, refs, mid, elbow)
        with np.errstate(invalid="ignore"):
            ok = _margin(problem, q, reach) >= _BOUNDARY_MARGIN
        inside, outside = np.where(ok, mid, inside), np.where(ok, outside, mid)
    return k, inside, elbow


def _programme(problem: Problem, layout: _Layout, keep: np.ndarray | None = None,
               allow: np.ndarray | None = None):
    """The dynamic programme over the nodes of ``layout`` with exact off-grid states beside them.

    A state reaches the nodes of the next step (within the band), the clearance-boundary points, and
    the off-grid points that hold one of its joints still: the least L1 move between two poses holds a
    joint, and a pure grid would charge each such step up to a cell's worth of extra motion, which
    biases the choice of path. Each node keeps its own state; each off-grid slot (``subslots`` per cell)
    keeps the cheapest arrival nearest it, so every path through the nodes stays available.
    ``allow (K, 2·nodes)`` limits the nodes used; ``keep`` marks nodes to hold feasible whatever the
    rounding (the tube's current path).
    Returns θ1 ``(k,)`` and elbow ``(k,)`` of the best path over the steps reached, its cost as the
    programme accumulated it [rad], and the first step with no reachable state (or None).
    """
    arm = problem.arm
    limit = MAX_JOINT_STEP + _LIMIT_SLACK
    steps, g = len(layout.origin), layout.nodes
    elbows = np.array(selfmotion.BRANCHES)
    refs = problem.references[1:]
    theta_nodes = layout.origin[:, None] + layout.spacing * np.arange(g)[None, :]  # (K, G)
    q_nodes, reach = selfmotion.configurations(arm, refs[:, None, None, :], theta_nodes[:, None, :],
                                               elbows[None, :, None])
    margin = _margin(problem, q_nodes, reach)  # (K, 2, G)
    with np.errstate(invalid="ignore"):
        feas = (margin >= 0).reshape(steps, 2 * g)
    if allow is not None:
        feas &= allow
    if keep is not None:
        feas |= keep
    q_nodes = _wrap(q_nodes).reshape(steps, 2 * g, -1)  # node b·G + j
    theta_flat, elbow_flat = np.tile(theta_nodes, 2), np.repeat(elbows, g)
    bk, bt, be = _boundary_nodes(problem, theta_nodes, margin, layout.cyclic)
    bq = _wrap(selfmotion.configurations(arm, refs[bk], bt, be)[0])
    n_nodes, n_slots = 2 * g, 2 * layout.slots
    offsets = np.arange(-layout.band, layout.band + 1)
    fine_offsets = np.arange(-layout.band * layout.subslots, layout.band * layout.subslots + 1)

    def candidates(k, theta_to, elbow_to):
        """Previous states that may lead to the given points: the band (cyclic) or all live ones."""
        if not layout.cyclic:
            live = np.flatnonzero(np.isfinite(value))
            return np.broadcast_to(live, (len(theta_to), live.size))
        j = np.rint((theta_to - layout.origin[k - 1]) / layout.spacing).astype(np.intp)
        j = (j[:, None] - offsets[None, :]) % g
        jf = layout.slot(k - 1, theta_to, np.ones_like(theta_to))[0]
        jf = (jf[:, None] - fine_offsets[None, :]) % layout.slots
        extra = np.arange(n_nodes + n_slots, len(value))
        return np.concatenate([j, j + g, n_nodes + jf, n_nodes + layout.slots + jf,
                               np.broadcast_to(extra, (len(theta_to), extra.size))], axis=1)

    def best_from(k, q_to, theta_to, elbow_to):
        cand = candidates(k, theta_to, elbow_to)
        diff = _angle_distance(q_to[:, None, :], q_state[cand])
        with np.errstate(invalid="ignore"):
            total = value[cand] + np.where(diff.max(axis=-1) <= limit, diff.sum(axis=-1), np.inf)
        rows = np.arange(len(q_to))
        if not cand.shape[1]:
            return np.full(len(q_to), np.inf), np.zeros(len(q_to), dtype=np.intp)
        best = np.argmin(total, axis=1)
        return total[rows, best], cand[rows, best]

    # States: cost to come, θ1, elbow and wrapped configuration; nodes, then off-grid slots, then the
    # step's boundary points. At k = 0 the only state is θ0.
    value, q_state = np.zeros(1), _wrap(arm.home)[None, :]
    value = np.concatenate([np.full(n_nodes + n_slots, np.inf), value])
    q_state = np.concatenate([np.full((n_nodes + n_slots, arm.n), np.nan), q_state])
    history = []
    for k in range(steps):
        at = bk == k
        size = n_nodes + n_slots + int(at.sum())
        new_value = np.full(size, np.inf)
        back = np.zeros(size, dtype=np.intp)
        new_theta = np.concatenate([theta_flat[k], np.full(n_slots, np.nan), bt[at]])
        new_elbow = np.concatenate([elbow_flat, np.ones(n_slots), be[at]])
        new_q = np.concatenate([q_nodes[k], np.full((n_slots, arm.n), np.nan), bq[at]])
        rows = np.flatnonzero(feas[k])
        new_value[rows], back[rows] = best_from(k, q_nodes[k, rows], theta_flat[k, rows], elbow_flat[rows])
        tail = slice(n_nodes + n_slots, size)
        new_value[tail], back[tail] = best_from(k, bq[at], bt[at], be[at])
        _hold_arrivals(problem, layout, k, value, q_state,
                       (new_value, back, new_theta, new_elbow, new_q), n_nodes)
        if not np.isfinite(new_value).any():
            break
        history.append((new_theta, new_elbow, back))
        value, q_state = new_value, new_q
    failed = None if len(history) == steps else len(history) + 1
    idx = np.empty(len(history), dtype=np.intp)
    cost = 0.0
    if history:
        idx[-1] = int(np.argmin(value))
        cost = float(value[idx[-1]])
    for k in range(len(history) - 1, 0, -1):
        idx[k - 1] = history[k][2][idx[k]]
    theta1 = np.array([history[k][0][idx[k]] for k in range(len(history))])
    elbow = np.array([history[k][1][idx[k]] for k in range(len(history))])
    return theta1, elbow, cost, failed


def _hold_arrivals(problem: Problem, layout: _Layout, k: int, value: np.ndarray, q_state: np.ndarray,
                   new: tuple, n_nodes: int) -> None:
    """Put into the off-grid slots of step k the cheapest feasible arrivals that hold a joint still.

    Feasibility is checked lazily: only the few cheapest arrivals per slot (_RANKS) are examined.
    """
    arm = problem.arm
    limit = MAX_JOINT_STEP + _LIMIT_SLACK
    new_value, back, new_theta, new_elbow, new_q = new
    ref = problem.references[1 + k]
    live = np.flatnonzero(np.isfinite(value))
    parts = []
    for joint in range(arm.n):
        t1, el = selfmotion.holding(arm, ref, joint, q_state[live, joint])
        parts.append((t1.ravel(), el.ravel(), np.repeat(live, 2)))
    t1, el, src = (np.concatenate(p) for p in zip(*parts, strict=True))
    real = np.isfinite(t1)
    t1, el, src = t1[real], el[real], src[real]
    q_new, reach = selfmotion.configurations(arm, ref, t1, el)
    q_new = _wrap(q_new)
    diff = _angle_distance(q_new, q_state[src])
    with np.errstate(invalid="ignore"):
        ok = reach & (diff.max(axis=-1) <= limit)
    dest, inside = layout.slot(k, t1, el)
    ok &= inside
    if not ok.any():
        return
    t1, el, src, q_new, dest = t1[ok], el[ok], src[ok], q_new[ok], dest[ok]
    tot = value[src] + diff[ok].sum(axis=-1)
    order = np.lexsort((tot, dest))
    d_sorted = dest[order]
    start = np.r_[True, d_sorted[1:] != d_sorted[:-1]]
    group_start = np.flatnonzero(start)[np.cumsum(start) - 1]
    rank = np.arange(order.size) - group_start
    look = order[rank < _RANKS]
    good = _feasible(problem, q_new[look], np.ones(look.size, dtype=bool))
    look = look[good]  # still sorted by (slot, cost): the first of each slot is its cheapest
    d = dest[look]
    first = look[np.r_[True, d[1:] != d[:-1]]] if look.size else look
    slot = n_nodes + dest[first]
    new_value[slot], back[slot], new_q[slot] = tot[first], src[first], q_new[first]
    new_theta[slot], new_elbow[slot] = t1[first], el[first]


def _unwrap_path(home: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The joint path from θ0 through configurations ``q (K, n)``, each angle's representative
    nearest the previous step's (the displacement is the wrapped one), ``(K + 1, n)``."""
    path = np.empty((len(q) + 1, len(home)))
    path[0] = home
    for k in range(len(q)):
        path[k + 1] = path[k] + _wrap(q[k] - path[k])
    return path


def _cost(path: np.ndarray) -> float:
    return float(np.abs(np.diff(path, axis=0)).sum())


def _grid_programme(problem: Problem, params: OptimalParams):
    """The programme on the global θ1 grid (centred on θ0's θ1), band |Δθ1| ≤ MAX_JOINT_STEP."""
    spacing = 2 * math.pi / params.grid
    layout = _Layout(origin=np.full(problem.steps, problem.arm.home[0]), spacing=spacing,
                     nodes=params.grid, subslots=params.subslots, cyclic=True,
                     band=int(math.floor(MAX_JOINT_STEP / spacing + 1e-9)))
    return _programme(problem, layout)


def _tube_programme(problem: Problem, theta1: np.ndarray, elbow: np.ndarray, spacing: float,
                    half: int, subslots: int) -> tuple[np.ndarray, np.ndarray, float]:
    """The programme in a tube ``theta1 ± half · spacing`` around a path, all transitions; its nodes
    include the path, so the result is never worse. Returns the new θ1 and elbow ``(K,)`` and cost."""
    layout = _Layout(origin=theta1 - half * spacing, spacing=spacing, nodes=2 * half + 1,
                     subslots=subslots, cyclic=False)
    steps, own = np.arange(len(theta1)), np.where(elbow > 0, 0, 1)
    keep = np.zeros((len(theta1), 2, 2 * half + 1), dtype=bool)
    keep[steps, own, half] = True
    # The other branch's nodes only near the fold, where the branches meet (θ3 near 0 or π).
    q, _ = selfmotion.configurations(problem.arm, problem.references[1:], theta1, elbow)
    allow = np.ones_like(keep)
    allow[steps, 1 - own, :] = (np.abs(np.sin(q[:, 2])) < _FOLD_SIN)[:, None]
    theta_new, elbow_new, cost, failed = _programme(problem, layout, keep.reshape(len(theta1), -1),
                                                    allow.reshape(len(theta1), -1))
    if failed is not None:  # the tube holds the path itself, so this would be a bug
        raise RuntimeError(f"tube programme lost the path at step {failed}")
    return theta_new, elbow_new, cost


def _path(problem: Problem, theta1: np.ndarray, elbow: np.ndarray) -> np.ndarray:
    q, _ = selfmotion.configurations(problem.arm, problem.references[1:len(theta1) + 1], theta1, elbow)
    return _unwrap_path(problem.arm.home, q)


def plan(problem: Problem, params: OptimalParams | None = None) -> Plan:
    """The least-displacement path from θ0 through every reference, with its cost and refinement."""
    params = OptimalParams() if params is None else params
    selfmotion.check_one_redundancy(problem.arm)
    theta1, elbow, grid_cost, failed = _grid_programme(problem, params)
    path = _path(problem, theta1, elbow)
    if failed is not None:
        return Plan(path, grid_cost, grid_cost, 0, failed,
                    f"step {failed}: no configuration meets the pose and the {problem.clearance} clearance "
                    f"within {math.degrees(MAX_JOINT_STEP):g}° per joint of any path that reaches step "
                    f"{failed - 1} (θ1 grid {params.grid})")
    tool = clearance.link_distances(problem.arm, path[1:])[:, -1]  # the same for any path: the pose fixes it
    if np.any(tool < TOOL_CLEARANCE):
        k = int(np.argmax(tool < TOOL_CLEARANCE)) + 1
        return Plan(path[:k], _cost(path[:k]), grid_cost, 0, k,
                    f"step {k}: the pose puts the tool {-tool[k - 1] * 1e3:.2f} mm into the obstacle "
                    f"(at most {-TOOL_CLEARANCE * 1e3:g} mm)")
    passes = 0
    cost = grid_cost
    spacing = math.pi / params.grid  # the first tube: half the grid spacing
    while params.refine and spacing >= params.refine_tol:
        for _ in range(_MAX_PASSES):
            passes += 1
            theta1_new, elbow_new, cost_new = _tube_programme(problem, theta1, elbow, spacing,
                                                              params.tube, _TUBE_SUBSLOTS)
            gain = cost - cost_new
            if gain > 0:
                theta1, elbow, cost = theta1_new, elbow_new, cost_new
                path = _path(problem, theta1, elbow)
            if gain < _MIN_GAIN:
                break
        spacing /= _TUBE_SHRINK
    return Plan(path, cost, grid_cost, passes)


def solve(problem: Problem, params: OptimalParams | None = None, rng: np.random.Generator | None = None
          ) -> Result:
    """The optimum as a Result. Deterministic: ``rng`` is accepted for the common signature and unused.

    A global method has no per-step time: the circle's solve time is spread evenly over the steps, and
    ``iterations`` holds the refinement's tube programmes (the same for every step).
    """
    params = OptimalParams() if params is None else params
    t0 = time.perf_counter()
    out = plan(problem, params)
    elapsed = time.perf_counter() - t0
    steps_done = len(out.q) - 1 if out.failed_step is None else out.failed_step
    times = np.full(steps_done, elapsed / max(steps_done, 1))
    iterations = np.full(steps_done, 1 + out.passes)
    return Result("optimal", out.q, out.failed_step is None, out.message, iterations, times,
                  params.record(), failed_step=out.failed_step)
