"""Sweep methods over tasks, clearance modes, seeds and parameter values into a results database.

The cases are the product tasks × methods × modes × seeds × parameter values; a seed applies to
stochastic methods only. Each finished case is one row of the SQLite database (docs/results-db.md); a
rerun of the same command skips the rows already there. Cases run on every core by default, or on a Dask
cluster with --scheduler.

Exit status: 0 when every case ran, whatever its verdict; 2 for bad input (nothing created); 130 when
interrupted (every row committed so far stays).
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from pathlib import Path
from typing import Any

from mjredund.cli_support import OneLineParser
from mjredund.errors import MjRedundError, ParameterError
from mjredund.task import CLEARANCE_MODES

PROG = "sweep.py"


def build_parser(prog: str = PROG) -> argparse.ArgumentParser:
    p = OneLineParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tasks", required=True, metavar="T",
                   help="a suite file (.toml), a folder of MJCF models, or one MJCF model; the planar arm or a "
                        "spatial one (a model with the custom numeric contour_height, e.g. models/panda.xml)")
    p.add_argument("--split", default="all", choices=("train", "test", "all"),
                   help="sweep only the tasks of the training or the held-out split, by each task's id and its "
                        "suite's train_fraction (default: all)")
    p.add_argument("--methods", default="all", metavar="LIST",
                   help="comma-separated method names, or all (default: all)")
    p.add_argument("--modes", default=",".join(CLEARANCE_MODES), metavar="LIST",
                   help="clearance modes, comma-separated (default: %(default)s)")
    p.add_argument("--seeds", default="0", metavar="S",
                   help="seeds of the stochastic methods: 0-9, 3 or 0,2,5-7 (default: 0)")
    p.add_argument("--param", action="append", default=[], metavar="METHOD.NAME=V1,V2,…",
                   help="sweep a parameter of one method over values (repeatable; the product is taken)")
    p.add_argument("--db", required=True, metavar="PATH", help="results database (SQLite), created if missing")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes (default: every core; 0: in this process, no timeouts)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run on the Dask cluster at ADDRESS, e.g. tcp://host:8786")
    p.add_argument("--sim", action="store_true", help="simulate and verify every case in MuJoCo too")
    p.add_argument("--step-time", type=float, default=0.05,
                   help="simulated seconds per reference step with --sim (default: %(default)s)")
    p.add_argument("--case-timeout", type=float, default=None, metavar="S",
                   help="a case running longer is stopped and recorded with status timeout")
    p.add_argument("--retry-errors", action="store_true",
                   help="run again the cases recorded with status error or timeout")
    p.add_argument("--plugin", action="append", default=[], metavar="MODULE",
                   help="import MODULE first, in the driver and every worker (it may register methods)")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table")
    return p


def main(argv: list[str] | None = None, prog: str = PROG) -> int:
    from mjredund.cli_support import run_main

    return run_main(prog, lambda: _run(build_parser(prog).parse_args(argv)),
                    interrupted_note="the rows written so far are kept, the same command resumes")


def parse_grid(items: list[str], methods: list[str]) -> dict[str, list[dict[str, Any]]]:
    """``METHOD.NAME=V1,V2`` items → per method the list of override sets, typed by the parameter
    dataclass's fields and validated (an angle list is one value in brackets: ``(4,7,8,4)``)."""
    from mjredund import sweep
    from mjredund.params import parse_text
    from mjredund.solvers import get_method

    texts: dict[str, dict[str, list[str]]] = {}
    for item in items:
        lhs, sep, rhs = item.partition("=")
        method, dot, name = lhs.strip().rpartition(".")
        if not sep or not dot or not method or not name or not rhs.strip():
            raise ParameterError(f"--param takes METHOD.NAME=V1,V2,…, not '{item}'")
        if method not in methods:
            raise ParameterError(f"--param {item}: method '{method}' is not swept (--methods: {', '.join(methods)})")
        if name in texts.get(method, {}):
            raise ParameterError(f"--param {method}.{name} is given twice")
        texts.setdefault(method, {})[name] = sweep.split_values(rhs)
    grids = {}
    for method, by_name in texts.items():
        counts = [len(v) for v in by_name.values()]
        if math.prod(counts) > sweep.MAX_GRID:  # counted, not made: a product of lists grows past any memory
            raise ParameterError(f"--param: the values of {method} make {math.prod(counts)} combinations "
                                 f"({' × '.join(map(str, counts))}), above the {sweep.MAX_GRID} one sweep may "
                                 "run; split it")
        values = {}
        for name, vs in by_name.items():
            try:
                values[name] = [parse_text(get_method(method).params, name, v) for v in vs]
            except MjRedundError as exc:
                raise ParameterError(f"--param {method}.{name}: {exc}") from None
        names = list(values)
        combos = [dict(zip(names, vs, strict=True)) for vs in itertools.product(*values.values())]
        for c in combos:
            get_method(method).make_params(c)  # a combination the dataclass refuses: now, not in every case
        grids[method] = combos
    return grids


def _check_db(path: Path) -> None:
    """Refuse, before anything is created, a database place that cannot work."""
    from mjredund import resultsdb
    from mjredund.cli_support import check_output_file

    check_output_file(path, "--db")
    if path.exists():
        resultsdb.check(path)  # another schema or not a database: one line, untouched


def _run(args: argparse.Namespace) -> int:
    from mjredund import sweep
    from mjredund.solvers import METHODS

    sweep.import_plugins(args.plugin)
    methods = list(METHODS) if args.methods.strip() == "all" else [m.strip() for m in args.methods.split(",")]
    for m in methods:
        if m not in METHODS:
            raise ParameterError(f"--methods: unknown method '{m}'; valid: {', '.join(METHODS)}, all")
    if len(set(methods)) != len(methods):
        raise ParameterError("--methods names a method twice")
    modes = [m.strip() for m in args.modes.split(",")]
    for m in modes:
        if m not in CLEARANCE_MODES:
            raise ParameterError(f"--modes: unknown clearance mode '{m}'; valid: {', '.join(CLEARANCE_MODES)}")
    if len(set(modes)) != len(modes):
        raise ParameterError("--modes names a mode twice")
    seeds = sweep.parse_seeds(args.seeds)
    grids = parse_grid(args.param, methods)
    if args.workers is not None and args.scheduler:
        raise ParameterError("--workers and --scheduler exclude each other: local processes or a Dask cluster")
    workers = sweep.default_workers() if args.workers is None else args.workers
    if not 0 <= workers <= sweep.max_workers():
        raise ParameterError(f"--workers must be in [0, {sweep.max_workers()}] (one per core), it is {workers}")
    if args.scheduler:
        sweep.scheduler_address(args.scheduler)  # its form now; whether it answers once the input is known good
    if args.case_timeout is not None:
        if not (math.isfinite(args.case_timeout) and args.case_timeout > 0):
            raise ParameterError(f"--case-timeout must be a positive number of seconds, it is {args.case_timeout:g}")
        if workers == 0 and not args.scheduler:
            raise ParameterError("--case-timeout needs worker processes (--workers ≥ 1) to stop a case")
    if args.sim and not (math.isfinite(args.step_time) and args.step_time > 0):
        raise ParameterError(f"--step-time must be a positive number of seconds, it is {args.step_time:g}")
    db = Path(args.db)
    _check_db(db)

    say = (lambda text: None) if args.quiet else (lambda text: print(text, file=sys.stderr, flush=True))
    if args.scheduler:  # asked before the suite is generated, which may take a while
        pool = sweep.DaskPool(args.scheduler, args.plugin, args.case_timeout)
    elif workers == 0:
        pool = sweep.InlinePool(args.plugin)
    else:
        pool = sweep.LocalPool(workers, args.plugin, args.case_timeout)
    try:
        tasks, cases = _plan(args, methods, modes, seeds, grids, say)
        say(f"{len(tasks)} tasks, {len(cases)} cases on {pool.description} → {db}")
        out = sweep.run_sweep(db, tasks, cases, pool, simulate=args.sim, step_time=args.step_time,
                              retry_errors=args.retry_errors, progress=not args.quiet)
    except BaseException:
        pool.close(at_once=True)  # interrupted (or bad input): nothing running is worth waiting for
        raise
    pool.close()
    if not args.quiet:
        from mjredund.table import text_table

        headers, rows = sweep.summary_rows(db, cases)
        print(text_table(headers, rows))
        w = out.written
        print(f"{sum(w.values())} runs written ({w['ok']} ok, {w['failed']} failed, {w['error']} error, "
              f"{w['timeout']} timeout), {out.skipped} already in {db}")
    return 0


def _plan(args: argparse.Namespace, methods, modes, seeds, grids, say) -> tuple[list, list]:
    """The tasks of ``--tasks`` (a suite is generated, with progress lines) and the sweep's cases."""
    from mjredund import suites, sweep

    tasks, gen = suites.load_tasks(args.tasks, progress=say)
    every = len(tasks)
    tasks = sweep.select_split(tasks, args.split)
    if not tasks:
        raise ParameterError(f"--split {args.split}: none of the {every} tasks is in that split")
    if len(tasks) < every:
        say(f"split {args.split}: {len(tasks)} of {every} tasks")
    if args.sim:
        from mjredund.arms import task_steps
        from mjredund.simulate import check_step_time

        for t in tasks:
            arm = t.arm()
            check_step_time(args.step_time, arm.model.opt.timestep, task_steps(arm))  # as run.py checks it
    cases = sweep.plan_cases(tasks, methods, modes, seeds, grids)
    skipped = sweep.left_out(tasks, methods)
    if not cases:
        whys = list(dict.fromkeys(w for ws in skipped.values() for w in ws))
        raise ParameterError("the sweep has no cases: " + "; ".join(whys[:3]) + ("; …" if len(whys) > 3 else ""))
    for method, whys in skipped.items():  # as run.py --method all says it of a method it leaves out
        say(f"{method}: skipped on {len(whys)} of {len(tasks)} tasks: {whys[0]}"
            + (f" (and {len(set(whys)) - 1} other reasons)" if len(set(whys)) > 1 else ""))
    if gen is not None and gen.rejected:
        say(f"suite: {len(gen.tasks)} tasks from {gen.draws} draws; thrown away "
            f"{gen.rejected_fraction:.0%}: " + ", ".join(f"{n} {why}" for why, n in gen.rejected.items()))
    return tasks, cases
