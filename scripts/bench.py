#!/usr/bin/env python
"""Benchmark table on one core: per-step solve time of every method, full-circle time of ga and optimal,
batch-FK throughput, rollout realtime factor and render frame rate, measured side by side in one run.

Every step time is also given as a multiple of one MuJoCo call (``mj_kinematics`` + ``mj_comPos`` +
``mj_jacSite`` on the same model, timed in the same run), a unit that travels between machines. Prints
the figures against the goals and asserts nothing; `--json PATH` writes them.
"""

import os

# One core, one thread: the goals are per core, and BLAS threads only add noise to 4×4 algebra.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mjredund  # noqa: E402

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import numpy as np  # noqa: E402

from mjredund import kinematics, simulate  # noqa: E402
from mjredund.cli_support import check_output_file, run_main  # noqa: E402
from mjredund.errors import MjRedundError, ParameterError  # noqa: E402
from mjredund.files import write_json  # noqa: E402
from mjredund.model import DEFAULT_MODEL, load_arm  # noqa: E402
from mjredund.solvers import METHODS, get_solver  # noqa: E402
from mjredund.solvers.ejm import EjmParams  # noqa: E402
from mjredund.table import markdown_table, text_table, write_readme_block  # noqa: E402
from mjredund.task import CLEARANCE_MODES, Problem  # noqa: E402
from mjredund.verify import verify_rollout  # noqa: E402

# The goals on these machines [s], per step (median) and per full circle.
STEP_GOAL = {"gpm-mxdc": 10e-6, "gpm-rpf": 10e-6, "ejm": 20e-6, "ejm/newton": 40e-6, "ga": 1e-3}
CIRCLE_GOAL = {"ga": 0.5, "optimal": 0.3}


def best_of(fn, repeats: int) -> float:
    """Shortest wall time of ``repeats`` calls [s]: the least disturbed by the rest of the machine."""
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def mj_call_time(arm, calls: int = 2000, repeats: int = 7) -> float:
    """One ``mj_kinematics`` + ``mj_comPos`` + ``mj_jacSite`` (the tool site) call on the arm's model [s],
    the best of ``repeats`` batches of ``calls``."""
    import mujoco  # after setup_process, which chooses MuJoCo's GL backend before MuJoCo starts

    model, data = arm.model, arm.make_data()
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    site = arm.ee_site_id

    def batch():
        for _ in range(calls):
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_jacSite(model, data, jacp, jacr, site)

    return best_of(batch, repeats) / calls


# Variants worth timing beside the defaults: (label, method, params).
VARIANTS = [("ejm/newton", "ejm", EjmParams(iteration="newton"))]


def bench_methods(problem: Problem, repeats: int, seed: int) -> tuple[dict, dict]:
    """Per method: median and p95 step time over all repeats, and the fastest full circle."""
    out, paths = {}, {}
    for m, method, params in [(m, m, None) for m in METHODS] + VARIANTS:
        solver = get_solver(method)
        steps, circles = [], []
        for _ in range(repeats):
            t0 = time.perf_counter()
            result = solver(problem, params, np.random.default_rng(seed))
            circles.append(time.perf_counter() - t0)
            steps.extend(result.step_times)
        out[m] = {"step_median_s": float(np.median(steps)), "step_p95_s": float(np.percentile(steps, 95)),
                  "circle_s": float(min(circles)), "success": bool(result.success)}
        paths[m] = result.q
        print(f"  {m}: {out[m]['step_median_s'] * 1e6:.0f} µs per step, circle {out[m]['circle_s']:.3f} s",
              file=sys.stderr, flush=True)
    return out, paths


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    p.add_argument("--clearance", choices=(*CLEARANCE_MODES, "both"), default="both",
                   help="clearance mode(s) to time the methods in (default: both)")
    p.add_argument("--repeats", type=int, default=3, help="full circles per method (default: 3)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--no-render", action="store_true", help="skip the render frame rate")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--readme", action="store_true", help="also write the tables into README.md")
    args = p.parse_args(argv)
    if not 1 <= args.repeats <= 100:
        raise ParameterError(f"--repeats must be a whole number in [1, 100], it is {args.repeats}")
    if args.json is not None:
        check_output_file(args.json, "--json")
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
    arm = load_arm(args.model)
    modes = CLEARANCE_MODES if args.clearance == "both" else (args.clearance,)
    by_mode, paths = {}, {}
    for mode in modes:
        print(f"solving every method {args.repeats}× ({mode} mode)…", file=sys.stderr, flush=True)
        by_mode[mode], paths[mode] = bench_methods(Problem(arm, mode), args.repeats, args.seed)
    mj_call = mj_call_time(arm)
    for methods in by_mode.values():
        for f in methods.values():
            f["step_median_mj_calls"] = f["step_median_s"] / mj_call
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (10_000, arm.n))
    fk = best_of(lambda: kinematics.tool_pose(arm, q), 50)

    mode = modes[0]
    path = paths[mode]["ga"]
    rollouts = []
    for _ in range(args.repeats):
        ro = simulate.rollout(arm, path)
        rollouts.append((verify_rollout(arm, ro, mode, Problem(arm, mode).references).realtime_factor, ro))
    rtf, ro = max(rollouts, key=lambda r: r[0])
    fps = None
    if not args.no_render:
        from mjredund import render

        try:
            fps = render.frame_rate(arm, ro)
        except MjRedundError as exc:
            print(f"render frame rate skipped: {exc}", file=sys.stderr)

    rows = []
    for mode, methods in by_mode.items():
        for m, f in methods.items():
            goal_step = STEP_GOAL.get(m)
            goal_circle = CIRCLE_GOAL.get(m)
            rows.append([m, mode, round(f["step_median_s"] * 1e6, 1), round(f["step_median_mj_calls"], 1),
                         round(f["step_p95_s"] * 1e6, 1), round(goal_step * 1e6) if goal_step else None,
                         round(f["circle_s"], 3), goal_circle, f["success"],
                         None if goal_step is None and goal_circle is None else
                         (goal_step is None or f["step_median_s"] <= goal_step)
                         and (goal_circle is None or f["circle_s"] <= goal_circle)])
    method_headers = ["method", "mode", "step median µs", "× mj call", "step p95 µs", "goal µs", "circle s",
                      "goal s", "whole circle", "meets"]
    figure_headers = ["figure", "value", "goal", "meets"]
    figures = [
        ["batch FK, 10 000 configurations [ms]", round(fk * 1e3, 3), 2, fk <= 2e-3],
        ["rollout + verification [× realtime]", round(rtf, 1), 50, rtf >= 50],
        ["render, 640×480 complete frames [fps]", None if fps is None else round(fps, 1), 60,
         None if fps is None else fps >= 60],
    ]
    print(f"one mj_kinematics + mj_comPos + mj_jacSite call: {mj_call * 1e6:.2f} µs")
    print(text_table(method_headers, rows))
    print()
    print(text_table(figure_headers, figures))
    if args.readme:
        body = (f"{markdown_table(method_headers, rows)}\n\n{markdown_table(figure_headers, figures)}\n\n"
                f"(One core, median step over {args.repeats} circles per method and mode, circle time the "
                f"fastest; one MuJoCo kinematics + Jacobian call took {mj_call * 1e6:.2f} µs in the same run. "
                f"'whole circle': the method completed the task (a method that stops early is timed over the "
                f"steps it made). `python scripts/bench.py --readme` rewrites this.)")
        write_readme_block(Path(__file__).resolve().parents[1] / "README.md", "bench", body)
    if args.json:
        write_json(args.json, {"methods": by_mode[modes[0]], "methods_by_mode": by_mode, "mj_call_s": mj_call,
                               "fk_batch_10000_s": fk, "rollout_realtime_factor": rtf, "render_fps": fps,
                               "clearance_mode": args.clearance, "repeats": args.repeats})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main("bench.py", main))
