#!/usr/bin/env python
"""Reproduction table: the paper's figures against ours, per method and clearance mode.

Every figure is recomputed by MuJoCo from the joint references (results.reference_record); the table is
printed, and with --readme written as Markdown into README.md between the reproduction markers (a spatial
arm's between its own, ``reproduction-NAME``, NAME the model's; no paper column: the paper's arm is planar).
Exit 1 when a method failed, each failure one line on stderr (METHOD: FAILED: step k: ...).
"""

import argparse
import sys
from pathlib import Path

import mjredund

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import numpy as np  # noqa: E402

from mjredund.arms import MODEL_HELP, load_any, problem_for, why_not  # noqa: E402
from mjredund.cli_support import check_output_file, report_failures, run_main  # noqa: E402
from mjredund.files import write_json  # noqa: E402
from mjredund.model import DEFAULT_MODEL, Arm  # noqa: E402
from mjredund.paper import PAPER_TOTALS  # noqa: E402
from mjredund.results import run_method  # noqa: E402
from mjredund.solvers import METHODS  # noqa: E402
from mjredund.table import markdown_table, optimum_total, text_table, write_readme_block  # noqa: E402
from mjredund.task import CLEARANCE_MODES  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

HEADERS = ["method", "mode", "paper Σ|Δθ|", "ours Σ|Δθ|", "gap", "max pos err mm", "max ori err °",
           "min CCP mm", "min link mm", "median ms/step", "iter/step", "ok"]


def run(model: str, modes, methods, seed: int, progress=True) -> list[dict]:
    arm = load_any(model)
    records = []
    for mode in modes:
        problem = problem_for(arm, mode)
        for m in methods:
            why = why_not(m, problem)
            if why is not None:  # a method not written for this arm is left out of its table
                if progress:
                    print(f"{m} ({mode}): skipped: {why}", file=sys.stderr, flush=True)
                continue
            if progress:
                print(f"{m} ({mode})…", file=sys.stderr, flush=True)
            records.append(run_method(problem, m, seed=seed)[0])
    return records


def headers(planar: bool = True) -> list[str]:
    """The table's columns: the paper's totals are the planar arm's, a column of the planar table alone."""
    return HEADERS if planar else [h for h in HEADERS if not h.startswith("paper")]


def rows(records: list[dict], planar: bool = True) -> list[list]:
    """The table's rows, by :func:`headers`' columns."""
    modes = {r["clearance_mode"] for r in records}
    optimum = {mode: optimum_total([r for r in records if r["clearance_mode"] == mode]) for mode in modes}
    out = []
    for r in records:
        total = r["total_joint_displacement"]
        opt = optimum.get(r["clearance_mode"])
        out.append([
            r["method"], r["clearance_mode"],
            *([PAPER_TOTALS.get(r["method"]) if r["clearance_mode"] == "ccp" else None] if planar else []),
            # A method that stopped part-way has a shorter path: no gap to the optimum's whole circle.
            round(total, 2), round(total / opt, 3) if opt and r["success"] else None,
            round(r["max_position_error"] * 1e3, 4), round(np.degrees(r["max_orientation_error"]), 4),
            round(r["min_ccp_clearance"] * 1e3, 2), round(r["min_link_clearance"] * 1e3, 2),
            round(float(np.median(r["step_times"])) * 1e3, 3),
            round(float(np.median(r["iterations"])), 1) if r["iterations"] else None,
            bool(r["success"]),
        ])
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=str(DEFAULT_MODEL), help=MODEL_HELP)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="PATH", help="also write every record as JSON")
    p.add_argument("--readme", action="store_true", help="also write the table into README.md")
    args = p.parse_args(argv)
    if args.json is not None:
        check_output_file(args.json, "--json")
    arm = load_any(args.model)
    planar = isinstance(arm, Arm)
    records = run(args.model, CLEARANCE_MODES, list(METHODS), args.seed)
    table, columns = rows(records, planar), headers(planar)
    print(text_table(columns, table))
    if args.json:
        write_json(args.json, records)
    if args.readme:
        failures = [f"- {r['method']} ({r['clearance_mode']}): {r['message']}" for r in records if not r["success"]]
        notes = ("\n\nWhere a method failed, the walk stopped it at the first requirement it broke:\n\n"
                 + "\n".join(failures)) if failures else ""
        block = "reproduction" if planar else f"reproduction-{arm.name}"
        write_readme_block(ROOT / "README.md", block, markdown_table(columns, table) + notes)
        print(f"README.md: {block} table updated")
    return 1 if report_failures(records) else 0


if __name__ == "__main__":
    sys.exit(run_main("compare.py", main))
