"""Realtime factor of a verified rollout: one contour circle (6 s at the default step time) on one core.

Prints the figures (best of ``--repeat``) and where the wall time goes; asserts nothing.
"""

from __future__ import annotations

import argparse
import time

import mjredund

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from mjredund import simulate, task  # noqa: E402
from mjredund.clearance import MujocoProbe  # noqa: E402
from mjredund.cli_support import run_main  # noqa: E402
from mjredund.errors import ParameterError  # noqa: E402
from mjredund.model import DEFAULT_MODEL, load_arm  # noqa: E402
from mjredund.verify import verify_rollout  # noqa: E402


def joint_path(arm, method: str) -> tuple[np.ndarray, str]:
    """The method's references on the seed task."""
    from mjredund.solvers import solve
    from mjredund.task import Problem

    result = solve(method, Problem(arm, clearance="ccp"), None, np.random.default_rng(0))
    if not result.success:
        raise SystemExit(f"bench_rollout.py: {method} failed: {result.message}")
    return result.q, method


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--model", default=str(DEFAULT_MODEL))
    parser.add_argument("--method", default="gpm-mxdc")
    parser.add_argument("--step-time", type=float, default=simulate.DEFAULT_STEP_TIME)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    if not 1 <= args.repeat <= 100:
        raise ParameterError(f"--repeat must be a whole number in [1, 100], it is {args.repeat}")

    arm = load_arm(args.model)
    q, source = joint_path(arm, args.method)
    refs = task.references(arm)
    runs = []
    for _ in range(args.repeat):
        ro = simulate.rollout(arm, q, args.step_time)
        v = verify_rollout(arm, ro, "ccp", refs)
        runs.append((v.realtime_factor, ro, v))
    rtf, ro, v = max(runs, key=lambda r: r[0])
    steps = len(ro.time) - 1

    # Where the time goes (one pass each, same path).
    h = arm.model.opt.timestep
    t = np.arange(steps + 1) * h
    t0 = time.perf_counter()
    q_d = simulate.reference_path(ro.q_refs, ro.step_time, t)
    t1 = time.perf_counter()
    simulate.actuator_targets(arm, q_d)
    t2 = time.perf_counter()
    data = mujoco.MjData(arm.model)
    for i in range(steps):
        data.ctrl[:] = ro.ctrl[i]
        mujoco.mj_step(arm.model, data)
    t3 = time.perf_counter()
    probe = MujocoProbe(arm)
    for _ in range(steps):
        probe.link_distances(data)
        probe.tool_pose(data)
    t4 = time.perf_counter()

    print(f"path: {source}")
    integrator = mujoco.mjtIntegrator(arm.model.opt.integrator).name
    print(f"model {arm.name}: timestep {h * 1e3:g} ms, {integrator}, {steps} physics steps = "
          f"{ro.time[-1]:.2f} s simulated")
    print(f"realtime factor (rollout + verification, best of {args.repeat}): {rtf:.0f}x "
          f"(all: {', '.join(f'{r[0]:.0f}' for r in runs)})")
    print(f"  wall {ro.time[-1] / rtf * 1e3:.1f} ms = {ro.time[-1] / rtf / steps * 1e6:.1f} us per physics step")
    print(f"  interpolation {(t1 - t0) * 1e3:.1f} ms, feed-forward (mj_inverse) {(t2 - t1) * 1e3:.1f} ms, "
          f"bare mj_step loop {(t3 - t2) * 1e3:.1f} ms, distances + pose {(t4 - t3) * 1e3:.1f} ms")
    print(f"verification: ok={v.ok}; min link clearance {v.min_link_clearance * 1e3:.2f} mm "
          f"(link {v.min_link_clearance_link}, t = {v.min_link_clearance_time:.3f} s); contacts {v.contacts}; "
          f"path tracking {v.max_path_position_error * 1e3:.4f} mm / "
          f"{np.degrees(v.max_path_orientation_error):.4f} deg; vs x_d {v.max_position_error * 1e3:.4f} mm / "
          f"{np.degrees(v.max_orientation_error):.4f} deg")
    return 0


if __name__ == "__main__":
    raise SystemExit(run_main("bench_rollout.py", main))
