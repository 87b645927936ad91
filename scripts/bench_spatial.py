#!/usr/bin/env python
"""Spatial FK + Jacobian per call: the compiled kernel (spatial_kernels.jacobian_into) against one MuJoCo
``mj_kinematics`` + ``mj_comPos`` + ``mj_jacSite`` call on the same model, measured in the same run, on the
seven-joint test chain and the planar arm.

Both sides are timed in loops of many calls: the kernel inside a compiled loop (a call from Python costs
~1 µs of unboxing, more than the kernel), MuJoCo from a compiled loop through its C library, and, as
bench.py times it, from Python through its bindings. Each figure is the median over ``--repeats`` loops
after a warm-up loop. Prints the figures against the goals and asserts nothing.

    python scripts/bench_spatial.py [--model PATH ...] [--calls N] [--repeats N]
"""

import os

# One core, one thread: the goals are per core.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import ctypes  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mjredund  # noqa: E402

mjredund.setup_process()  # before MuJoCo and numba load: they read MUJOCO_GL and NUMBA_CACHE_DIR then

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from numba import njit  # noqa: E402

from mjredund import chain as chain_mod  # noqa: E402
from mjredund import spatial_kernels as sk  # noqa: E402
from mjredund.cli_support import run_main  # noqa: E402
from mjredund.errors import ParameterError  # noqa: E402
from mjredund.model import DEFAULT_MODEL  # noqa: E402
from mjredund.table import text_table  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from test_chain import SEVEN  # noqa: E402  (the seven-joint test chain, until real arms come)

KERNEL_GOAL = 1e-6  # [s] per FK + Jacobian call
RATIO_GOAL = 0.5  # of one MuJoCo call


@njit(cache=True)
def _kernel_loop(spatial, qs, work, calls):
    m = qs.shape[0]
    for k in range(calls):
        sk.jacobian_into(spatial, qs[k % m], work)


def _mujoco_library():
    """MuJoCo's C functions, from the library the bindings loaded, or None where it cannot be found."""
    here = Path(mujoco.__file__).parent
    found = sorted(here.glob("libmujoco.so*")) + sorted(here.glob("libmujoco*.dylib"))
    if not found:
        return None
    lib = ctypes.CDLL(str(found[0]))
    pointer = ctypes.c_uint64  # mjModel*, mjData*, mjtNum*: passed as addresses, the same on x86-64 and arm64
    for name, args in (("mj_kinematics", 2), ("mj_comPos", 2), ("mj_jacSite", 4)):
        getattr(lib, name).argtypes = [pointer] * args + ([ctypes.c_int] if name == "mj_jacSite" else [])
        getattr(lib, name).restype = None
    return lib


def _mujoco_loop(lib):
    """A compiled loop of MuJoCo calls; not cached, since numba does not cache calls to a ctypes library."""
    kinematics, com_pos, jac_site = lib.mj_kinematics, lib.mj_comPos, lib.mj_jacSite

    @njit
    def loop(model, data, qpos, adr, qs, jacp, jacr, site, calls):
        m = qs.shape[0]
        for k in range(calls):
            for i in range(adr.shape[0]):
                qpos[adr[i]] = qs[k % m, i]
            kinematics(model, data)
            com_pos(model, data)
            jac_site(model, data, jacp.ctypes.data, jacr.ctypes.data, site)

    return loop


def median_per_call(fn, calls: int, repeats: int) -> float:
    """Median over ``repeats`` of the wall time of ``fn()`` divided by ``calls`` [s], after one warm-up."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) / calls)
    return float(np.median(times))


def bench_chain(xml: str, calls: int, repeats: int, mj_loop) -> dict:
    """ns per call of the kernel and of MuJoCo on the chain to site 'ee' of ``xml``."""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    chain = chain_mod.read_chain(model)
    spatial = sk.spatial_chain(chain)
    work = sk.spatial_work(spatial)
    qs = np.random.default_rng(0).uniform(-np.pi, np.pi, (1024, chain.n))
    out = {"n": chain.n,
           "kernel": median_per_call(lambda: _kernel_loop(spatial, qs, work, calls), calls, repeats)}
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    site = chain.tool_site_id
    mj_calls = max(1, calls // 10)  # each MuJoCo call is ~10× longer: about as long a loop

    def python_loop():
        for _ in range(mj_calls):
            mujoco.mj_kinematics(model, data)
            mujoco.mj_comPos(model, data)
            mujoco.mj_jacSite(model, data, jacp, jacr, site)

    out["mujoco_python"] = median_per_call(python_loop, mj_calls, repeats)
    if mj_loop is not None:
        adr = np.asarray(chain.qpos_adr, np.int64)
        out["mujoco_c"] = median_per_call(lambda: mj_loop(model._address, data._address, data.qpos, adr, qs, jacp,
                                                          jacr, site, mj_calls), mj_calls, repeats)
    return out


def verdict(ok: bool) -> str:
    return "yes" if ok else "NO"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--model", action="append", default=[], help="also time this MJCF's chain to site 'ee'")
    p.add_argument("--calls", type=int, default=20_000, help="kernel calls per timed loop")
    p.add_argument("--repeats", type=int, default=30)
    args = p.parse_args(argv)
    if not (10 <= args.calls <= 10_000_000 and 1 <= args.repeats <= 1000):
        raise ParameterError(f"--calls must be in [10, 10000000] and --repeats in [1, 1000], they are {args.calls} "
                             f"and {args.repeats}")
    chains = {"seven": SEVEN, "planar4r": DEFAULT_MODEL.read_text()}
    chains.update({Path(m).stem: Path(m).read_text() for m in args.model})
    t0 = time.perf_counter()
    lib = _mujoco_library()
    mj_loop = None if lib is None else _mujoco_loop(lib)
    figures = {name: bench_chain(xml, args.calls, args.repeats, mj_loop) for name, xml in chains.items()}
    # The unit is MuJoCo from C where it can be called so: the bindings' overhead is no part of MuJoCo's work.
    unit = "mujoco_c" if lib is not None else "mujoco_python"
    rows = []
    for name, f in figures.items():
        ratio = f["kernel"] / f[unit]
        rows.append([name, f["n"], round(f["kernel"] * 1e9), round(f["mujoco_c"] * 1e9) if "mujoco_c" in f else "-",
                     round(f["mujoco_python"] * 1e9), f"{ratio:.2f}", verdict(f["kernel"] <= KERNEL_GOAL),
                     verdict(ratio <= RATIO_GOAL)])
    print(f"FK + Jacobian per call [ns], median of {args.repeats} loops ({args.calls} kernel calls, "
          f"{max(1, args.calls // 10)} MuJoCo calls each); load average {os.getloadavg()[0]:.2f} "
          f"on {os.cpu_count()} cores")
    print(text_table(["chain", "joints", "kernel", "MuJoCo C", "MuJoCo Python", "ratio", "≤ 1 µs", "≤ 0.5×"], rows))
    print("MuJoCo: one mj_kinematics + mj_comPos + mj_jacSite call, from a compiled loop through its C library "
          "(C) and through the Python bindings (Python); the ratio is the kernel's over MuJoCo "
          f"{'C' if unit == 'mujoco_c' else 'Python (its C library was not found)'}.")
    print(f"bench wall time {time.perf_counter() - t0:.1f} s (compiling the MuJoCo loop included)")
    return 0


if __name__ == "__main__":
    sys.exit(run_main("bench_spatial.py", main))
