"""The benchmark report: a results database aggregated in SQL, written as a static HTML page and Markdown.

Every number comes from one SQL query over the ``tasks`` and ``runs`` tables (quantiles from the
values a query selects, per method and mode); the page, ``report.md`` and the figures show the same
aggregates. Definitions (what a success, a gap, a step time is) are in ``docs/report.md``.
"""

from __future__ import annotations

import hashlib
import html
import math
import sqlite3
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mjredund import resultsdb
from mjredund.errors import MjRedundError
from mjredund.failures import FailureKind
from mjredund.table import markdown_table, markdown_text

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile: two-sided 95 %

# Why a run failed: its failure kind (the runs table's failure_kind, mjredund.failures), grouped.
ENTERED, NO_STEP, EPS_D, JUMP, RANGE, SIMULATION, ERROR, TIMEOUT, OTHER = (
    "entered the obstacle", "no feasible step / dead end", "ε_d missed", "the 10° rule", "joint range",
    "tracking in simulation", "error", "timeout", "other")
K = FailureKind
CAUSE_OF: dict[FailureKind, str] = {
    # A guarded distance ≤ 0 (GPM's and EJM's criteria are undefined there) is a guard already inside.
    K.CCP_CLEARANCE: ENTERED, K.LINK_CLEARANCE: ENTERED, K.LINK_CONTACT: ENTERED, K.TOOL: ENTERED,
    K.GUARD_INSIDE: ENTERED,
    K.NO_FEASIBLE_INDIVIDUAL: NO_STEP, K.DEAD_END: NO_STEP, K.NO_SOLUTION: NO_STEP, K.INCOMPLETE: NO_STEP,
    K.POSE: EPS_D, K.NOT_CONVERGED: EPS_D,
    K.JUMP: JUMP,
    K.RANGE: RANGE,
    # The references passed, the executed motion did not.
    K.SIM_CONTACT: SIMULATION, K.SIM_CLEARANCE: SIMULATION, K.SIM_TRACKING: SIMULATION,
    K.SIM_DIVERGED: SIMULATION,
    K.ERROR: ERROR, K.TIMEOUT: TIMEOUT,
}
del K
# Display order; a failure_kind the table does not hold (not this version's) is "other".
CAUSES = (ENTERED, NO_STEP, EPS_D, JUMP, RANGE, SIMULATION, ERROR, TIMEOUT, OTHER)

METHOD_ORDER = ("gpm-mxdc", "gpm-rpf", "ejm", "ga", "optimal")  # the paper's order, then the optimum
MODE_ORDER = ("ccp", "links")
SEEDS_TASKS_SHOWN = 12  # tasks in the over-seeds figure (those with the most seeds); the table has all


def cause_sql(kind: str = "failure_kind") -> str:
    """The SQL expression of a run's failure cause from its failure kind ``kind`` (NULL, as for status ok:
    NULL), by :data:`CAUSE_OF`."""
    whens = [f"WHEN {kind} IS NULL THEN NULL"]
    for cause in CAUSES:
        if kinds := [k for k, c in CAUSE_OF.items() if c == cause]:
            whens.append(f"WHEN {kind} IN ({', '.join(_sql_str(k.value) for k in kinds)}) THEN {_sql_str(cause)}")
    return f"CASE {' '.join(whens)} ELSE {_sql_str(OTHER)} END"


def _sql_str(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


def failure_cause(kind: str | None) -> str | None:
    """The failure cause of a run of failure kind ``kind`` (None: it succeeded), by the report's SQL."""
    con = sqlite3.connect(":memory:")
    try:
        return con.execute(f"SELECT {cause_sql('?1')}", (None if kind is None else str(kind),)).fetchone()[0]
    finally:
        con.close()


def wilson_interval(k: np.ndarray | int, n: np.ndarray | int, z: float = Z95) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval of a proportion k / n (Wilson 1927), elementwise; (nan, nan) where n = 0."""
    k, n = np.asarray(k, dtype=float), np.asarray(n, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k / n
        denom = 1 + z**2 / n
        centre = (p + z**2 / (2 * n)) / denom
        half = z / denom * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    return np.clip(centre - half, 0, 1), np.clip(centre + half, 0, 1)


# --------------------------------------------------------------------------------------------------
# Aggregation


@dataclass
class ReportData:
    """Everything the page shows, aggregated from one database."""

    source: str
    counts: dict[str, int]  # runs, tasks, methods
    versions: list[str]
    groups: list[tuple[str, str]]  # (method, mode), in display order
    summary: list[dict[str, Any]]
    gap: list[dict[str, Any]]
    gap_values: dict[tuple[str, str, bool], np.ndarray]  # (method, mode, optimum known) -> gaps
    seeds: list[dict[str, Any]]
    seed_totals: dict[tuple[str, str], dict[str, np.ndarray]]  # (method, mode) -> task -> totals [rad]
    step: list[dict[str, Any]]
    step_values: dict[tuple[str, str], np.ndarray]  # run step-time medians [s]
    tasks: list[dict[str, Any]]  # the success map's rows: name, suite, cells {(method, mode): (ok, n)}
    head_to_head: dict[str, dict[tuple[str, str], tuple[int, int, int]]]  # mode -> (a, b) -> (wins, ties, n)
    sweeps: list[dict[str, Any]]  # method, key, rows
    methods: list[str] = field(default_factory=list)
    modes: list[str] = field(default_factory=list)
    arms: dict[str, int] = field(default_factory=dict)  # spatial arm's model name -> its tasks with runs
    by_split: list[dict[str, Any]] = field(default_factory=list)  # per split, tuned method and mode (_by_split)
    # The spatial tasks with runs (_spatial_tasks): task_id, name, arm, model, feasible and methods per mode.
    spatial_tasks: list[dict[str, Any]] = field(default_factory=list)


def collect(con: sqlite3.Connection, source: str = "") -> ReportData:
    """Aggregate a results database (opened with :func:`mjredund.resultsdb.open_existing`); MjRedundError
    if its rows cannot be read (a damaged file, or a column such as params that is not JSON)."""
    try:
        return _collect(con, source)
    except sqlite3.DatabaseError as exc:
        raise MjRedundError(f"{source or 'the database'}: its runs cannot be read ({exc}); the database is "
                            "damaged or was not written by a sweep") from None


def _collect(con: sqlite3.Connection, source: str) -> ReportData:
    runs = con.execute("SELECT count(*) FROM runs").fetchone()[0]
    if runs == 0:
        raise MjRedundError(f"{source or 'the database'}: no runs to report")
    groups = _order_groups(con.execute("SELECT DISTINCT method, mode FROM runs").fetchall())
    methods = ordered(sorted({m for m, _ in groups}), METHOD_ORDER)
    modes = ordered(sorted({d for _, d in groups}), MODE_ORDER)
    counts = {"runs": runs, "tasks": con.execute("SELECT count(DISTINCT task_id) FROM runs").fetchone()[0],
              "methods": len(methods)}
    versions = [r[0] for r in con.execute("SELECT DISTINCT version FROM runs ORDER BY version")]
    gap, gap_values = _gap(con, groups)
    label = _task_label_sql(con)
    seeds, seed_totals = _seeds(con, groups, label)
    step, step_values = _step_time(con, groups)
    return ReportData(source, counts, versions, groups, _summary(con, groups), gap, gap_values, seeds,
                      seed_totals, step, step_values, _success_map(con, label), _head_to_head(con, modes),
                      _sweeps(con), methods, modes, _arms(con), _by_split(con), _spatial_tasks(con, modes))


def _task_label_sql(con: sqlite3.Connection) -> str:
    """The SQL expression of a task's label in the task columns (``tasks`` as ``t``): its name, with a
    spatial arm's model name beside it (the name alone where the two are the same)."""
    if not resultsdb.has_column(con, "tasks", "arm"):  # an older database: planar tasks only
        return "t.name"
    return ("CASE WHEN t.arm IS NULL THEN t.name WHEN t.arm = t.name THEN t.name || ' (spatial)' "
            "ELSE t.name || ' (' || t.arm || ', spatial)' END")


def _arms(con: sqlite3.Connection) -> dict[str, int]:
    """The spatial arms of the tasks with runs: model name -> tasks."""
    if not resultsdb.has_column(con, "tasks", "arm"):
        return {}
    return dict(con.execute("SELECT arm, count(*) FROM tasks WHERE arm IS NOT NULL AND task_id IN "
                            "(SELECT task_id FROM runs) GROUP BY arm ORDER BY arm"))


_SPATIAL_TASKS_SQL = """
SELECT t.task_id, t.name, t.arm, t.model, t.feasible_ccp, t.feasible_links, r.mode, count(DISTINCT r.method),
       count(DISTINCT CASE WHEN r.status = 'ok' THEN r.method END)
FROM tasks t JOIN runs r ON r.task_id = t.task_id WHERE t.arm IS NOT NULL GROUP BY t.task_id, r.mode
"""


def _spatial_tasks(con: sqlite3.Connection, modes: Sequence[str]) -> list[dict[str, Any]]:
    """The spatial tasks with runs, by name: their model text (for the thumbnails), the tasks table's
    feasibility per mode (None: unknown) and per mode the methods that ran and those of them with a success."""
    if not resultsdb.has_column(con, "tasks", "arm"):
        return []
    tasks: dict[str, dict[str, Any]] = {}
    for task_id, name, arm, model, f_ccp, f_links, mode, ran, ok in con.execute(_SPATIAL_TASKS_SQL):
        row = tasks.setdefault(task_id, {"task_id": task_id, "name": name, "arm": arm, "model": model,
                                         "feasible": {"ccp": f_ccp, "links": f_links}, "methods": {}})
        row["methods"][mode] = (ok, ran)
    return sorted(tasks.values(), key=lambda r: (r["name"], r["task_id"]))


def thumbnail_files(data: ReportData) -> dict[str, str]:
    """task_id -> the file of its thumbnail beside the page (``thumbs/NAME.png``; the task's id added to a
    name that another task's shares)."""
    slugs = [_slug(t["name"]) for t in data.spatial_tasks]
    return {t["task_id"]: f"thumbs/{slug}{'-' + t['task_id'][:12] if slugs.count(slug) > 1 else ''}.png"
            for t, slug in zip(data.spatial_tasks, slugs, strict=True)}


def ordered(items: Sequence[str], preferred: Sequence[str]) -> list[str]:
    """``items`` in the order of ``preferred``, the others after them alphabetically."""
    rank = {name: i for i, name in enumerate(preferred)}
    return sorted(items, key=lambda x: (rank.get(x, len(rank)), x))


def _order_groups(pairs: Sequence[tuple[str, str]]) -> list[tuple[str, str]]:
    """(method, mode) or (method, parameter) pairs, methods in METHOD_ORDER, then modes in MODE_ORDER."""
    methods = ordered(sorted({m for m, _ in pairs}), METHOD_ORDER)
    seconds = ordered(sorted({d for _, d in pairs}), MODE_ORDER)
    return sorted(pairs, key=lambda p: (methods.index(p[0]), seconds.index(p[1])))


def _summary(con: sqlite3.Connection, groups) -> list[dict[str, Any]]:
    cause_cols = ", ".join(f"count(CASE WHEN cause = {_sql_str(c)} THEN 1 END)" for c in CAUSES)
    rows = {(r[0], r[1]): r[2:] for r in con.execute(
        f"SELECT method, mode, count(*), SUM(status = 'ok'), {cause_cols} "
        f"FROM (SELECT method, mode, status, {cause_sql()} AS cause FROM runs) GROUP BY method, mode")}
    n = np.array([rows[g][0] for g in groups])
    ok = np.array([rows[g][1] for g in groups])
    lo, hi = wilson_interval(ok, n)
    return [{"method": g[0], "mode": g[1], "runs": int(n[i]), "ok": int(ok[i]), "rate": ok[i] / n[i],
             "lo": float(lo[i]), "hi": float(hi[i]),
             "causes": {c: int(v) for c, v in zip(CAUSES, rows[g][2:], strict=True)}}
            for i, g in enumerate(groups)]


# A run's gap: its total over the task's optimum in its mode where the tasks table knows it, else over
# the least total that any successful run reached on that task in that mode.
_BEST_SQL = """
CREATE TEMP TABLE IF NOT EXISTS report_best AS
SELECT task_id, mode, MIN(total_joint_displacement) AS best FROM runs WHERE status = 'ok' GROUP BY task_id, mode
"""
_GAP_SQL = """
SELECT CASE r.mode WHEN 'ccp' THEN t.optimum_ccp WHEN 'links' THEN t.optimum_links END IS NOT NULL,
       r.total_joint_displacement / NULLIF(CASE r.mode WHEN 'ccp' THEN coalesce(t.optimum_ccp, b.best)
                                                       WHEN 'links' THEN coalesce(t.optimum_links, b.best)
                                                       ELSE b.best END, 0)
FROM runs r JOIN tasks t ON t.task_id = r.task_id JOIN temp.report_best b ON b.task_id = r.task_id AND b.mode = r.mode
WHERE r.status = 'ok' AND r.method = ? AND r.mode = ?
"""


def _gap(con, groups):
    con.execute(_BEST_SQL)  # once, not once per method: a temporary table (the database stays read-only)
    con.execute("CREATE UNIQUE INDEX IF NOT EXISTS temp.report_best_key ON report_best (task_id, mode)")
    values: dict[tuple[str, str, bool], np.ndarray] = {}
    rows = []
    for method, mode in groups:
        got = np.array(con.execute(_GAP_SQL, (method, mode)).fetchall(), dtype=float).reshape(-1, 2)
        row: dict[str, Any] = {"method": method, "mode": mode}
        for known, tag in ((True, "known"), (False, "best")):
            v = got[(got[:, 0] == 1) == known, 1]
            v = np.sort(v[np.isfinite(v)])
            values[(method, mode, known)] = v
            row[tag] = {"n": len(v), "median": _quantile(v, 0.5), "p95": _quantile(v, 0.95),
                        "max": float(v[-1]) if len(v) else None}
        rows.append(row)
    con.execute("DROP TABLE temp.report_best")
    return rows, values


_BY_SPLIT_SQL = """
SELECT r.params, t.n_joints, r.status = 'ok',
       r.total_joint_displacement / NULLIF(CASE r.mode WHEN 'ccp' THEN t.optimum_ccp
                                                       WHEN 'links' THEN t.optimum_links END, 0),
       CASE r.mode WHEN 'ccp' THEN t.feasible_ccp WHEN 'links' THEN t.feasible_links END
FROM runs r JOIN tasks t ON t.task_id = r.task_id WHERE t.split = ? AND r.method = ? AND r.mode = ?
"""
SPLITS = {"test": "held-out", "train": "training"}  # tasks.split -> its name on the page, held-out first


def _by_split(con) -> list[dict[str, Any]]:
    """Per split with runs, then per method and mode of the database's ``tuned`` table (mjredund.tuning),
    over its runs on that split: the defaults' (params ``{}``) and the tuned configuration's (realised for
    each task's joints) runs, successes with the Wilson interval, and the median and p95 gap over the
    successful runs on tasks whose optimum is known."""
    from mjredund import tuning
    from mjredund.sweep import canonical_params

    tuned = tuning.tuned_configs(con)
    if not tuned or not resultsdb.has_column(con, "tasks", "split"):
        return []
    out = []
    for split in SPLITS:
        for method, mode in _order_groups(list(tuned)):
            config = tuned[method, mode]
            rows = con.execute(_BY_SPLIT_SQL, (split, method, mode)).fetchall()
            if not rows:
                continue
            row: dict[str, Any] = {"split": split, "method": method, "mode": mode,
                                   "config": tuning.describe(config)}
            tuned_params = {n: canonical_params(tuning.realise(method, config, n)) for n in {r[1] for r in rows}}
            for tag, wanted in (("defaults", dict.fromkeys(tuned_params, "{}")), ("tuned", tuned_params)):
                mine = [(ok, gap, f) for params, n, ok, gap, f in rows if params == wanted[n]]
                ok = sum(k for k, _, _ in mine)
                lo, hi = wilson_interval(ok, len(mine))
                gaps = np.sort([g for k, g, _ in mine if k and g is not None])
                feasible = [k for k, _, f in mine if f == 1]
                row[tag] = {"runs": len(mine), "ok": ok, "rate": ok / len(mine) if mine else None,
                            "lo": float(lo), "hi": float(hi), "median": _quantile(gaps, 0.5),
                            "p95": _quantile(gaps, 0.95), "feasible_runs": len(feasible),
                            "feasible_ok": sum(feasible)}
            out.append(row)
    return out


def _quantile(v: np.ndarray, q: float) -> float | None:
    """The q-quantile of v with linear interpolation (numpy's default); None for no values."""
    return float(np.quantile(v, q)) if len(v) else None


_SEEDS_SQL = """
WITH s AS (SELECT method FROM runs GROUP BY method HAVING count(seed) > 0),
     g AS (SELECT r.method, r.mode, r.task_id, r.params, count(*) AS n, SUM(r.status = 'ok') AS ok,
                  AVG(CASE WHEN r.status = 'ok' THEN r.total_joint_displacement END) AS mean,
                  MIN(CASE WHEN r.status = 'ok' THEN r.total_joint_displacement END) AS lo,
                  MAX(CASE WHEN r.status = 'ok' THEN r.total_joint_displacement END) AS hi
           FROM runs r JOIN s ON s.method = r.method GROUP BY r.method, r.mode, r.task_id, r.params)
SELECT g.method, g.mode, {label}, g.params, g.n, g.ok, g.mean, g.lo, g.hi,
       (SELECT SUM((r.total_joint_displacement - g.mean) * (r.total_joint_displacement - g.mean))
        FROM runs r WHERE r.method = g.method AND r.mode = g.mode AND r.task_id = g.task_id
        AND r.params = g.params AND r.status = 'ok') AS ss
FROM g JOIN tasks t ON t.task_id = g.task_id
"""


def _seeds(con, groups, label: str):
    """Per stochastic method (one whose runs carry seeds), mode, task (by ``label``, :func:`_task_label_sql`)
    and parameter set: totals over seeds."""
    rows = []
    for method, mode, task, params, n, ok, mean, lo, hi, ss in con.execute(_SEEDS_SQL.format(label=label)):
        sd = math.sqrt(ss / (ok - 1)) if ok and ok > 1 else None
        rows.append({"method": method, "mode": mode, "task": task, "params": params, "runs": n, "ok": ok,
                     "mean": mean, "sd": sd, "min": lo, "max": hi})
    rank = {g: i for i, g in enumerate(groups)}
    rows.sort(key=lambda r: (rank[(r["method"], r["mode"])], r["task"], r["params"]))
    totals: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    for g in dict.fromkeys((r["method"], r["mode"]) for r in rows):
        got = con.execute(f"SELECT {label} AS label, r.total_joint_displacement FROM runs r JOIN tasks t USING "
                          "(task_id) WHERE r.method = ? AND r.mode = ? AND r.status = 'ok' ORDER BY label",
                          g).fetchall()
        names = np.array([x[0] for x in got], dtype=object)
        vals = np.array([x[1] for x in got], dtype=float)
        cut = np.flatnonzero(names[1:] != names[:-1]) + 1
        totals[g] = {str(part[0]): v for part, v in zip(np.split(names, cut), np.split(vals, cut), strict=True)
                     if len(part)}
    return rows, totals


def _step_time(con, groups):
    """Median over runs of each run's median step time, and the 95th percentile of the runs' p95 [s]."""
    rows, values = [], {}
    for g in groups:
        got = np.array(con.execute("SELECT step_time_median, step_time_p95 FROM runs WHERE method = ? AND "
                                   "mode = ? AND step_time_median IS NOT NULL", g).fetchall(), dtype=float)
        got = got.reshape(-1, 2)
        values[g] = got[:, 0]
        p95 = got[np.isfinite(got[:, 1]), 1]
        rows.append({"method": g[0], "mode": g[1], "runs": len(got), "median": _quantile(got[:, 0], 0.5),
                     "p95": _quantile(p95, 0.95)})
    return rows, values


def _success_map(con, label: str) -> list[dict[str, Any]]:
    """One row per task (named by ``label``, :func:`_task_label_sql`), hardest first (least share of
    successful runs over all methods), then by name."""
    tasks: dict[str, dict[str, Any]] = {}
    for task_id, name, suite, method, mode, ok, n in con.execute(
            f"SELECT t.task_id, {label}, t.suite, r.method, r.mode, SUM(r.status = 'ok'), count(*) "
            "FROM runs r JOIN tasks t ON t.task_id = r.task_id GROUP BY t.task_id, r.method, r.mode"):
        row = tasks.setdefault(task_id, {"name": name, "suite": suite, "cells": {}, "ok": 0, "runs": 0})
        row["cells"][(method, mode)] = (ok, n)
        row["ok"] += ok
        row["runs"] += n
    return sorted(tasks.values(), key=lambda r: (r["ok"] / r["runs"], r["name"]))


# A method's total on a task is the mean over its successful runs there (its seeds and parameter sets);
# two totals within 1e-9 relative are a tie.
_H2H_SQL = """
WITH per AS (SELECT task_id, mode, method, AVG(total_joint_displacement) AS total FROM runs
             WHERE status = 'ok' GROUP BY task_id, mode, method)
SELECT a.mode, a.method, b.method, count(*),
       SUM(a.total < b.total - 1e-9 * max(abs(a.total), abs(b.total))),
       SUM(abs(a.total - b.total) <= 1e-9 * max(abs(a.total), abs(b.total)))
FROM per a JOIN per b ON a.task_id = b.task_id AND a.mode = b.mode AND a.method != b.method
GROUP BY a.mode, a.method, b.method
"""


def _head_to_head(con, modes):
    out: dict[str, dict[tuple[str, str], tuple[int, int, int]]] = {m: {} for m in modes}
    for mode, a, b, n, wins, ties in con.execute(_H2H_SQL):
        out[mode][(a, b)] = (int(wins), int(ties), int(n))
    return out


_SWEPT_SQL = """
SELECT r.method, j.key FROM runs r, json_each(r.params) j
GROUP BY r.method, j.key HAVING count(DISTINCT j.value) > 1 ORDER BY r.method, j.key
"""
_SWEEP_SQL = """
SELECT r.mode, j.value, j.type, count(*), SUM(r.status = 'ok'),
       AVG(CASE WHEN r.status = 'ok' THEN r.total_joint_displacement END)
FROM runs r, json_each(r.params) j WHERE r.method = ? AND j.key = ?
GROUP BY r.mode, j.value, j.type ORDER BY r.mode, j.value
"""


def _sweeps(con) -> list[dict[str, Any]]:
    """Each parameter that takes more than one value for a method: success and mean total per value."""
    out = []
    for method, key in _order_groups(con.execute(_SWEPT_SQL).fetchall()):
        rows = [{"mode": mode, "value": value if kind in ("integer", "real") else _json_text(value, kind),
                 "numeric": kind in ("integer", "real"), "runs": n, "ok": ok, "rate": ok / n, "mean": mean}
                for mode, value, kind, n, ok, mean in con.execute(_SWEEP_SQL, (method, key))]
        modes = ordered(sorted({r["mode"] for r in rows}), MODE_ORDER)
        rows.sort(key=lambda r: (modes.index(r["mode"]), not r["numeric"],
                                 r["value"] if r["numeric"] else 0, str(r["value"])))
        out.append({"method": method, "key": key, "rows": rows})
    return out


def _json_text(value: Any, kind: str) -> str:
    """A non-numeric parameter value as its JSON reads (json_each gives true as 1, arrays as JSON text)."""
    return {"true": "true", "false": "false", "null": "null"}.get(kind, str(value))


# --------------------------------------------------------------------------------------------------
# Tables: (caption, id, headers, rows of text cells) — the page and report.md show the same ones


def _f(x: float | None, spec: str) -> str:
    return "–" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def _pct(x: float | None) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{100 * x:.1f}"


@dataclass
class Table:
    id: str
    headers: list[str]
    rows: list[list[str]]


def summary_table(data: ReportData) -> Table:
    causes = [c for c in CAUSES if c != OTHER or any(r["causes"][OTHER] for r in data.summary)]
    rows = [[r["method"], r["mode"], str(r["runs"]), str(r["ok"]), _pct(r["rate"]),
             f"{_pct(r['lo'])} – {_pct(r['hi'])}", *(str(r["causes"][c]) for c in causes)] for r in data.summary]
    return Table("summary", ["method", "mode", "runs", "succeeded", "success rate [%]", "95 % Wilson interval [%]",
                             *causes], rows)


def gap_table(data: ReportData) -> Table:
    rows = [[r["method"], r["mode"], str(r["known"]["n"]), _f(r["known"]["median"], ".3f"),
             _f(r["known"]["max"], ".3f"), str(r["best"]["n"]), _f(r["best"]["median"], ".3f"),
             _f(r["best"]["max"], ".3f")] for r in data.gap]
    return Table("gap", ["method", "mode", "runs (optimum known)", "median gap", "max gap",
                         "runs (optimum unknown)", "median gap to best", "max gap to best"], rows)


def by_split_table(data: ReportData) -> Table:
    def cells(f: dict[str, Any]) -> list[str]:
        return [str(f["runs"]), _pct(f["rate"]), f"{_pct(f['lo'])} – {_pct(f['hi'])}", _f(f["median"], ".3f"),
                _f(f["p95"], ".3f"), f"{f['feasible_ok']}/{f['feasible_runs']}"]

    rows = [[SPLITS[r["split"]], r["method"], r["mode"], *cells(r["defaults"]), *cells(r["tuned"]), r["config"]]
            for r in data.by_split]
    figures = ["runs", "success rate [%]", "95 % Wilson interval [%]", "median gap", "p95 gap",
               "succeeded / runs on feasible tasks"]
    return Table("splits", ["split", "method", "mode", *(f"{h} (defaults)" for h in figures),
                            *(f"{h} (tuned)" for h in figures), "tuned configuration"], rows)


def seeds_table(data: ReportData) -> Table:
    many = len({r["params"] for r in data.seeds}) > 1
    rows = [[r["method"], r["mode"], r["task"], *([r["params"]] if many else []), str(r["runs"]), str(r["ok"]),
             _f(r["mean"], ".3f"), _f(r["sd"], ".3f"), _f(r["min"], ".3f"), _f(r["max"], ".3f")]
            for r in data.seeds]
    return Table("seeds", ["method", "mode", "task", *(["params"] if many else []), "seeds", "succeeded",
                           "mean Σ|Δθ| [rad]", "sd [rad]", "min [rad]", "max [rad]"], rows)


def step_table(data: ReportData) -> Table:
    rows = [[r["method"], r["mode"], str(r["runs"]), _f(_ms(r["median"]), ".4g"), _f(_ms(r["p95"]), ".4g")]
            for r in data.step]
    return Table("steptime", ["method", "mode", "runs", "median step [ms]", "p95 step [ms]"], rows)


def _ms(x: float | None) -> float | None:
    return None if x is None else x * 1e3


def success_map_table(data: ReportData) -> Table:
    rows = [[t["name"], t["suite"] or "–",
             *(f"{t['cells'][g][0]}/{t['cells'][g][1]}" if g in t["cells"] else "–" for g in data.groups),
             f"{t['ok']}/{t['runs']}"] for t in data.tasks]
    return Table("successmap", ["task", "suite", *(f"{m} {d}" for m, d in data.groups), "all"], rows)


def spatial_tasks_table(data: ReportData, drawn: dict[str, str]) -> Table:
    """One row per spatial task: its arm, per mode whether it is feasible and how many of the methods run
    succeeded, and its thumbnail's file (``drawn``: task_id -> file) or –."""
    yes_no = {1: "yes", 0: "no", None: "unknown"}
    rows = []
    for t in data.spatial_tasks:
        per_mode = []
        for mode in data.modes:
            ok_ran = t["methods"].get(mode)
            per_mode += [yes_no[t["feasible"].get(mode)], f"{ok_ran[0]}/{ok_ran[1]}" if ok_ran else "–"]
        rows.append([t["name"], t["arm"], *per_mode, drawn.get(t["task_id"], "–")])
    heads = [h for mode in data.modes for h in (f"feasible ({mode})", f"methods succeeded ({mode})")]
    return Table("spatialtasks", ["task", "arm", *heads, "thumbnail"], rows)


def head_to_head_table(data: ReportData, mode: str) -> Table:
    ms = data.methods
    rows = []
    for a in ms:
        cells = []
        for b in ms:
            w, _, n = data.head_to_head[mode].get((a, b), (0, 0, 0))
            cells.append("–" if a == b or n == 0 else f"{w}/{n}")
        rows.append([a, *cells])
    return Table(f"h2h-{mode}", ["smaller total than →", *ms], rows)


def sweep_table(sweep: dict[str, Any]) -> Table:
    rows = [[r["mode"], _value_text(r["value"]), str(r["runs"]), _pct(r["rate"]), _f(r["mean"], ".3f")]
            for r in sweep["rows"]]
    return Table(f"sweep-{_slug(sweep['method'])}-{_slug(sweep['key'])}",
                 ["mode", sweep["key"], "runs", "success rate [%]", "mean Σ|Δθ| [rad]"], rows)


def _value_text(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


_SLUG_MAX = 60  # characters of a slug: two of them name a sweep's figure file, within the 255 bytes of a name


def _slug(text: str) -> str:
    """``text`` as an HTML id and a part of a file name: ASCII letters and digits, ``_`` for the rest; a long
    one cut, with a hash of the whole to keep it apart from others cut the same way."""
    slug = "".join(c if c.isascii() and c.isalnum() else "_" for c in text)
    if len(slug) > _SLUG_MAX:
        slug = slug[: _SLUG_MAX - 9] + "_" + hashlib.sha256(text.encode(errors="replace")).hexdigest()[:8]
    return slug


def causes_table() -> Table:
    """One row per cause: the failure kinds it holds, each with what it means."""
    rows = [[c, "; ".join(f"{k.value}: {k.meaning}" for k, cc in CAUSE_OF.items() if cc == c)] for c in CAUSES
            if c != OTHER]
    rows.append([OTHER, "a failure kind none of the above names (written by another mjredund version)"])
    return Table("causes", ["cause", "failure kinds (failure_kind: what it means)"], rows)


# --------------------------------------------------------------------------------------------------
# Writing


@dataclass
class Section:
    title: str
    text: str
    tables: list[tuple[str, Table]]  # (caption, table)
    figures: list[tuple[str, str]]  # (file name, alt text)
    gallery: list[tuple[str, str]] = field(default_factory=list)  # (file name, caption): small images in a row


def sections(data: ReportData, thumbnails: tuple[dict[str, str], str | None] = ({}, None)) -> list[Section]:
    """The page's sections in order, each with its prose, tables and figure files; ``thumbnails`` are
    the spatial tasks' drawn thumbnails (task_id -> file) and why none were drawn (None: they were, or
    none was asked for)."""
    out = [Section("Success", "Runs per method and clearance mode, the share that met every requirement "
                   "with its 95 % Wilson interval, and the failures grouped by cause (the table at the end "
                   "says which failure kinds each cause holds).",
                   [("", summary_table(data))], [("outcome.png", "stacked bars of outcomes per method")])]
    if data.by_split:
        out.append(Section("Defaults and tuned, by split", "Each method at its defaults and at the "
                           "configuration tuned on the training split of the tasks (mjredund.tuning: best "
                           "success rate, then median gap), on the held-out split it never saw and on the "
                           "training split: runs, success rate with its 95 % Wilson interval, and the gap "
                           "Σ|Δθ| ÷ optimum of the successful runs on tasks whose optimum is known.",
                           [("", by_split_table(data))], []))
    gap_text = ("A successful run's total joint displacement Σ|Δθ| divided by the task's optimum in that mode "
                "where it is known, otherwise by the least total any method reached on that task.")
    out.append(Section("Optimality gap", gap_text if has_gaps(data) else "No successful run in this database.",
                       [("", gap_table(data))],
                       [("gap.png", "box plots of the optimality gap per method")] if has_gaps(data) else []))
    if data.seeds:
        out.append(Section("Over seeds", "For the stochastic methods (their runs carry seeds): the total joint "
                           "displacement of the successful runs per task, across seeds. The figure shows the "
                           f"{SEEDS_TASKS_SHOWN} tasks with the most seeds at most.", [("", seeds_table(data))],
                           [("seeds.png", "box plots of totals over seeds per task")]))
    else:
        out.append(Section("Over seeds", "No stochastic method (no run with a seed) in this database.", [], []))
    out.append(Section("Step time", "Per run the database holds the median and the 95th percentile of its "
                       "step times; the table gives the median over runs of the run medians and the 95th "
                       "percentile over runs of the run p95s.", [("", step_table(data))],
                       [("steptime.png", "box plots of step times, log scale")]))
    fail_all = [t["name"] for t in data.tasks if t["ok"] == 0]
    text = ("Successful runs over runs, per task and method × mode; the tasks on which every run failed: "
            + (", ".join(fail_all) if fail_all else "none") + ".")
    out.append(Section("Task × method success", text, [("", success_map_table(data))],
                       [("successmap.png", "heat map of success per task and method")]))
    if data.spatial_tasks:
        drawn, why_not = thumbnails
        text = ("Each spatial task at its arm's home pose, on the camera of its videos, its contour in green; "
                "whether some joint path meets the mode's whole requirement (the tasks table's feasibility) "
                "and how many of the methods run on it succeeded, per mode.")
        if why_not:
            text += f" No thumbnails: {why_not}."
        elif missing := len(data.spatial_tasks) - len(drawn):
            text += f" {missing} task{'s' if missing != 1 else ''} could not be drawn (the table says –)."
        names = {t["task_id"]: f"{t['name']} ({t['arm']})" for t in data.spatial_tasks}
        out.append(Section("Spatial tasks", text, [("", spatial_tasks_table(data, drawn))], [],
                           [(drawn[i], names[i]) for i in names if i in drawn]))
    h2h = [(f"{mode} mode: the row's total is smaller than the column's on w of n tasks both solved",
            head_to_head_table(data, mode)) for mode in data.modes]
    out.append(Section("Head to head", "A method's total on a task is the mean Σ|Δθ| over its successful runs "
                       "there; totals within 1e-9 relative are ties (in n, in neither w).", h2h,
                       [("h2h.png", "head-to-head matrices")]))
    if data.sweeps:
        out.append(Section("Swept parameters", "Each parameter that takes more than one value for a method: "
                           "success rate and mean total of the successful runs against its value (over all "
                           "tasks of the database).",
                           [(f"{s['method']}: {s['key']}", sweep_table(s)) for s in data.sweeps],
                           [(sweep_png(s), f"{s['method']} against {s['key']}") for s in data.sweeps]))
    else:
        out.append(Section("Swept parameters", "No parameter takes more than one value for any method.", [], []))
    out.append(Section("How failures are classified", "By the run's failure kind (the column failure_kind): "
                       "the first requirement it broke, or its status error or timeout.",
                       [("", causes_table())], []))
    return out


_CSS = """
body { font: 15px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; color: #222; margin: 0 auto;
       max-width: 1150px; padding: 1.5em; }
h1 { font-size: 1.6em; margin-bottom: 0.2em; } h2 { margin-top: 1.8em; border-bottom: 1px solid #ddd; }
p.meta { color: #666; margin-top: 0; }
table { border-collapse: collapse; margin: 0.6em 0 1em; font-size: 13px; }
th, td { padding: 3px 8px; border-bottom: 1px solid #e4e4e4; text-align: right; white-space: nowrap; }
th { background: #f3f3f3; white-space: normal; vertical-align: bottom; max-width: 9em; }
.text { text-align: left; }
div.wide { overflow-x: auto; max-width: 100%; }
tr:nth-child(even) td { background: #fafafa; }
img { max-width: 100%; height: auto; display: block; margin: 0.8em 0; }
figure { margin: 0; } .caption { font-weight: 600; margin-top: 1em; }
details summary { cursor: pointer; color: #245; }
div.gallery { display: flex; flex-wrap: wrap; gap: 0.6em; }
div.gallery img { margin: 0.3em 0 0; } div.gallery figcaption { font-size: 12px; color: #444; max-width: 200px; }
.swatch { display: inline-block; width: 0.8em; height: 0.8em; border-radius: 2px; margin-right: 0.3em; }
"""
_FOLD = 30  # tables longer than this many rows are folded away (<details>)


def _html_table(table: Table, colours: dict[str, str]) -> str:
    # A column of numbers is right-aligned, header included; any other column reads from the left.
    text_col = [not all(_numberish(r[j]) for r in table.rows) for j in range(len(table.headers))]
    cls = [' class="text"' if t else "" for t in text_col]
    head = "".join(f"<th{c}>{html.escape(h)}</th>" for h, c in zip(table.headers, cls, strict=True))
    body = []
    for row in table.rows:
        cells = []
        for j, c in enumerate(row):
            text = html.escape(c)
            if j == 0 and c in colours:
                text = f'<span class="swatch" style="background:{colours[c]}"></span>{text}'
            cells.append(f"<td{cls[j]}>{text}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    out = (f'<div class="wide"><table id="{table.id}"><thead><tr>{head}</tr></thead>'
           f'<tbody>{"".join(body)}</tbody></table></div>')
    if len(table.rows) > _FOLD:
        out = f"<details><summary>{len(table.rows)} rows</summary>{out}</details>"
    return out


def _numberish(text: str) -> bool:
    return text == "–" or (bool(text) and (text[0].isdigit() or (text[0] in "-." and text[1:2].isdigit())))


def render_html(data: ReportData, secs: list[Section]) -> str:
    from mjredund.report_figures import method_colours

    colours = method_colours(data.methods)
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             '<meta name="viewport" content="width=device-width, initial-scale=1">',
             '<link rel="icon" href="data:,">',  # no favicon request: a static page asks for nothing
             f"<title>Benchmark report — {html.escape(data.source)}</title>", f"<style>{_CSS}</style></head><body>",
             f"<h1>Benchmark report</h1><p class=\"meta\">{html.escape(_meta(data))}</p>"]
    parts.append("<nav>" + " · ".join(f'<a href="#{_slug(s.title)}">{html.escape(s.title)}</a>' for s in secs)
                 + "</nav>")
    for s in secs:
        parts.append(f'<h2 id="{_slug(s.title)}">{html.escape(s.title)}</h2><p>{html.escape(s.text)}</p>')
        for name, alt in s.figures:
            parts.append(f'<figure><img src="{html.escape(name)}" alt="{html.escape(alt)}"></figure>')
        if s.gallery:
            parts.append('<div class="gallery">' + "".join(
                f'<figure><img src="{html.escape(name)}" alt="{html.escape(caption)}"><figcaption>'
                f'{html.escape(caption)}</figcaption></figure>' for name, caption in s.gallery) + "</div>")
        for caption, table in s.tables:
            if caption:
                parts.append(f'<p class="caption">{html.escape(caption)}</p>')
            parts.append(_html_table(table, colours))
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def _meta(data: ReportData) -> str:
    c = data.counts
    return (f"{data.source}: {c['runs']} runs of {c['methods']} methods on {c['tasks']} tasks, "
            f"modes {', '.join(data.modes)}; mjredund {', '.join(data.versions)}" + _arms_text(data))


def _arms_text(data: ReportData) -> str:
    """What the page says of the spatial arms' tasks, if it has any: every table and figure holds them
    beside the planar ones, labelled with their arm (none of the figures is the planar arm's own)."""
    if not data.arms:
        return ""
    arms = ", ".join(f"{a} ({n} task{'s' if n != 1 else ''})" for a, n in data.arms.items())
    return (f". Spatial arms: {arms}; their tasks fix the tool's position and rotation (six rows) where a "
            "planar one fixes (x, y, φ), and every table and figure holds them beside the planar tasks, "
            "each labelled with its arm")


def render_markdown(data: ReportData, secs: list[Section]) -> str:
    # Names of tasks, suites, methods and swept values reach the prose, captions and alt texts too.
    parts = ["# Benchmark report", "", markdown_text(_meta(data)), ""]
    for s in secs:
        parts += [f"## {s.title}", "", markdown_text(s.text), ""]
        for name, alt in [*s.figures, *s.gallery]:
            parts += [f"![{markdown_text(alt).replace(']', '')}]({name})", ""]
        for caption, table in s.tables:
            if caption:
                parts += [f"**{markdown_text(caption)}**", ""]
            parts += [f"<!-- table {table.id} -->", markdown_table(table.headers, table.rows), ""]
    return "\n".join(parts)


def write_report(data: ReportData, out: str | Path, progress: Callable[[str], None] = lambda _: None) -> Path:
    """Write ``out/index.html``, ``out/report.md`` and the figures beside them; returns the page's path."""
    from mjredund.files import write_atomically

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    from mjredund.report_figures import write_figures, write_thumbnails

    secs = sections(data, write_thumbnails(data, out, progress))
    write_figures(data, out, progress)
    page = out / "index.html"
    write_atomically(out / "report.md", lambda tmp: tmp.write_text(render_markdown(data, secs), encoding="utf-8"))
    write_atomically(page, lambda tmp: tmp.write_text(render_html(data, secs), encoding="utf-8"))
    return page


def has_gaps(data: ReportData) -> bool:
    """Whether any run succeeded, so that there is a gap to draw."""
    return any(len(v) for v in data.gap_values.values())


def sweep_png(sweep: dict[str, Any]) -> str:
    """The file name of a sweep's figure."""
    return f"sweep-{_slug(sweep['method'])}-{_slug(sweep['key'])}.png"
