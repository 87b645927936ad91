#!/usr/bin/env python
"""Batch forward-kinematics throughput: 10 000 configurations, numpy vs. MuJoCo one at a time."""

import argparse
import sys

import mjredund

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from bench import best_of  # noqa: E402 — scripts/ is on the path of a script run from it

from mjredund import kinematics  # noqa: E402
from mjredund.cli_support import run_main  # noqa: E402
from mjredund.errors import ParameterError  # noqa: E402
from mjredund.model import DEFAULT_MODEL, load_arm  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--model", default=str(DEFAULT_MODEL))
    p.add_argument("--count", type=int, default=10_000)
    p.add_argument("--repeats", type=int, default=50)
    args = p.parse_args(argv)
    if not (1 <= args.count <= 1_000_000 and 1 <= args.repeats <= 1000):
        raise ParameterError(f"--count must be in [1, 1000000] and --repeats in [1, 1000], they are {args.count} "
                             f"and {args.repeats}")
    arm = load_arm(args.model)
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (args.count, arm.n))
    pose = best_of(lambda: kinematics.tool_pose(arm, q), args.repeats)
    joints = best_of(lambda: kinematics.joint_positions(arm, q), args.repeats)
    jac = best_of(lambda: kinematics.pose_jacobian(arm, q), args.repeats)
    data = mujoco.MjData(arm.model)

    def mujoco_loop():
        for qi in q[:1000]:
            data.qpos[arm.qpos_adr] = qi
            mujoco.mj_kinematics(arm.model, data)

    mj = best_of(mujoco_loop, 3) * args.count / 1000
    print(f"batch FK of {args.count} configurations (best of {args.repeats}):")
    print(f"  tool pose         {pose * 1e3:8.3f} ms   (target < 2 ms)")
    print(f"  joint positions   {joints * 1e3:8.3f} ms")
    print(f"  pose Jacobian     {jac * 1e3:8.3f} ms")
    print(f"  mj_kinematics loop {mj * 1e3:7.3f} ms   (baseline: {mj / pose:.0f}× slower than batch tool pose)")
    return 0


if __name__ == "__main__":
    sys.exit(run_main("bench_fk.py", main))
