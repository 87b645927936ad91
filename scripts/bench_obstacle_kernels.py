#!/usr/bin/env python
"""Six link capsules against three obstacles, with normals: the compiled kernel
(obstacle_kernels.capsule_distances_into) against MuJoCo's ``mj_geomDistance`` for the same 18 pairs,
measured in the same run, on two scenes: a post (cylinder), a ball (sphere) and the table (half-space);
and the post, a crate (box) and the table.

The capsules are the six links of a random walk from the table (fixed lengths and radius, random
directions), ``--placements`` of them, the loops going round them in turn. The kernel is timed inside a
compiled loop; MuJoCo from a compiled loop through its C library (each call writes the links' poses into
``geom_xpos``/``geom_xmat``, then makes the 18 calls with ``fromto``, the normals' witness points) and,
as bench.py times it, from Python through its bindings. Each figure is the median over ``--repeats``
loops after a warm-up loop, per 18 pairs. The point kernel (distance, gradient and Hessian) is timed too, at
the links' far ends. Prints the figures against the goal and asserts nothing.

    python scripts/bench_obstacle_kernels.py [--calls N] [--repeats N] [--placements N]
"""

import os

# One core, one thread: the goals are per core.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import ctypes  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import mjredund  # noqa: E402

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from bench_spatial import _mujoco_library, median_per_call, verdict  # noqa: E402  (scripts/ is on the path)
from numba import njit  # noqa: E402

from mjredund import obstacle_kernels as okern  # noqa: E402
from mjredund import obstacles as ob  # noqa: E402
from mjredund.cli_support import run_main  # noqa: E402
from mjredund.errors import ParameterError  # noqa: E402
from mjredund.table import text_table  # noqa: E402

GOAL = 2e-6  # [s] per 6 capsules × 3 obstacles with normals
LINKS = 6
LENGTHS = (0.25, 0.3, 0.25, 0.2, 0.15, 0.1)  # [m] the links' segments
RADIUS = 0.04  # [m]
_DISTMAX = 10.0  # [m] beyond every pair here, so that MuJoCo computes each distance rather than a bound

_SCENE_XML = """
<mujoco>
  <worldbody>
    <geom name="table" type="plane" size="1 1 0.01"/>
    <geom name="post" type="cylinder" size="0.05 0.3" pos="0.35 0.1 0.3"/>
    <geom name="ball" type="sphere" size="0.08" pos="-0.25 0.3 0.45"/>
    <geom name="crate" type="box" size="0.1 0.08 0.06" pos="-0.25 0.3 0.45" euler="0 0 0.4"/>
    {links}
  </worldbody>
</mujoco>
"""
SCENES = {"post, ball, table": ("post", "ball", "table"), "post, crate, table": ("post", "crate", "table")}


@njit(cache=True)
def _kernel_loop(obstacles, segments, radii, out, calls):
    m = segments.shape[0]
    for k in range(calls):
        okern.capsule_distances_into(obstacles, segments[k % m], radii, out)


@njit(cache=True)
def _point_loop(obstacles, points, out, calls):
    m = points.shape[0]
    for k in range(calls):
        okern.point_distances_into(obstacles, points[k % m], out)


def _mujoco_loop(lib):
    """A compiled loop of MuJoCo calls; not cached, since numba does not cache calls to a ctypes library."""
    distance = lib.mj_geomDistance

    @njit
    def loop(model, data, xpos, xmat, link_pos, link_mat, link_ids, obstacle_ids, fromto, calls):
        m = link_pos.shape[0]
        for k in range(calls):
            c = k % m
            for i in range(link_ids.shape[0]):
                xpos[link_ids[i]] = link_pos[c, i]
                xmat[link_ids[i]] = link_mat[c, i]
            for j in range(obstacle_ids.shape[0]):
                for i in range(link_ids.shape[0]):
                    distance(model, data, obstacle_ids[j], link_ids[i], _DISTMAX, fromto.ctypes.data)

    return loop


def placements(count: int, seed: int = 0) -> np.ndarray:
    """``count`` placements of the six links (count, 6, 2, 3) [m]: a walk from (0, 0, 0.05), each link of
    its length along a random direction, upwards more often than not."""
    rng = np.random.default_rng(seed)
    out = np.empty((count, LINKS, 2, 3))
    for c in range(count):
        p = np.array([0.0, 0.0, 0.05])
        for i, length in enumerate(LENGTHS):
            u = rng.normal(size=3) + [0.0, 0.0, 0.5]
            q = p + length * u / np.linalg.norm(u)
            out[c, i] = p, q
            p = q
    return out


def _frames(segments: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The capsule geoms' centres (..., 3) [m] and rotations, row-major (..., 9), z along each segment."""
    a, b = segments[..., 0, :], segments[..., 1, :]
    z = (b - a) / np.linalg.norm(b - a, axis=-1, keepdims=True)
    helper = np.where(np.abs(z[..., :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=-1, keepdims=True)
    rot = np.stack([x, np.cross(z, x), z], axis=-1)
    return (a + b) / 2, rot.reshape(rot.shape[:-2] + (9,))


def bench_scene(names, segments, calls: int, repeats: int, mj_loop) -> dict:
    links = "\n    ".join(f'<geom name="link{i}" type="capsule" size="{RADIUS} {length / 2}"/>'
                           for i, length in enumerate(LENGTHS))
    model = mujoco.MjModel.from_xml_string(_SCENE_XML.format(links=links))
    data = mujoco.MjData(model)
    obstacles = ob.read_obstacles(model, data, names)
    kernel_set = okern.obstacle_set(obstacles)
    radii = np.full(LINKS, RADIUS)
    out = okern.capsule_distances(kernel_set, LINKS)
    figures = {"kernel": median_per_call(lambda: _kernel_loop(kernel_set, segments, radii, out, calls), calls,
                                         repeats)}
    # The links' far ends as control points: what a second-order row needs, with no MuJoCo counterpart.
    points = np.ascontiguousarray(segments[:, :, 1])
    point_out = okern.point_distances(kernel_set, LINKS)
    figures["points"] = median_per_call(lambda: _point_loop(kernel_set, points, point_out, calls), calls, repeats)

    link_ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"link{i}") for i in range(LINKS)])
    obstacle_ids = np.array([o.geom_id for o in obstacles])
    link_pos, link_mat = _frames(segments)
    fromto = np.zeros(6)
    mj_calls = max(1, calls // 10)  # MuJoCo is slower: about as long a loop

    def place(c: int) -> None:
        data.geom_xpos[link_ids], data.geom_xmat[link_ids] = link_pos[c], link_mat[c]

    def python_loop():
        for k in range(mj_calls):
            place(k % len(segments))
            for g in obstacle_ids:
                for link in link_ids:
                    mujoco.mj_geomDistance(model, data, g, link, _DISTMAX, fromto)

    figures["mujoco_python"] = median_per_call(python_loop, mj_calls, repeats)
    if mj_loop is not None:
        figures["mujoco_c"] = median_per_call(
            lambda: mj_loop(model._address, data._address, data.geom_xpos, data.geom_xmat, link_pos, link_mat,
                            link_ids, obstacle_ids, fromto, mj_calls), mj_calls, repeats)

    # That both compute the same thing: the separated pairs' distances, over every placement.
    worst = 0.0
    for c in range(len(segments)):
        place(c)
        okern.capsule_distances_into(kernel_set, segments[c], radii, out)
        for j, g in enumerate(obstacle_ids):
            for i, link in enumerate(link_ids):
                theirs = mujoco.mj_geomDistance(model, data, g, link, _DISTMAX, None)
                if out.d[i, j] > 0:
                    worst = max(worst, abs(theirs - out.d[i, j]))
    figures["agreement"] = worst
    return figures


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--calls", type=int, default=20_000, help="kernel calls (of 18 pairs) per timed loop")
    p.add_argument("--repeats", type=int, default=30)
    p.add_argument("--placements", type=int, default=256, help="placements of the six links")
    args = p.parse_args(argv)
    if not (10 <= args.calls <= 10_000_000 and 1 <= args.repeats <= 1000 and 1 <= args.placements <= 100_000):
        raise ParameterError(f"--calls must be in [10, 10000000], --repeats in [1, 1000] and --placements in "
                             f"[1, 100000]; they are {args.calls}, {args.repeats} and {args.placements}")
    t0 = time.perf_counter()
    lib = _mujoco_library()
    mj_loop = None
    if lib is not None:
        lib.mj_geomDistance.argtypes = [ctypes.c_uint64, ctypes.c_uint64, ctypes.c_int, ctypes.c_int,
                                        ctypes.c_double, ctypes.c_uint64]
        lib.mj_geomDistance.restype = ctypes.c_double
        mj_loop = _mujoco_loop(lib)
    segments = placements(args.placements)
    figures = {name: bench_scene(names, segments, args.calls, args.repeats, mj_loop)
               for name, names in SCENES.items()}
    # The unit is MuJoCo from C where it can be called so: the bindings' overhead is no part of MuJoCo's work.
    unit = "mujoco_c" if lib is not None else "mujoco_python"
    rows = []
    for name, f in figures.items():
        rows.append([name, round(f["kernel"] * 1e9), round(f["mujoco_c"] * 1e9) if "mujoco_c" in f else "-",
                     round(f["mujoco_python"] * 1e9), f"{f['kernel'] / f[unit]:.3f}", verdict(f["kernel"] <= GOAL),
                     f"{f['agreement']:.1e}", round(f["points"] * 1e9)])
    print(f"6 capsules × 3 obstacles with normals, per call [ns], median of {args.repeats} loops ({args.calls} "
          f"kernel calls, {max(1, args.calls // 10)} MuJoCo calls each, {args.placements} placements); load "
          f"average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    print(text_table(["obstacles", "kernel", "MuJoCo C", "MuJoCo Python", "ratio", "≤ 2 µs", "max |Δd| [m]",
                      "6 points"], rows))
    print("MuJoCo: 18 mj_geomDistance calls with fromto, from a compiled loop through its C library (C, with "
          "the links' poses written in) and through the Python bindings (Python); the ratio is the kernel's over "
          f"MuJoCo {'C' if unit == 'mujoco_c' else 'Python (its C library was not found)'}; max |Δd|: kernel "
          "against MuJoCo over the separated pairs of every placement; 6 points: point_distances_into at the links' "
          "far ends, distance, gradient and Hessian, 18 pairs.")
    print(f"bench wall time {time.perf_counter() - t0:.1f} s (compiling the MuJoCo loop included)")
    return 0


if __name__ == "__main__":
    sys.exit(run_main("bench_obstacle_kernels.py", main))
