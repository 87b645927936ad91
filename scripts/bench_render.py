"""Rendering benchmark: frames per second at 640×480 and the wall time of one method's video.

Solves the contour with one method, simulates it (``simulate.rollout``), then measures
(1) the bare renderer, (2) complete frames (scene, markers, text overlay), (3) ``render_rollout``
writing the whole video, encoding included. Leaves the video and a still frame in ``--out``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import mjredund

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

from mjredund import render, simulate  # noqa: E402
from mjredund.cli_support import check_output_dir, run_main  # noqa: E402
from mjredund.errors import ParameterError  # noqa: E402
from mjredund.model import load_arm  # noqa: E402
from mjredund.solvers import get_solver  # noqa: E402
from mjredund.task import Problem  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--method", default="gpm-rpf", help="solver whose motion is rendered")
    parser.add_argument("--frames", type=int, default=120, help="frames per timing loop")
    parser.add_argument("--out", type=Path, default=Path("/tmp/mjredund-bench"))
    args = parser.parse_args(argv)
    if not 1 <= args.frames <= 10_000:
        raise ParameterError(f"--frames must be a whole number in [1, 10000], it is {args.frames}")
    check_output_dir(args.out, "--out")
    import mujoco  # after setup_process, which chooses MUJOCO_GL before MuJoCo reads it

    render.check_gl()

    arm = load_arm()
    result = get_solver(args.method)(Problem(arm))
    roll = simulate.rollout(arm, result.q)
    size = render.DEFAULT_SIZE
    print(f"{args.method}: {len(result.q) - 1} steps, {roll.time[-1]:.2f} s of motion, "
          f"{len(roll.time)} physics samples")

    with mujoco.Renderer(arm.model, size[1], size[0]) as renderer:
        data = arm.make_data(roll.qpos[0])
        renderer.update_scene(data, render.CAMERA)
        renderer.render()
        start = time.perf_counter()
        for _ in range(args.frames):
            renderer.update_scene(data, render.CAMERA)
            renderer.render()
        bare = args.frames / (time.perf_counter() - start)
    full = render.frame_rate(arm, roll, frames=args.frames, size=size)

    print(f"bare renderer  {size[0]}x{size[1]}: {bare:6.1f} frames/s")
    print(f"complete frame {size[0]}x{size[1]}: {full:6.1f} frames/s (markers + overlay; goal ≥ 60)")

    video = args.out / f"{args.method}.mp4"
    start = time.perf_counter()
    render.render_rollout(arm, roll, video, label=args.method)
    wall = time.perf_counter() - start
    n_frames = int(np.floor(float(roll.time[-1]) * render.DEFAULT_FPS + 1e-9)) + 1
    print(f"video {video}: {n_frames} frames for {roll.time[-1]:.1f} s, written in {wall:.2f} s "
          f"(goal < 5 s), {video.stat().st_size / 1e6:.2f} MB")
    still = args.out / f"{args.method}_frame.png"
    Image.fromarray(render.frame_at(arm, roll, 0.6 * float(roll.time[-1]), label=args.method)).save(still)
    print(f"still frame {still}")
    return 0


if __name__ == "__main__":
    sys.exit(run_main("bench_render.py", main))
