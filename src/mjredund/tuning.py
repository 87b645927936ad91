"""A fair comparison: every method at its defaults and at its best configuration, the best found on the
training split of the tasks and scored on the held-out split it never saw.

A task's split is a function of its id alone (:func:`mjredund.suites.split_of`, with its suite file's
``train_fraction``, default 0.5), so it is the same on every machine and whatever other tasks a sweep
holds. The workflow, each step a sweep into one results database (rows keyed as any sweep's)::

    from mjredund import tuning
    best = tuning.tune(db, tasks, ["gpm-mxdc", "ga"], seeds=range(3), pool=pool)
    tuning.held_out(db, tasks, best, seeds=range(3), pool=pool)

:func:`tune` ``(db, tasks, methods, modes=CLEARANCE_MODES, seeds=(0,), pool=None, progress=False)``
    sweeps every configuration of each method's search space (:data:`SEARCH_SPACES`, the defaults among
    them) on the tasks of the training split only, scores each per mode (:func:`score`), and returns
    ``{(method, mode): Tuned}``: the best configuration and its training score. It also writes them to the
    database's ``tuned`` table (one row per method and mode, replaced by a later tuning), which is how
    the report tells a tuned run from another. ``pool``: a sweep pool (``sweep.InlinePool``,
    ``LocalPool``, ``DaskPool``); None runs in this process. ``methods`` may be one name.
:func:`held_out` ``(db, tasks, best, seeds=(0,), pool=None, progress=False)``
    sweeps, on the tasks of the test split only, each method at its defaults (params ``{}``) and at its
    tuned configuration ``best`` (what :func:`tune` returned), in the modes ``best`` holds; returns the
    cases and the sweep's :class:`mjredund.sweep.Outcome`. :func:`evaluate` (same arguments) does the
    same on every task given, whatever its split: the training split's rows show what tuning gained on
    the tasks it could see, beside the held-out split's.

Which run is which: a held-out run is one on a task whose ``tasks.split`` is ``test``; it is a defaults
run when its params are ``{}``, and a tuned run when its params are the ``tuned`` table's configuration
for its method and mode realised for its task (:func:`realise`). When the best configuration is the
defaults, the two are the same runs.

A search point is a dict of parameter values, as ``--param`` takes them, except the GA's box: its
``delta_theta_deg`` is one half-width in degrees for every joint, made into the n-tuple of the task's
``n_joints`` by :func:`realise` (tasks of a suite may differ in n). Stochastic methods are scored over
every seed given.
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np

from mjredund import sweep
from mjredund.errors import MjRedundError
from mjredund.task import CLEARANCE_MODES

SAMPLE_SEED = 20261217  # of the random sample of a search space larger than MAX_CONFIGS
MAX_CONFIGS = 16  # configurations of one method besides its defaults: affordable on a suite


@dataclass(frozen=True)
class Space:
    """A method's search space: the product of ``values``, or a seeded sample of MAX_CONFIGS of it when
    larger; the defaults (``{}``) are always searched too."""

    values: dict[str, tuple]
    why: str


# Per method the parameters its authors (or the paper) tune; angles of the GA's box in degrees.
SEARCH_SPACES: dict[str, Space] = {
    # Up to the values the seven-joint arms need: MXDC completes the Panda's task only at ψ_max ≥ 0.8,
    # RPF only at ρ0 = 0.12 m (the README's sensitivity study on the Panda).
    "gpm-mxdc": Space({"psi_max": (0.1, 0.2, 0.4, 0.8, 1.6), "psi_schedule": ("ramp", "constant")},
                      "the paper's ψ_max, under its ramp and held constant"),
    "gpm-rpf": Space({"eta": (0.1, 0.3, 1.0, 3.0), "rho0": (0.015, 0.03, 0.06, 0.12)},
                     "the paper's η and ρ0 of the repulsive potential"),
    "ga": Space({"delta_theta_deg": (6.0, 8.0, 10.0), "population": (20, 50), "max_generations": (50, 100)},
                "the GA's box (one half-width for every joint), population and generations"),
    "ejm": Space({"max_reference_move": tuple(math.radians(d) for d in (3.0, 6.0, 9.0)),
                  "max_iteration_step": (0.05, 0.1, 0.2)},
                 "how far a reference and a Newton step may move the joints"),
    "mink": Space({"posture_cost": (1e-4, 1e-3, 1e-2), "dt": (0.005, 0.01, 0.02),
                   "detection_distance": (0.01, 0.02, 0.05), "collision_gain": (0.5, 0.85, 1.0),
                   "safety_margin": (0.0, 0.002, 0.005)},
                  "posture cost and the collision constraint: its gain, reach and a margin over d0 (sampled)"),
    "pink": Space({"barrier_gain": (0.3, 1.0, 3.0), "safe_displacement_gain": (0.3, 1.0, 3.0),
                   "dt": (0.5, 1.0, 2.0), "margin": (1e-5, 1e-3, 5e-3)},
                  "the collision barrier's gains, step and margin (sampled)"),
}


def configurations(method: str) -> list[dict[str, Any]]:
    """The search points of ``method``: the defaults ``{}`` first, then the product of its space in
    order, or a sample of MAX_CONFIGS of it (seeded, in product order); only the defaults for a method
    without a space."""
    space = SEARCH_SPACES.get(method)
    if space is None:
        return [{}]
    names = list(space.values)
    points = [dict(zip(names, vs, strict=True)) for vs in itertools.product(*space.values.values())]
    if len(points) > MAX_CONFIGS:
        picked = np.random.default_rng(SAMPLE_SEED).choice(len(points), MAX_CONFIGS, replace=False)
        points = [points[i] for i in sorted(picked)]
    return [{}, *points]


def realise(method: str, config: dict[str, Any], n_joints: int) -> dict[str, Any]:
    """The parameter overrides of search point ``config`` on a task of ``n_joints`` (the GA's
    ``delta_theta_deg`` becomes ``delta_theta``, that angle [rad] for each joint)."""
    out = {k: v for k, v in config.items() if k != "delta_theta_deg"}
    if "delta_theta_deg" in config:
        out["delta_theta"] = (math.radians(config["delta_theta_deg"]),) * n_joints
    return out


def describe(config: dict[str, Any]) -> str:
    """A search point in words."""
    if not config:
        return "the defaults"
    parts = []
    for k, v in config.items():
        if k == "delta_theta_deg":
            parts.append(f"Δθ {v:g}° for every joint")
        else:
            parts.append(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}")
    return ", ".join(parts)


@dataclass(frozen=True)
class Score:
    """A configuration's figures over its runs in one mode: runs, successes, the median gap Σ|Δθ| ÷
    optimum of the successful runs on tasks whose optimum is known, the mean Σ|Δθ| [rad] of all successful
    runs."""

    runs: int
    ok: int
    gap_median: float | None
    mean_total: float | None

    @property
    def rate(self) -> float:
        return self.ok / self.runs if self.runs else 0.0

    def key(self) -> tuple:
        """Smaller is better: the success rate first, then the median gap, then the mean total (a missing
        figure is worst)."""
        return (-self.rate, math.inf if self.gap_median is None else self.gap_median,
                math.inf if self.mean_total is None else self.mean_total)


def score(rows: Sequence[tuple[str, float | None, float | None]]) -> Score:
    """The :class:`Score` of runs given as (status, Σ|Δθ|, the task's optimum in the mode or None)."""
    ok = [(t, o) for s, t, o in rows if s == "ok" and t is not None]
    gaps = [t / o for t, o in ok if o]
    return Score(len(rows), len(ok), float(np.median(gaps)) if gaps else None,
                 float(np.mean([t for t, _ in ok])) if ok else None)


@dataclass(frozen=True)
class Tuned:
    """The best configuration of a method in a mode and its training score."""

    method: str
    mode: str
    config: dict[str, Any]
    score: Score
    train_tasks: int
    configs: int


def _split(tasks: Sequence, split: str) -> list:
    chosen = sweep.select_split(tasks, split)
    if not chosen:
        raise MjRedundError(f"none of the {len(tasks)} tasks is in the {split} split")
    return chosen


def _cases(tasks: Sequence, method: str, modes: Sequence[str], seeds: Sequence[int],
           points: Sequence[dict[str, Any]]) -> dict[int, list[sweep.Case]]:
    """Per search point (its index in ``points``) the cases of ``method`` on ``tasks``, each task's
    parameters realised for its number of joints."""
    out: dict[int, list[sweep.Case]] = {}
    for task in tasks:
        for i, point in enumerate(points):
            out.setdefault(i, []).extend(
                sweep.plan_cases([task], [method], modes, seeds, {method: [realise(method, point, task.n_joints)]}))
    return out


def _run(db, tasks, cases: Sequence[sweep.Case], pool, progress: bool) -> sweep.Outcome:
    own = pool is None
    pool = sweep.InlinePool() if own else pool
    try:
        return sweep.run_sweep(db, tasks, list(dict.fromkeys(cases)), pool, progress=progress)
    finally:
        if own:
            pool.close()


def _rows(db, cases: Sequence[sweep.Case]) -> dict[str, tuple[str, float | None, float | None]]:
    """run_key -> (status, Σ|Δθ|, the task's optimum in the case's mode) of the cases' rows."""
    keys = {c.run_key for c in cases}
    con = sweep._open(db)
    try:
        return {k: (s, t, o) for k, s, t, o in con.execute(
            "SELECT r.run_key, r.status, r.total_joint_displacement, "
            "CASE r.mode WHEN 'ccp' THEN t.optimum_ccp WHEN 'links' THEN t.optimum_links END "
            "FROM runs r JOIN tasks t ON t.task_id = r.task_id") if k in keys}
    finally:
        con.close()


def tune(db, tasks: Sequence, methods: str | Sequence[str], modes: Sequence[str] = CLEARANCE_MODES,
         seeds: Sequence[int] = (0,), pool=None, progress: bool = False) -> dict[tuple[str, str], Tuned]:
    """The best configuration per method and mode on the training split of ``tasks`` (module docstring);
    ties on the score go to the earlier point of :func:`configurations` (the defaults first)."""
    methods = [methods] if isinstance(methods, str) else list(methods)
    train = _split(tasks, "train")
    plans = {m: (points, _cases(train, m, modes, seeds, points)) for m in methods if (points := configurations(m))}
    _run(db, train, [c for _, by in plans.values() for cs in by.values() for c in cs], pool, progress)
    best: dict[tuple[str, str], Tuned] = {}
    for method, (points, by_point) in plans.items():
        rows = _rows(db, [c for cs in by_point.values() for c in cs])
        for mode in modes:
            scored = [(score([rows[c.run_key] for c in by_point[i] if c.mode == mode and c.run_key in rows]), i)
                      for i in range(len(points))]
            s, i = min(scored, key=lambda si: (si[0].key(), si[1]))
            if s.runs:  # a method that runs on none of the training tasks has no best
                best[method, mode] = Tuned(method, mode, points[i], s, len(train), len(points))
    _store(db, best.values())
    return best


def _store(db, tuned) -> None:
    con = sweep._open(db)
    now = datetime.now(UTC).isoformat(timespec="milliseconds")
    try:
        with con:
            con.executemany(
                "INSERT OR REPLACE INTO tuned (method, mode, config, train_tasks, train_runs, train_success, "
                "train_gap_median, train_mean_total, configs, version, tuned_at) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
                [(t.method, t.mode, sweep.canonical_params(t.config), t.train_tasks, t.score.runs, t.score.rate,
                  t.score.gap_median, t.score.mean_total, t.configs, sweep.VERSION, now) for t in tuned])
    finally:
        con.close()


def evaluate(db, tasks: Sequence, best: dict[tuple[str, str], Tuned], seeds: Sequence[int] = (0,), pool=None,
             progress: bool = False) -> tuple[list[sweep.Case], sweep.Outcome]:
    """Sweep the defaults and the tuned configuration of each of ``best`` on every one of ``tasks``,
    whatever its split (rows already in the database are kept)."""
    cases: list[sweep.Case] = []
    for t in best.values():
        by = _cases(tasks, t.method, [t.mode], seeds, [{}, t.config])
        cases += by[0] + by[1]
    cases = list(dict.fromkeys(cases))
    return cases, _run(db, tasks, cases, pool, progress)


def held_out(db, tasks: Sequence, best: dict[tuple[str, str], Tuned], seeds: Sequence[int] = (0,), pool=None,
             progress: bool = False) -> tuple[list[sweep.Case], sweep.Outcome]:
    """Sweep the defaults and the tuned configuration of each of ``best`` on the test split of ``tasks``."""
    return evaluate(db, _split(tasks, "test"), best, seeds, pool, progress)


def tuned_configs(con) -> dict[tuple[str, str], dict[str, Any]]:
    """The ``tuned`` table of a results database: (method, mode) -> search point; empty when it has none
    (or a database of schema 3 or older, which has no such table)."""
    if not con.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'tuned'").fetchone():
        return {}
    return {(m, d): json.loads(c) for m, d, c in con.execute("SELECT method, mode, config FROM tuned")}
