"""Studies over the benchmark task, written into README.md between their markers.

    python scripts/studies.py ga-seeds [--seeds 100] [--workers 2]

ga-seeds: the GA over seeds 0 … N−1 on the paper's task in both clearance modes — mean, standard
deviation, min and max of the total joint displacement of the successful runs, and the success rate with
its 95 % Wilson interval, against the single 13.49 rad the paper reports and the global optimum. Every
figure is the result record's (MuJoCo recomputes it from the references; no solver grades itself).
"""

from __future__ import annotations

import argparse
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from mjredund.errors import MjRedundError, ParameterError
from mjredund.model import DEFAULT_MODEL, load_arm
from mjredund.report import wilson_interval
from mjredund.results import run_method
from mjredund.table import markdown_table, text_table, write_readme_block
from mjredund.task import CLEARANCE_MODES, Problem

PAPER_GA_TOTAL = 13.49  # [rad] the paper's GA (§5), CCP mode, one run
README = Path(__file__).resolve().parents[1] / "README.md"


def _ga_run(job: tuple[str, str, int]) -> tuple[str, int, bool, float, str]:
    """One GA run (model, mode, seed) -> (mode, seed, success, total [rad], message)."""
    model, mode, seed = job
    rec, _ = run_method(Problem(load_arm(model), mode), "ga", seed=seed)
    return mode, seed, bool(rec["success"]), float(rec["total_joint_displacement"]), rec["message"]


def ga_seeds(model: str, seeds: int, workers: int, progress) -> tuple[list[str], list[list]]:
    """The ga-seeds study: (headers, one row per clearance mode)."""
    jobs = [(model, mode, s) for mode in CLEARANCE_MODES for s in range(seeds)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as pool:  # each run has its own seeded generator
        results = []
        for i, r in enumerate(pool.map(_ga_run, jobs, chunksize=4), 1):
            results.append(r)
            if i % 20 == 0 or i == len(jobs):
                progress(f"ga-seeds: {i}/{len(jobs)} runs, {time.perf_counter() - t0:.0f} s")
    arm = load_arm(model)
    headers = ["mode", "seeds", "succeeded", "success rate [%] (95 % Wilson)", "mean Σ|Δθ| [rad]", "sd [rad]",
               "min [rad]", "max [rad]", f"runs < {PAPER_GA_TOTAL} rad", "paper [rad]", "optimum [rad]",
               "mean ÷ optimum"]
    rows = []
    for mode in CLEARANCE_MODES:
        mine = [r for r in results if r[0] == mode]
        tot = np.array([r[3] for r in mine if r[2]])
        lo, hi = wilson_interval(len(tot), len(mine))
        opt, _ = run_method(Problem(arm, mode), "optimal")
        optimum = opt["total_joint_displacement"] if opt["success"] else None
        rows.append([mode, len(mine), len(tot),
                     f"{100 * len(tot) / len(mine):.0f} ({100 * lo:.0f}–{100 * hi:.0f})",
                     f"{tot.mean():.3f}" if len(tot) else "–", f"{tot.std(ddof=1):.2g}" if len(tot) > 1 else "–",
                     f"{tot.min():.3f}" if len(tot) else "–", f"{tot.max():.3f}" if len(tot) else "–",
                     str(int(np.sum(tot < PAPER_GA_TOTAL))),
                     f"{PAPER_GA_TOTAL:.2f}" if mode == "ccp" else "–",
                     f"{optimum:.3f}" if optimum else "–",
                     f"{tot.mean() / optimum:.3f}" if optimum and len(tot) else "–"])
        for r in mine:
            if not r[2]:
                progress(f"ga-seeds: {mode} seed {r[1]} failed: {r[4]}")
    return headers, rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="studies.py", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("study", choices=["ga-seeds"])
    p.add_argument("--seeds", type=int, default=100, help="seeds 0 … N−1 (default: %(default)s)")
    p.add_argument("--workers", type=int, default=1, help="processes (default: %(default)s)")
    p.add_argument("--model", default=str(DEFAULT_MODEL), help="MJCF model (default: the paper's task)")
    p.add_argument("--readme", default=str(README), help="README to write the block into (default: %(default)s)")
    p.add_argument("--no-readme", action="store_true", help="print only")
    args = p.parse_args(argv)

    def progress(text: str) -> None:
        print(text, file=sys.stderr, flush=True)

    try:
        if args.seeds < 2 or args.workers < 1:
            raise ParameterError("--seeds must be ≥ 2 and --workers ≥ 1")
        load_arm(args.model)  # a bad model is refused before any work
        headers, rows = ga_seeds(args.model, args.seeds, args.workers, progress)
    except MjRedundError as exc:
        print(f"studies.py: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("studies.py: interrupted", file=sys.stderr)
        return 130
    print(text_table(headers, rows))
    if not args.no_readme:
        cmd = "python scripts/studies.py ga-seeds" + (f" --seeds {args.seeds}" if args.seeds != 100 else "")
        body = ("## The GA over seeds\n\n"
                f"The GA over {args.seeds} seeds (0 … {args.seeds - 1}) on the paper's task, written by `{cmd}`: "
                "the total joint displacement Σ|Δθ| of the successful runs against the single run of "
                f"{PAPER_GA_TOTAL} rad that the paper reports (CCP mode) and the global optimum "
                "(`--method optimal`).\n\n" + markdown_table(headers, rows))
        write_readme_block(args.readme, "study-ga-seeds", body)
        print(f"wrote the study-ga-seeds block of {args.readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
