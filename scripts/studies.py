"""The README's studies, each run through the sweep engine into its own results database and read back
with SQL and the report's aggregates (mjredund.report), then written into README.md between its markers.

    python scripts/studies.py {ga-seeds,sensitivity,standard,spatial,all} [--workers N | --scheduler ADDRESS]
                              [--results DIR] [--fresh]

ga-seeds     the GA over seeds 0 … N−1 on the paper's task in both clearance modes: mean, standard
             deviation, min and max of the total joint displacement of the successful runs and the
             success rate with its 95 % Wilson interval, against the paper's single 13.49 rad and the
             global optimum (results/ga-seeds.sqlite).
sensitivity  one parameter at a time on the paper's task: ψ_max under the paper's ramp ψ_max·k/n_g and
             a constant ψ for GPM-MXDC, η and ρ0 for GPM-RPF, population and generations for the GA (over
             seeds), the posture cost for mink; the best value of each against the optimum and mink
             (results/paper-sensitivity.sqlite; its figure: docs/sensitivity.png). With --model a
             spatial arm (models/panda.xml), the same on its task for the parameters whose planar values
             had to be carried into 3-D: ψ_max, η, ρ0 and the GA's box Δθ (results/NAME-sensitivity.sqlite,
             docs/sensitivity-NAME.png, the README block study-sensitivity-NAME).
standard     suites/standard.toml, every method in both modes, GA seeds 0-2; its report is written to
             results/standard-report/, its screenshot to docs/report-standard.png and its gap figure to
             docs/standard-gap.png (results/standard.sqlite).
spatial      suites/spatial.toml (the seven-joint arms): every method tuned on the first TUNING_TASKS tasks
             of the training split (mjredund.tuning), then at its defaults and tuned on every task of both
             splits, GA seeds 0-2: on the held-out split, success with Wilson intervals, the gap to the
             certified optimum, failures by kind, step times against mink's and pink's, beside the
             standard suite's 4-joint results when results/standard.sqlite exists; the training split's
             success beside it (results/spatial.sqlite, its report in results/spatial-report/, its
             figure docs/spatial-success.png and the report's screenshot docs/report-spatial.png). It says
             how many cases and about how long before it starts; --scheduler runs it on a Dask cluster.

Every figure is the result record's (MuJoCo recomputes it from the references; no solver grades itself).
A database that holds runs of another plan is refused (--fresh starts it anew); the same command resumes
an interrupted study. Exit status: 0 when the study ran, whatever the methods' verdicts; 2 for bad input;
130 when interrupted.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import mjredund

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import numpy as np  # noqa: E402

from mjredund import report, resultsdb, suites, sweep  # noqa: E402
from mjredund.cli_support import OneLineParser, check_output_dir, check_output_file, run_main  # noqa: E402
from mjredund.cli_support import progress as say  # noqa: E402
from mjredund.errors import MjRedundError, ParameterError  # noqa: E402
from mjredund.model import DEFAULT_MODEL  # noqa: E402
from mjredund.paper import PAPER_TOTALS  # noqa: E402
from mjredund.solvers import METHODS, get_method  # noqa: E402
from mjredund.table import markdown_table, text_table, write_readme_block  # noqa: E402
from mjredund.task import CLEARANCE_MODES  # noqa: E402

PROG = "studies.py"
ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = ROOT / "docs"
STANDARD_SUITE = ROOT / "suites" / "standard.toml"
STUDIES = ("ga-seeds", "sensitivity", "standard", "spatial")
SPATIAL_SUITE = ROOT / "suites" / "spatial.toml"
# The spatial study tunes on the first this many tasks of the training split: each is swept over every
# method's whole search space (up to 17 configurations), the cost that bounds the study.
TUNING_TASKS = 20
# Wall time of one case on one worker [s] on these machines (the median of each method's cases in a
# sweep of 8 tasks of suites/spatial.toml, two workers, kernels loaded), and the one-off start [s] of
# each worker (numba loads, or on a fresh clone compiles, the kernels of every method), to say how long
# the spatial study will take before it starts.
CASE_SECONDS = {"ga": 0.15, "pink": 0.3, "optimal": 1.0}
CASE_SECONDS_OTHER = 0.12
WORKER_START_SECONDS = 150.0

# The sensitivity grid: one parameter at a time, the others at their defaults (the paper's values).
SENSITIVITY = {
    "gpm-mxdc": {"psi_max": (0.0, 0.03, 0.05, 0.1, 0.2, 0.4, 0.8)},  # under both schedules (MXDC_SCHEDULES)
    "gpm-rpf": {"eta": (0.03, 0.05, 0.1, 0.3, 1.0, 3.0, 10.0),
                "rho0": (0.01, 0.015, 0.0175, 0.02, 0.03, 0.04, 0.06)},
    "ga": {"population": (10, 20, 50, 100, 200), "max_generations": (5, 10, 20, 50, 100, 200)},
    "mink": {"posture_cost": (0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)},
}
# On a spatial arm: the paper's parameters that had to be carried into 3-D, and mink's posture cost. The
# GA's box is one half-width for every joint, in degrees (spatial_grid makes the tuples).
SPATIAL_SENSITIVITY = {
    "gpm-mxdc": {"psi_max": (0.0, 0.05, 0.1, 0.2, 0.4, 0.8, 1.6)},
    "gpm-rpf": {"eta": (0.03, 0.1, 0.3, 1.0, 3.0, 10.0), "rho0": (0.01, 0.02, 0.03, 0.05, 0.08, 0.12)},
    "ga": {"delta_theta": (6.0, 7.0, 8.0, 9.0, 10.0)},
    "mink": {"posture_cost": (0.0, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)},
}
MXDC_SCHEDULES = ("ramp", "constant")
SENSITIVITY_GA_SEEDS = 10
CASE_TIMEOUT = 300.0  # [s] standard: a case running longer is recorded as timeout, not waited for
SCREENSHOT = (1250, 1600)  # [px] the top of the report page
SCREENSHOT_MAX_BYTES = 500_000
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync"]

Progress = Callable[[str], None]


# ------------------------------------------------------------------------------------ running a study

def run_study(db: Path, tasks: Sequence, methods: Sequence[str], seeds: Sequence[int],
              grids: dict[str, list[dict[str, Any]]], workers: int, *, fresh: bool = False,
              case_timeout: float | None = None, progress: bool = True) -> tuple[list[sweep.Case], sweep.Outcome]:
    """Sweep the cases of one study into ``db`` (workers = 0: in this process); a database holding runs
    that are not of this plan is refused unless ``fresh``, which starts it anew."""
    cases = sweep.plan_cases(tasks, methods, CLEARANCE_MODES, seeds, grids)
    if fresh:
        for suffix in ("", "-wal", "-shm"):
            Path(f"{db}{suffix}").unlink(missing_ok=True)
    elif db.exists():
        con = resultsdb.open_existing(db)
        try:
            keys = {c.run_key for c in cases}
            other = sum(1 for (k,) in con.execute("SELECT run_key FROM runs") if k not in keys)
        finally:
            con.close()
        if other:
            raise MjRedundError(f"{db} holds {other} runs of another plan (other cases or another version); "
                                "give --fresh to start it anew")
    pool = sweep.InlinePool() if workers == 0 else sweep.LocalPool(workers, case_timeout=case_timeout)
    try:
        out = sweep.run_sweep(db, tasks, cases, pool, progress=progress)
    finally:
        pool.close()
    return cases, out


def collect(db: Path) -> report.ReportData:
    """The report's aggregates of a study's database."""
    con = resultsdb.open_existing(db)
    try:
        return report.collect(con, source=db.name)
    finally:
        con.close()


def _query(db: Path, sql: str, args: Sequence = ()) -> list[tuple]:
    con = resultsdb.open_existing(db)
    try:
        return con.execute(sql, args).fetchall()
    finally:
        con.close()


def _optimum(db: Path) -> dict[str, float | None]:
    """The one task's optimum per mode, from the tasks table [rad]."""
    (ccp, links), = _query(db, "SELECT optimum_ccp, optimum_links FROM tasks")
    return {"ccp": ccp, "links": links}


def _rate(summary: dict[str, Any]) -> str:
    """A report summary row's success rate and its 95 % Wilson interval, in percent."""
    return f"{100 * summary['rate']:.0f} ({100 * summary['lo']:.0f}–{100 * summary['hi']:.0f})"


def _f(x: float | None, spec: str = ".3f") -> str:
    return "–" if x is None or not math.isfinite(x) else format(x, spec)


# -------------------------------------------------------------------------------------------- ga-seeds

def ga_seeds(db: Path, tasks: Sequence, seeds: int, workers: int, fresh: bool) -> tuple[list[str], list[list]]:
    """The ga-seeds study: (headers, one row per clearance mode)."""
    run_study(db, tasks, ["ga", "optimal"], range(seeds), {}, workers, fresh=fresh)
    data = collect(db)
    optimum = _optimum(db)
    by_mode = {r["mode"]: r for r in data.seeds if r["method"] == "ga"}
    rate = {r["mode"]: r for r in data.summary if r["method"] == "ga"}
    paper = PAPER_TOTALS["ga"]
    below = dict(_query(db, "SELECT mode, SUM(status = 'ok' AND total_joint_displacement < ?) FROM runs "
                            "WHERE method = 'ga' GROUP BY mode", (paper,)))
    headers = ["mode", "seeds", "succeeded", "success rate [%] (95 % Wilson)", "mean Σ|Δθ| [rad]", "sd [rad]",
               "min [rad]", "max [rad]", f"runs < {paper} rad", "paper [rad]", "optimum [rad]", "mean ÷ optimum"]
    rows = []
    for mode in CLEARANCE_MODES:
        s, r, opt = by_mode[mode], rate[mode], optimum[mode]
        rows.append([mode, s["runs"], s["ok"], _rate(r),
                     _f(s["mean"]), _f(s["sd"], ".2g"), _f(s["min"]), _f(s["max"]), str(below[mode]),
                     f"{paper:.2f}" if mode == "ccp" else "–", _f(opt),
                     _f(s["mean"] / opt if opt and s["mean"] is not None else None)])
    return headers, rows


def ga_seeds_block(headers, rows, seeds: int) -> str:
    cmd = "python scripts/studies.py ga-seeds" + (f" --seeds {seeds}" if seeds != 100 else "")
    return ("### 1. The GA over seeds\n\n"
            f"The GA over {seeds} seeds (0 … {seeds - 1}) on the paper's task, written by `{cmd}` "
            "(database `results/ga-seeds.sqlite`): the total joint displacement Σ|Δθ| of the successful runs "
            f"against the single run of {PAPER_TOTALS['ga']} rad that the paper reports (CCP mode) and the "
            "global optimum (`--method optimal`).\n\n" + markdown_table(headers, rows))


# ----------------------------------------------------------------------------------------- sensitivity

def sensitivity_grids(grid: dict[str, dict[str, Sequence]] = SENSITIVITY,
                      schedules: Sequence[str] = MXDC_SCHEDULES) -> dict[str, list[dict[str, Any]]]:
    """Per method the override sets: each parameter over its values, the others at their defaults;
    GPM-MXDC's ψ_max under every ψ schedule."""
    out: dict[str, list[dict[str, Any]]] = {"optimal": [{}]}
    for method, params in grid.items():
        sets = []
        for name, values in params.items():
            for v in values:
                if method == "gpm-mxdc" and name == "psi_max":
                    sets += [{"psi_schedule": s, "psi_max": v} for s in schedules]
                else:
                    sets.append({name: v})
        out[method] = sets
    return out


_BY_PARAMS_SQL = """
SELECT method, mode, params, count(*), SUM(status = 'ok'),
       AVG(CASE WHEN status = 'ok' THEN total_joint_displacement END),
       MIN(CASE WHEN status != 'ok' THEN failed_step END), MAX(CASE WHEN status != 'ok' THEN failed_step END)
FROM runs WHERE method != 'optimal' GROUP BY method, mode, params
"""


def spatial_grid(n: int) -> dict[str, dict[str, Sequence]]:
    """SPATIAL_SENSITIVITY for an arm of ``n`` joints: the GA's box as n equal half-widths [rad]."""
    grid = {m: dict(p) for m, p in SPATIAL_SENSITIVITY.items()}
    grid["ga"]["delta_theta"] = tuple((math.radians(d),) * n for d in SPATIAL_SENSITIVITY["ga"]["delta_theta"])
    return grid


def _swept(params: dict[str, Any]) -> tuple[str, Any]:
    """(the parameter a run of the grid varies, its value); ψ_max is named with its schedule; a list (a
    box's half-widths, read back from JSON) is a tuple."""
    if "psi_schedule" in params:
        return f"psi_max ({params['psi_schedule']})", params["psi_max"]
    (name, value), = params.items()
    return name, tuple(value) if isinstance(value, list) else value


def _default(method: str, parameter: str, n: int | None = None) -> Any:
    """The method's default of a swept parameter; the GA's box on a spatial arm of ``n`` joints as its
    half-widths (its default, None, means that box)."""
    name = parameter.split(" ")[0]
    params = get_method(method).params()
    if parameter.startswith("psi_max (") and parameter != f"psi_max ({params.psi_schedule})":
        return None  # the paper's ψ_max under another schedule is not the paper's setting
    if method == "ga" and name == "delta_theta" and n is not None:
        return tuple(params.box(n, spatial=True).tolist())
    return getattr(params, name)


def sensitivity(db: Path, tasks: Sequence, workers: int, fresh: bool, *, ga_seeds: int = SENSITIVITY_GA_SEEDS,
                grids: dict[str, list[dict[str, Any]]] | None = None, spatial_n: int | None = None
                ) -> dict[str, Any]:
    """The sensitivity study: per (method, parameter, mode) its values' success and mean total, the best
    value (highest success rate, then the least mean total) and how it stands. ``spatial_n``: the joints
    of the spatial arm the task is on (its grid is spatial_grid's), None for the planar arm."""
    if grids is None:
        grids = sensitivity_grids() if spatial_n is None else sensitivity_grids(spatial_grid(spatial_n))
    run_study(db, tasks, list(grids), range(ga_seeds), grids, workers, fresh=fresh)
    optimum = _optimum(db)
    cells: dict[tuple[str, str], dict[Any, dict[str, dict]]] = {}
    for method, mode, params, n, ok, mean, lo, hi in _query(db, _BY_PARAMS_SQL):
        parameter, value = _swept(json.loads(params))
        cells.setdefault((method, parameter), {}).setdefault(value, {})[mode] = {
            "runs": n, "ok": ok, "mean": mean, "failed": (lo, hi)}
    mink_best = {mode: min((c[mode]["mean"] for (m, _), vals in cells.items() if m == "mink"
                            for c in vals.values() if mode in c and c[mode]["ok"] == c[mode]["runs"]), default=None)
                 for mode in CLEARANCE_MODES}
    methods = report.ordered([m for m in grids if m != "optimal"], report.METHOD_ORDER)
    keys = [k for k in dict.fromkeys((m, _swept(o)[0]) for m in methods for o in grids[m]) if k in cells]
    summary, detail = [], []
    for method, parameter in keys:
        values = cells[(method, parameter)]
        default = _default(method, parameter, spatial_n)
        for value in sorted(values):
            row: list[Any] = [method, parameter, _value(value)]
            for mode in CLEARANCE_MODES:
                c = values[value].get(mode)
                row += ["–", "–"] if c is None else [f"{c['ok']}/{c['runs']}", _f(c["mean"]) if c["ok"] else
                                                     f"fails at step {_steps(c['failed'])}"]
            detail.append(row)
        for mode in CLEARANCE_MODES:
            got = {v: c[mode] for v, c in values.items() if mode in c}
            best = min(got, key=lambda v: (-got[v]["ok"] / got[v]["runs"], math.inf if got[v]["mean"] is None
                                           else got[v]["mean"]))
            b, opt = got[best], optimum[mode]
            at_default = got.get(default)
            complete = b["ok"] == b["runs"]
            summary.append([
                method, parameter, mode, ", ".join(_value(v) for v in sorted(got)),
                ", ".join(f"{got[v]['ok']}/{got[v]['runs']}" for v in sorted(got)),
                _value(best) if b["ok"] else "none succeeds",
                _f(b["mean"]) if b["ok"] else f"fails at step {_steps(b['failed'])}",
                (_f(at_default["mean"]) if at_default and at_default["ok"] == at_default["runs"] else
                 f"fails at step {_steps(at_default['failed'])}" if at_default else "–"),
                _f(b["mean"] / opt) if complete and opt else "–",
                "–" if method == "mink" else _f(b["mean"] - mink_best[mode]) if complete and mink_best[mode]
                else "mink fails",
            ])
    headers = list(SUMMARY_HEADERS)
    if not any(mink_best.values()):  # mink finished no circle: nothing to compare with
        headers.pop()
        summary = [row[:-1] for row in summary]
    mink_failed = {}  # per mode where mink finished no circle: the steps where it stopped
    for mode in CLEARANCE_MODES:
        steps = [s for (m, _), vals in cells.items() if m == "mink" for c in vals.values() if mode in c
                 for s in c[mode]["failed"] if s is not None]
        if steps and not mink_best[mode]:
            mink_failed[mode] = _steps((min(steps), max(steps)))
    runs = _query(db, "SELECT count(*) FROM runs")[0][0]
    return {"headers": headers, "summary": summary, "detail": detail, "optimum": optimum, "mink_best": mink_best,
            "mink_failed": mink_failed, "cells": {k: cells[k] for k in keys}, "ga_seeds": ga_seeds, "runs": runs,
            "spatial_n": spatial_n}


def _value(v: Any) -> str:
    """A swept value in words; a box of equal half-widths as the one angle in degrees."""
    if isinstance(v, tuple) and v and all(x == v[0] for x in v):
        return f"{math.degrees(v[0]):.3g}° each"
    return f"{v:g}" if isinstance(v, float) else str(v)


def _steps(span: tuple[int | None, int | None]) -> str:
    lo, hi = span
    return "–" if lo is None else str(lo) if lo == hi else f"{lo}–{hi}"


SUMMARY_HEADERS = ["method", "parameter", "mode", "values", "succeeded (per value)", "best value",
                   "Σ|Δθ| at best [rad]", "at the default [rad]", "best ÷ optimum", "best − mink's best [rad]"]
DETAIL_HEADERS = ["method", "parameter", "value", "ccp succeeded", "ccp Σ|Δθ| [rad]", "links succeeded",
                  "links Σ|Δθ| [rad]"]


def _where(arm: str | None) -> str:
    return "the paper's task" if arm is None else f"the {arm} task"


def sensitivity_names(arm: str | None) -> tuple[str, str, str]:
    """The study's database, figure and README block names: the paper's, or a spatial arm's (its model name)."""
    if arm is None:
        return "paper-sensitivity.sqlite", "sensitivity.png", "study-sensitivity"
    return f"{arm}-sensitivity.sqlite", f"sensitivity-{arm}.png", f"study-sensitivity-{arm}"


def sensitivity_block(out: dict[str, Any], arm: str | None = None, model: str | None = None) -> str:
    """The README block of the study on the paper's task, or (``arm``: its model name; ``model``: the file
    the study read) on a spatial arm's."""
    opt = out["optimum"]
    db, figure, _ = sensitivity_names(arm)
    mink = "; ".join(f"{m} mode {_f(v)} rad" if v else
                     f"{m} mode none, it stops at step {out['mink_failed'][m]} whatever the posture cost"
                     if m in out["mink_failed"] else f"{m} mode not run" for m, v in out["mink_best"].items())
    if arm is None:
        head, cmd, defaults = "### 2. Parameter sensitivity", "python scripts/studies.py sensitivity", (
            "defaults (the paper's values)")
    else:
        head, cmd = "#### Parameter sensitivity", f"python scripts/studies.py sensitivity --model {model}"
        defaults = ("defaults: ψ_max, η and ρ0 the paper's (its criteria are dimensionless and d0 is the "
                    "task's), the GA's box ±10° a joint (the task's step limit; the paper's planar ±4–8° would "
                    "hold no solution on the Panda's task)")
    return (f"{head} on {_where(arm)}\n\n"
            f"`{cmd}` sweeps one parameter at a time, the others at their "
            f"{defaults}, into `results/{db}` ({out['runs']} runs); "
            f"the GA's figures are means over seeds 0 … {out['ga_seeds'] - 1}. The best value is the one with "
            "the highest success rate, then the least mean Σ|Δθ|. `psi_max (constant)` is GPM-MXDC with ψ = ψ_max "
            "at every step instead of the paper's ramp ψ_max·k/n_g (`--param psi_schedule=constant`). The "
            f"optimum is {_f(opt['ccp'])} rad (ccp) and {_f(opt['links'])} rad (links); mink's best complete "
            f"circle: {mink}.\n\n"
            + markdown_table(out["headers"], out["summary"])
            + f"\n\n![parameter sensitivity on {_where(arm)}](docs/{figure})"
            + "\n\n<details><summary>Every value</summary>\n\n" + markdown_table(DETAIL_HEADERS, out["detail"])
            + "\n\n</details>")


def sensitivity_figure(out: dict[str, Any], path: Path, arm: str | None = None) -> None:
    """One panel per method and parameter: the mean Σ|Δθ| of the successful runs against the value (×: no
    run succeeded), the optimum dotted; mink, which finishes no circle, by the step where it stops."""
    from matplotlib.figure import Figure

    from mjredund.files import write_atomically
    from mjredund.report_figures import method_colours

    panels: dict[tuple[str, str], list[str]] = {}
    for method, parameter in out["cells"]:
        panels.setdefault((method, parameter.split(" ")[0]), []).append(parameter)
    colours = method_colours(report.ordered(sorted({m for m, _ in panels}), report.METHOD_ORDER))
    cols = 3
    fig = Figure(figsize=(12, 3.3 * math.ceil(len(panels) / cols)), dpi=100, layout="constrained")
    axes = fig.subplots(math.ceil(len(panels) / cols), cols, squeeze=False).ravel()
    styles = {"ccp": ("-", "o"), "links": ("--", "s")}
    for ax, ((method, name), parameters) in zip(axes, panels.items(), strict=False):
        values = sorted({v for p in parameters for v in out["cells"][(method, p)]})
        x = {v: i for i, v in enumerate(values)}
        stops = method == "mink" and not any(out["mink_best"].values())
        for p in parameters:
            shade = colours[method] if "constant" not in p else "#17becf"
            for mode in CLEARANCE_MODES:
                ls, mk = styles[mode]
                got = {v: c[mode] for v, c in sorted(out["cells"][(method, p)].items()) if mode in c}
                label = f"{mode}" + (f", {p.split('(')[1].rstrip(')')}" if "(" in p else "")
                if stops:
                    ax.plot([x[v] for v in got], [got[v]["failed"][0] for v in got], ls=ls, marker=mk, color=shade,
                            label=label)
                    continue
                ok = [v for v in got if got[v]["ok"]]
                ax.plot([x[v] for v in ok], [got[v]["mean"] for v in ok], ls=ls, marker=mk, color=shade, label=label)
                bad = [x[v] for v in got if not got[v]["ok"]]
                ax.plot(bad, [0.04 + 0.05 * CLEARANCE_MODES.index(mode)] * len(bad), "x", color=shade, ms=8,
                        transform=ax.get_xaxis_transform())
        if not stops:
            for mode in CLEARANCE_MODES:
                if out["optimum"][mode]:
                    ax.axhline(out["optimum"][mode], color="0.4", lw=1, ls=":" if mode == "ccp" else "-.")
        default = _default(method, parameters[0], out.get("spatial_n"))
        if default in x:
            ax.axvline(x[default], color="0.8", lw=6, zorder=0)
        ax.set_xticks(range(len(values)), [_value(v) for v in values], fontsize=8)
        ax.set_xlabel(name + " (grey band: the default)", fontsize=9)
        ax.set_ylabel("step where it stops" if stops else "mean Σ|Δθ| [rad]", fontsize=9)
        ax.set_title(f"{method}: {name}" + (" (finishes no circle)" if stops else ""), fontsize=10,
                     color=colours[method])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    for ax in axes[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(f"Parameter sensitivity on {_where(arm)} (× at the bottom: no run succeeded; grey dotted / "
                 "dash-dotted: the optimum in ccp / links mode)", fontsize=11)
    write_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=100))


# -------------------------------------------------------------------------------------------- standard

_SPLIT_SQL = """
SELECT method, mode, SUM(f = 1), SUM(f = 1 AND ok), SUM(f = 0), SUM(f = 0 AND ok), SUM(n > 4), SUM(n > 4 AND ok)
FROM (SELECT r.method, r.mode, r.status = 'ok' AS ok, t.n_joints AS n,
             CASE r.mode WHEN 'ccp' THEN t.feasible_ccp WHEN 'links' THEN t.feasible_links END AS f
      FROM runs r JOIN tasks t ON t.task_id = r.task_id)
GROUP BY method, mode
"""


def standard(db: Path, suite: Path, seeds: Sequence[int], workers: int, fresh: bool, report_dir: Path,
             progress: Progress) -> dict[str, Any]:
    """The standard-suite study: the sweep (timed), its report, and the success and gap table."""
    t0 = time.perf_counter()
    tasks, gen = suites.load_tasks(suite)
    t_gen = time.perf_counter() - t0
    progress(f"standard: {len(tasks)} tasks generated in {t_gen:.0f} s")
    cases, outcome = run_study(db, tasks, list(METHODS), seeds, {}, workers, fresh=fresh,
                               case_timeout=CASE_TIMEOUT if workers else None)
    wall = time.perf_counter() - t0
    progress(f"standard: {len(cases)} cases, {outcome.skipped} already there, in {wall:.0f} s")
    data = collect(db)
    report.write_report(data, report_dir, lambda t: progress(f"report: {t}"))
    split = {(m, d): rest for m, d, *rest in _query(db, _SPLIT_SQL)}
    gap = {(r["method"], r["mode"]): r for r in data.gap}
    rows = []
    for r in data.summary:
        g = (r["method"], r["mode"])
        feas_n, feas_ok, inf_n, inf_ok, big_n, big_ok = split[g]
        known, best = gap[g]["known"], gap[g]["best"]
        rows.append([r["method"], r["mode"], r["runs"], _rate(r),
                     _share(feas_ok, feas_n), _share(inf_ok, inf_n), _share(big_ok, big_n),
                     _f(known["median"]), _f(known["p95"]), _f(known["max"]), _f(best["median"])])
    feasible = _query(db, "SELECT SUM(feasible_ccp), SUM(feasible_links), SUM(n_joints = 4), SUM(n_joints > 4) "
                          "FROM tasks")[0]
    return {"rows": rows, "wall": wall, "generation": t_gen, "cases": len(cases), "skipped": outcome.skipped,
            "workers": workers, "tasks": len(tasks), "feasible": feasible, "written": outcome.written,
            "seeds": seeds}


def _share(ok: int | None, n: int | None) -> str:
    return "–" if not n else f"{ok}/{n}"


STANDARD_HEADERS = ["method", "mode", "runs", "succeeded [%] (95 % Wilson)", "feasible 4-joint tasks",
                    "infeasible ones", "5-/6-joint tasks", "median gap", "p95 gap", "max gap",
                    "median gap to best (n > 4)"]


def standard_block(out: dict[str, Any], suite: Path) -> str:
    ccp, links, four, more = out["feasible"]
    minutes, seconds = divmod(round(out["wall"]), 60)
    wall = f"{minutes} min {seconds:02d} s" if minutes else f"{seconds} s"
    seeds = out["seeds"]
    took = (f"it took {wall} on {out['workers']} local workers, generating the suite "
            f"({out['generation']:.0f} s) included" if not out["skipped"] else
            f"this run resumed a database holding {out['skipped']} of them, so its time says nothing")
    w = out["written"]
    try:
        shown = suite.resolve().relative_to(ROOT)
    except ValueError:
        shown = suite
    return ("### 3. The standard suite\n\n"
            f"`python scripts/studies.py standard --workers {out['workers']}` sweeps `{shown}` ({out['tasks']} "
            f"tasks: {four} with four joints, of which {ccp} are feasible in ccp mode and {links} in links mode; "
            f"{more} with five or six joints) with every method in both modes, the GA over seeds "
            f"{seeds[0]}–{seeds[-1]}, into `results/standard.sqlite`: {out['cases']} cases "
            f"({w['ok']} ok, {w['failed']} failed, {w['error']} error, {w['timeout']} timeout); {took}. "
            "The table and the figure are the report's (`python scripts/report.py results/standard.sqlite`); "
            "the gap is Σ|Δθ| over the task's optimum in that mode, on the successful runs of the four-joint "
            "tasks, and over the least total any method reached on the five- and six-joint ones.\n\n"
            + markdown_table(STANDARD_HEADERS, out["rows"])
            + "\n\n![optimality gap on the standard suite](docs/standard-gap.png)\n\n"
            "The top of the report page (`results/standard-report/index.html`):\n\n"
            "![the standard suite's report](docs/report-standard.png)")


# --------------------------------------------------------------------------------------------- spatial

def spatial_methods() -> list[str]:
    """Every method but the one that scores the others (the optimum runs once per task, for its feasibility)."""
    return [m for m, entry in METHODS.items() if not entry.scores_others]


def spatial_plan(tasks: Sequence, methods: Sequence[str], seeds: Sequence[int], tuning_tasks: int = TUNING_TASKS
                 ) -> dict[str, Any]:
    """What the spatial study will sweep: the tasks it tunes on (the first ``tuning_tasks`` of the
    training split) and holds out, the cases of each part (tuning; then the defaults and the tuned
    configuration on every task, both splits; the optimum of every task in each mode, its feasibility) and
    the seconds they take on one worker (CASE_SECONDS)."""
    from mjredund import tuning

    train = [t for t in tasks if t.split == "train"]
    test = [t for t in tasks if t.split == "test"]
    per_task = {m: len(CLEARANCE_MODES) * (len(seeds) if get_method(m).stochastic else 1) for m in methods}
    tune_cases = {m: per_task[m] * len(tuning.configurations(m)) * min(tuning_tasks, len(train)) for m in methods}
    all_cases = {m: 2 * per_task[m] * len(tasks) for m in methods}  # defaults and tuned (the same if they tie)
    optimum = len(CLEARANCE_MODES) * len(tasks)
    seconds = (sum((tune_cases[m] + all_cases[m]) * CASE_SECONDS.get(m, CASE_SECONDS_OTHER) for m in methods)
               + optimum * CASE_SECONDS["optimal"])
    return {"tuning": train[:tuning_tasks], "train": train, "test": test,
            "cases": sum(tune_cases.values()) + sum(all_cases.values()) + optimum, "seconds": seconds}


_KINDS_SQL = """
SELECT r.method, r.mode, r.failure_kind, count(*) FROM runs r JOIN tasks t ON t.task_id = r.task_id
WHERE t.split = 'test' AND r.params = '{}' AND r.status != 'ok' GROUP BY r.method, r.mode, r.failure_kind
"""
_STEP_SQL = """
SELECT r.method, r.step_time_median FROM runs r JOIN tasks t ON t.task_id = r.task_id
WHERE t.split = 'test' AND r.params = '{}' AND r.step_time_median IS NOT NULL
"""


def spatial(db: Path, suite: Path, seeds: Sequence[int], workers: int, fresh: bool, report_dir: Path,
            progress: Progress, *, tuning_tasks: int = TUNING_TASKS, methods: Sequence[str] | None = None,
            scheduler: str | None = None) -> dict[str, Any]:
    """The spatial study (module docstring): tune, run defaults and tuned on both splits, report, and the
    figures of its README block; on the Dask cluster at ``scheduler`` when given, else on ``workers``."""
    from mjredund import tuning

    methods = spatial_methods() if methods is None else list(methods)
    t0 = time.perf_counter()
    if scheduler is not None:  # a scheduler that does not answer is refused before the suite is generated
        pool = sweep.DaskPool(scheduler, case_timeout=CASE_TIMEOUT)
        where, slots = pool.description, max(1, sum(pool.client.nthreads().values()))
    else:
        pool = sweep.InlinePool() if workers == 0 else sweep.LocalPool(workers, case_timeout=CASE_TIMEOUT)
        where, slots = f"{max(1, workers)} worker(s)", max(1, workers)
    try:
        tasks, _ = suites.load_tasks(suite)
    except BaseException:
        pool.close()
        raise
    plan = spatial_plan(tasks, methods, seeds, tuning_tasks)
    minutes = (plan["seconds"] / slots + WORKER_START_SECONDS) / 60
    progress(f"spatial: {len(tasks)} tasks, tuning on {len(plan['tuning'])} of the {len(plan['train'])} of the "
             f"training split, {len(plan['test'])} held out: about {plan['cases']} cases, about {minutes:.0f} min "
             f"on {where}")
    if fresh:
        for suffix in ("", "-wal", "-shm"):
            Path(f"{db}{suffix}").unlink(missing_ok=True)
    try:
        best = tuning.tune(db, plan["tuning"], methods, seeds=seeds, pool=pool, progress=True)
        tuning.evaluate(db, tasks, best, seeds=seeds, pool=pool, progress=True)
    finally:
        pool.close()
    wall = time.perf_counter() - t0
    data = collect(db)
    report.write_report(data, report_dir, lambda t: progress(f"report: {t}"))
    kinds: dict[tuple[str, str], dict[str, int]] = {}
    for method, mode, kind, n in _query(db, _KINDS_SQL):
        kinds.setdefault((method, mode), {})[kind] = n
    steps: dict[str, list[float]] = {}
    for method, t in _query(db, _STEP_SQL):
        steps.setdefault(method, []).append(t)
    median = {m: float(np.median(v)) for m, v in steps.items()}
    rows, training = [], []
    for r in data.by_split:
        d, t = r["defaults"], r["tuned"]
        if r["split"] == "train":
            training.append([r["method"], r["mode"], _held(d), _held(t)])
            continue
        rows.append([r["method"], r["mode"], _held(d), _f(d["median"]), _f(d["p95"]), _held(t), _f(t["median"]),
                     _f(t["p95"]), f"{d['feasible_ok']}/{d['feasible_runs']}, {t['feasible_ok']}/{t['feasible_runs']}",
                     r["config"],
                     ", ".join(f"{k} {n}" for k, n in sorted(kinds.get((r["method"], r["mode"]), {}).items())) or "–"])
    ratios = [[m, _f(median[m] * 1e3, ".3f"), *(_f(median[p] / median[m], ".1f") if p in median else "–"
                                                 for p in ("mink", "pink"))]
              for m in report.ordered(sorted(median), report.METHOD_ORDER)]
    planar = _planar_beside(ROOT / "results" / "standard.sqlite")
    feasible = _query(db, "SELECT t.arm, count(*), SUM(t.feasible_ccp), SUM(t.feasible_links) FROM tasks t "
                          "GROUP BY t.arm ORDER BY t.arm")
    return {"rows": rows, "training": training, "ratios": ratios, "planar": planar, "wall": wall, "plan": plan,
            "tasks": len(tasks), "workers": workers, "where": where, "seeds": list(seeds), "feasible": feasible,
            "by_split": data.by_split}


def _held(f: dict[str, Any]) -> str:
    return "–" if not f["runs"] else f"{f['ok']}/{f['runs']} ({_pct_interval(f)})"


def _pct_interval(f: dict[str, Any]) -> str:
    return f"{100 * f['rate']:.0f} %, {100 * f['lo']:.0f}–{100 * f['hi']:.0f}"


def _planar_beside(db: Path) -> list[list]:
    """Success per method and mode on the standard suite's 4-joint tasks, from its study's database (none
    when it has not been run)."""
    if not db.exists():
        return []
    return [[m, mode, f"{ok}/{n}"] for m, mode, n, ok in _query(
        db, "SELECT r.method, r.mode, count(*), SUM(r.status = 'ok') FROM runs r JOIN tasks t ON t.task_id = "
            "r.task_id WHERE t.n_joints = 4 GROUP BY r.method, r.mode ORDER BY r.method, r.mode")]


SPATIAL_HEADERS = ["method", "mode", "succeeded, defaults (%, 95 % Wilson)", "median gap", "p95 gap",
                   "succeeded, tuned", "median gap", "p95 gap", "on feasible tasks, defaults, tuned",
                   "tuned configuration", "failures at defaults"]


def spatial_block(out: dict[str, Any], suite: Path) -> str:
    minutes, seconds = divmod(round(out["wall"]), 60)
    try:
        shown = suite.resolve().relative_to(ROOT)
    except ValueError:
        shown = suite
    plan = out["plan"]
    feasible = "; ".join(f"{arm}: {n} tasks, feasible {c} in ccp and {lk} in links mode"
                         for arm, n, c, lk in out["feasible"])
    text = ("### 4. The seven-joint arms: defaults and tuned, on held-out tasks\n\n"
            f"`python scripts/studies.py spatial --workers {out['workers']}` generates `{shown}` ({out['tasks']} "
            f"tasks on the Panda and the iiwa; by the certified optimum, {feasible}), tunes every method on "
            f"{len(plan['tuning'])} tasks of the training split ({len(plan['train'])} tasks), then runs it at its "
            f"defaults and tuned on every task, GA seeds {out['seeds'][0]}–{out['seeds'][-1]}, into "
            f"`results/spatial.sqlite` on {out['where']} ({plan['cases']} cases planned; it took {minutes} min "
            f"{seconds:02d} s). On the {len(plan['test'])} held-out tasks, which tuning never saw (runs over "
            "tasks and seeds, infeasible tasks included; the gap is Σ|Δθ| over the task's certified optimum in "
            "that mode, on the successful runs):\n\n" + markdown_table(SPATIAL_HEADERS, out["rows"])
            + "\n\n![success on the held-out tasks, defaults and tuned](docs/spatial-success.png)\n\n"
              f"The same on the training split ({len(plan['train'])} tasks, of which tuning saw "
              f"{len(plan['tuning'])}):\n\n"
            + markdown_table(["method", "mode", "succeeded, defaults", "succeeded, tuned"], out["training"])
            + "\n\nStep time at the defaults on the held-out tasks (median of the runs' medians), and how many "
              "times faster than mink's and pink's:\n\n"
            + markdown_table(["method", "step ms", "× mink", "× pink"], out["ratios"]))
    if out["planar"]:
        text += ("\n\nThe same methods on the standard suite's 4-joint planar tasks (study 3), succeeded:\n\n"
                 + markdown_table(["method", "mode", "succeeded"], out["planar"]))
    return text + ("\n\nThe report page (`results/spatial-report/index.html`): its tables by split, and further "
                   "down the thumbnails of the tasks (each arm at its home, its contour drawn), with each "
                   "task's feasibility and how many methods succeeded:\n\n"
                   "![the spatial study's report](docs/report-spatial.png)\n\n"
                   "![the report's spatial tasks](docs/report-spatial-tasks.png)")


def spatial_figure(by_split: Sequence[dict[str, Any]], path: Path) -> None:
    """Success on the held-out split per method and mode, at the defaults and tuned, with the 95 % Wilson
    intervals."""
    from matplotlib.figure import Figure

    from mjredund.files import write_atomically
    from mjredund.report_figures import method_colours

    rows = [r for r in by_split if r["split"] == "test"]
    colours = method_colours(report.ordered(sorted({r["method"] for r in rows}), report.METHOD_ORDER))
    fig = Figure(figsize=(10, 3.6), dpi=100, layout="constrained")
    axes = fig.subplots(1, len(CLEARANCE_MODES), sharey=True, squeeze=False)[0]
    for ax, mode in zip(axes, CLEARANCE_MODES, strict=True):
        mine = [r for r in rows if r["mode"] == mode]
        for i, r in enumerate(mine):
            for j, tag in enumerate(("defaults", "tuned")):
                f = r[tag]
                if not f["runs"]:
                    continue
                x = i + (j - 0.5) * 0.38
                ax.bar(x, 100 * f["rate"], 0.36, color=colours[r["method"]], alpha=0.45 if tag == "defaults" else 1.0,
                       label=tag if i == 0 else None)
                ax.errorbar(x, 100 * f["rate"], yerr=[[100 * (f["rate"] - f["lo"])], [100 * (f["hi"] - f["rate"])]],
                            color="0.2", capsize=3, lw=1)
        if mine and mine[0]["defaults"]["runs"]:  # every method runs on the same tasks: their feasible share
            d = mine[0]["defaults"]
            ax.axhline(100 * d["feasible_runs"] / d["runs"], color="0.3", ls="--", lw=1,
                       label="feasible (the optimum)" if mode == CLEARANCE_MODES[0] else None)
        ax.set_xticks(range(len(mine)), [r["method"] for r in mine], fontsize=8, rotation=20)
        ax.set_title(f"{mode} mode", fontsize=10)
        ax.set_ylim(0, 100)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("succeeded on held-out tasks [%]")
    axes[0].legend(fontsize=8, loc="upper left", title="pale: defaults", title_fontsize=8)
    fig.suptitle("The seven-joint arms: success at the defaults (pale) and tuned (full), 95 % Wilson intervals",
                 fontsize=11)
    write_atomically(path, lambda tmp: fig.savefig(tmp, format="png", dpi=100))


def screenshot(page: Path, png: Path, size: tuple[int, int] = SCREENSHOT,
               max_bytes: int = SCREENSHOT_MAX_BYTES, start: str | None = None) -> None:
    """The top ``size`` [px] of ``page`` in headless Chromium as a PNG, palette-reduced if above ``max_bytes``;
    with ``start`` (a CSS selector) from the top of that element down instead."""
    from PIL import Image
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    if not Path(chromium).exists():
        raise MjRedundError("no chromium to take the report's screenshot with (--no-docs skips it)")
    tmp = png.with_name(png.stem + ".tmp.png")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_FLAGS)
        try:
            view = browser.new_page(viewport={"width": size[0], "height": size[1]})
            view.goto(page.resolve().as_uri(), wait_until="load")
            top = 0.0 if start is None else view.locator(start).first.bounding_box()["y"]
            view.screenshot(path=str(tmp), full_page=True,
                            clip={"x": 0, "y": top, "width": size[0], "height": size[1]})
        finally:
            browser.close()
    image = Image.open(tmp).convert("RGB")
    image.save(tmp, optimize=True)
    if tmp.stat().st_size > max_bytes:
        image.quantize(256, method=Image.Quantize.MEDIANCUT).save(tmp, optimize=True)
    tmp.replace(png)


# ------------------------------------------------------------------------------------------------ main

def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", choices=[*STUDIES, "all"])
    p.add_argument("--seeds", type=int, default=100, help="ga-seeds: seeds 0 … N−1 (default: %(default)s)")
    p.add_argument("--standard-seeds", default="0-2", metavar="S",
                   help="standard, spatial: the GA's seeds, e.g. 0-2 (default: %(default)s)")
    p.add_argument("--workers", type=int, default=sweep.default_workers(),
                   help="local worker processes; 0: in this process (default: every core, %(default)s)")
    p.add_argument("--model", default=str(DEFAULT_MODEL), help="ga-seeds, sensitivity: the task (default: the paper's)")
    p.add_argument("--suite", default=str(STANDARD_SUITE), help="standard: the suite (default: suites/standard.toml)")
    p.add_argument("--spatial-suite", default=str(SPATIAL_SUITE),
                   help="spatial: the suite (default: suites/spatial.toml)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="spatial: run the cases on the Dask cluster at ADDRESS (e.g. tcp://127.0.0.1:8786) "
                        "instead of local workers; the rows are the same bit for bit")
    p.add_argument("--results", default=str(ROOT / "results"), metavar="DIR",
                   help="folder of the databases and the standard report (default: results/)")
    p.add_argument("--fresh", action="store_true", help="delete the study's database first and run every case")
    p.add_argument("--readme", default=str(README), help="README to write the blocks into (default: %(default)s)")
    p.add_argument("--no-readme", action="store_true", help="print only")
    p.add_argument("--no-docs", action="store_true",
                   help="write no figure or screenshot into docs/ (the README blocks still name them)")
    return p


def _relative(path: str) -> str:
    """``path`` as a user in the repository would type it."""
    p = Path(path).resolve()
    return str(p.relative_to(ROOT)) if p.is_relative_to(ROOT) else str(path)


def main(argv: list[str] | None = None) -> int:
    return run_main(PROG, lambda: _run(build_parser().parse_args(argv)))


def _run(args: argparse.Namespace) -> int:
    def progress(text: str) -> None:
        say(False, text)

    if args.seeds < 2:
        raise ParameterError(f"--seeds must be ≥ 2, it is {args.seeds}")
    if args.workers < 0:
        raise ParameterError(f"--workers must be ≥ 0, it is {args.workers}")
    results = check_output_dir(args.results, "--results")
    if not args.no_readme:
        check_output_file(args.readme, "--readme")
        if not Path(args.readme).is_file():
            raise ParameterError(f"--readme: no such file: {args.readme}")
    standard_seeds = sweep.parse_seeds(args.standard_seeds)
    chosen = STUDIES if args.study == "all" else (args.study,)
    paper = suites.load_tasks(args.model)[0] if {"ga-seeds", "sensitivity"} & set(chosen) else []
    suite = Path(args.suite)
    if "standard" in chosen:
        suites.read_suite(suite)  # a bad suite is refused before any work
    spatial_suite = Path(args.spatial_suite)
    if "spatial" in chosen:
        if not spatial_suite.is_file():
            raise ParameterError(f"--spatial-suite: no such file: {spatial_suite}")
        from mjredund import spatial_suites

        spatial_suites.read_suite(spatial_suite)  # a bad suite is refused before any work

    def write(name: str, body: str) -> None:
        if not args.no_readme:
            write_readme_block(args.readme, f"study-{name}", body)
            print(f"wrote the study-{name} block of {args.readme}")

    for study in chosen:
        t0 = time.perf_counter()
        if study == "ga-seeds":
            headers, rows = ga_seeds(results / "ga-seeds.sqlite", paper, args.seeds, args.workers, args.fresh)
            print(text_table(headers, rows))
            write(study, ga_seeds_block(headers, rows, args.seeds))
        elif study == "sensitivity":
            arm = paper[0].spatial_arm
            db, figure, block = sensitivity_names(arm)
            out = sensitivity(results / db, paper, args.workers, args.fresh,
                              spatial_n=None if arm is None else paper[0].n_joints)
            print(text_table(out["headers"], out["summary"]))
            if not args.no_docs:
                sensitivity_figure(out, DOCS / figure, arm)
                print(f"wrote {DOCS / figure}")
            write(block.removeprefix("study-"), sensitivity_block(out, arm, _relative(args.model)))
        elif study == "spatial":
            out = spatial(results / "spatial.sqlite", spatial_suite, standard_seeds, args.workers, args.fresh,
                          results / "spatial-report", progress, scheduler=args.scheduler)
            print(text_table(SPATIAL_HEADERS, out["rows"]))
            if not args.no_docs:
                spatial_figure(out["by_split"], DOCS / "spatial-success.png")
                page = results / "spatial-report" / "index.html"
                screenshot(page, DOCS / "report-spatial.png")
                screenshot(page, DOCS / "report-spatial-tasks.png", (1250, 720), start="h2#Spatial_tasks")
                print(f"wrote {DOCS / 'spatial-success.png'}, {DOCS / 'report-spatial.png'} and "
                      f"{DOCS / 'report-spatial-tasks.png'}")
            write(study, spatial_block(out, spatial_suite))
        else:
            out = standard(results / "standard.sqlite", suite, standard_seeds, args.workers, args.fresh,
                           results / "standard-report", progress)
            print(text_table(STANDARD_HEADERS, out["rows"]))
            if not args.no_docs:
                shutil.copyfile(results / "standard-report" / "gap.png", DOCS / "standard-gap.png")
                screenshot(results / "standard-report" / "index.html", DOCS / "report-standard.png")
                print(f"wrote {DOCS / 'standard-gap.png'} and {DOCS / 'report-standard.png'}")
            write(study, standard_block(out, suite))
        progress(f"{study}: done in {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
