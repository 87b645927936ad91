#!/usr/bin/env python
"""The optimal method's whole-circle time per clearance mode: the grid programme, the refinement and the
total, wall and CPU time (best of a few runs after one that loads the compiled kernel), with the optimum."""

import argparse
import time
from functools import partial

import mjredund

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

from mjredund.model import DEFAULT_MODEL, load_arm  # noqa: E402
from mjredund.solvers import optimal  # noqa: E402
from mjredund.task import CLEARANCE_MODES, Problem, total_joint_displacement  # noqa: E402


def _timed(fn):
    """(result, wall [s], CPU [s]) of one call."""
    wall, cpu = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - wall, time.process_time() - cpu


def _best(fn, repeats: int):
    """The run of least wall time of ``repeats`` calls: the least disturbed by the rest of the machine."""
    return min((_timed(fn) for _ in range(repeats)), key=lambda r: r[1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    p.add_argument("--repeats", type=int, default=5)
    args = p.parse_args(argv)
    arm = load_arm(args.model)
    _, load_wall, _ = _timed(lambda: optimal.plan(Problem(arm, references=Problem(arm).references[:2])))
    print(f"model {arm.name}: {Problem(arm).steps} steps; first call (loads the compiled kernel) {load_wall:.2f} s")
    print(f"{'mode':6} {'grid wall/CPU [s]':>18} {'circle wall/CPU [s]':>20} {'passes':>6} {'Σ|Δθ| [rad]':>15}")
    for mode in CLEARANCE_MODES:
        problem = Problem(arm, mode)
        grid = _best(partial(optimal.plan, problem, optimal.OptimalParams(refine=False)), args.repeats)
        full = _best(partial(optimal.plan, problem), args.repeats)
        plan = full[0]
        total = total_joint_displacement(plan.q) if plan.failed_step is None else float("nan")
        print(f"{mode:6} {grid[1]:9.3f} / {grid[2]:6.3f} {full[1]:10.3f} / {full[2]:6.3f} {plan.passes:6d} "
              f"{total:15.10f}" + ("" if plan.failed_step is None else f"  ({plan.message})"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
