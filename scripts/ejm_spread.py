#!/usr/bin/env python
"""Spread of the transpose EJM: the seed task from θ0 perturbed by independent ±1e-12 rad per joint.

The transpose iteration is chaotic, so its total joint displacement is a distribution, not a number:
this runs it from ``--starts`` perturbed starts (seeded) in both clearance modes and prints min, median
and max of the total Σ|Δθ| [rad] and how many runs succeeded. Asserts nothing.
"""

import argparse
import dataclasses
import sys

import mjredund

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import numpy as np  # noqa: E402

from mjredund.errors import MjRedundError  # noqa: E402
from mjredund.model import DEFAULT_MODEL, load_arm  # noqa: E402
from mjredund.solvers import ejm  # noqa: E402
from mjredund.task import CLEARANCE_MODES, Problem, total_joint_displacement  # noqa: E402


def perturbed_runs(arm, mode: str, starts: int, size: float, seed: int) -> list:
    """Transpose-EJM results from ``starts`` homes θ0 + U(−size, size)ⁿ [rad] (the first unperturbed)."""
    rng = np.random.default_rng(seed)
    results = []
    for i in range(starts):
        delta = np.zeros(arm.n) if i == 0 else rng.uniform(-size, size, arm.n)
        start = dataclasses.replace(arm, home=arm.home + delta)
        results.append(ejm.solve(Problem(start, mode), ejm.EjmParams(iteration="transpose")))
    return results


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    p.add_argument("--starts", type=int, default=20, help="starts per mode, the first unperturbed (default: 20)")
    p.add_argument("--size", type=float, default=1e-12, help="largest perturbation per joint [rad] (default: 1e-12)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    if args.starts < 1 or not args.size >= 0:
        print("ejm_spread.py: error: --starts must be ≥ 1 and --size ≥ 0", file=sys.stderr)
        return 2
    try:
        arm = load_arm(args.model)
    except MjRedundError as exc:
        print(f"ejm_spread.py: error: {exc}", file=sys.stderr)
        return 2
    print(f"transpose EJM, {args.starts} starts per mode, θ0 ± {args.size:g} rad (seed {args.seed})")
    print(f"{'mode':6} {'ok':>6} {'unperturbed':>12} {'min':>9} {'median':>9} {'max':>9}  [rad]")
    for mode in CLEARANCE_MODES:
        results = perturbed_runs(arm, mode, args.starts, args.size, args.seed)
        totals = np.array([total_joint_displacement(r.q) for r in results])
        ok = sum(r.success for r in results)
        print(f"{mode:6} {ok:>3}/{len(results):<2} {totals[0]:12.4f} {totals.min():9.4f} {np.median(totals):9.4f} "
              f"{totals.max():9.4f}")
        for r in results:
            if not r.success:
                print(f"       failed: {r.message}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
