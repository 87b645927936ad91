#!/usr/bin/env python
"""The optimal method's whole-circle time per clearance mode: the grid programme, the refinement and the
total, wall and CPU time (best of a few runs after one that loads the compiled kernel), with the optimum.

With a spatial model (``--model models/panda.xml``) the seven-joint programme's instead, on the contour
at twice its steps (the same circle at half the angle a step) and at the default grid, then how the time
grows with the steps ×2 and the grid ×2 (the last column: CPU time over the first row's)."""

import argparse
import time
from dataclasses import replace
from functools import partial

import mjredund

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import numpy as np  # noqa: E402

from mjredund.arms import load_any  # noqa: E402
from mjredund.model import DEFAULT_MODEL, Arm  # noqa: E402
from mjredund.solvers import optimal, optimal7  # noqa: E402
from mjredund.spatial_task import Contour, SpatialProblem  # noqa: E402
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
    arm = load_any(args.model)
    if not isinstance(arm, Arm):
        return _spatial(arm, args.repeats)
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


def _denser(contour: Contour, factor: int) -> np.ndarray:
    """The contour's references at ``factor`` times its steps over the same arc."""
    return Contour(contour.centre, contour.radius, contour.height, contour.alpha0, contour.step / factor,
                   contour.steps * factor, contour.roll).references()


def _spatial(arm, repeats: int) -> int:
    """The seven-joint programme at 2× the contour's steps and the default grid, then steps ×2 and grid ×2."""
    default = optimal.OptimalParams()
    cases = [(2, default.grid), (4, default.grid), (2, 2 * default.grid)]
    optimal7.plan(SpatialProblem(arm, pose_references=arm.contour.references()[:2]),
                  optimal.OptimalParams(refine=False))  # loads the compiled kernels
    print(f"model {arm.name}: contour of {arm.contour.steps} steps, run at ×2 and ×4")
    print(f"{'mode':6} {'steps':>5} {'grid':>5} {'grid wall/CPU [s]':>18} {'total wall/CPU [s]':>19} {'passes':>6} "
          f"{'Σ|Δθ| [rad]':>15} {'bound [rad]':>11}  CPU ×")
    for mode in CLEARANCE_MODES:
        base = None
        for factor, grid in cases:
            problem = SpatialProblem(arm, mode, pose_references=_denser(arm.contour, factor))
            params = optimal.OptimalParams(grid=grid, refine_tol=min(default.refine_tol, np.pi / grid))
            coarse = _best(partial(optimal7.plan, problem, replace(params, refine=False)), repeats)
            full = _best(partial(optimal7.plan, problem, params), repeats)
            plan = full[0]
            base = full[2] if base is None else base  # CPU time: the least disturbed by a loaded machine
            total = total_joint_displacement(plan.q) if plan.failed_step is None else float("nan")
            print(f"{mode:6} {problem.steps:5d} {grid:5d} {coarse[1]:8.3f} / {coarse[2]:7.3f} {full[1]:9.3f} / "
                  f"{full[2]:7.3f} {plan.passes:6d} {total:15.10f} "
                  f"{plan.bound if plan.bound is not None else float('nan'):11.2e}  ×{full[2] / base:.2f}"
                  + ("" if plan.failed_step is None else f"  ({plan.message})"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
