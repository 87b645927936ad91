"""mjredund: redundancy resolution with obstacle avoidance for a planar arm, on MuJoCo."""

import ctypes.util
import hashlib
import os
from pathlib import Path

# MuJoCo picks its GL backend at import time, and `import mujoco` itself fails when the chosen
# backend's library is missing. Off-screen EGL is what works on a headless machine, so it is the
# default where libEGL exists; elsewhere only rendering fails, with a message saying why.
if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("EGL"):
    os.environ["MUJOCO_GL"] = "egl"



def _numba_cache_folder() -> None:
    # Numba's cache checks only a kernel's own source file, so a solver kernel that inlines
    # chain_kernels would keep stale code after chain_kernels changed. One cache folder per version of
    # the compiled sources makes every kernel recompile together. (An unwritable folder: numba falls
    # back to its usual places.)
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    here = Path(__file__).parent
    digest = hashlib.sha256()
    for source in sorted([here / "chain_kernels.py", here / "spatial_kernels.py", here / "obstacle_kernels.py",
                         *(here / "solvers").glob("*.py")]):
        digest.update(source.read_bytes())
    os.environ["NUMBA_CACHE_DIR"] = str(here / "__pycache__" / f"numba-{digest.hexdigest()[:16]}")


_numba_cache_folder()

from mjredund.errors import MjRedundError, ModelError, ParameterError  # noqa: E402

__all__ = ["Arm", "ModelError", "MjRedundError", "ParameterError", "load_arm"]


def __getattr__(name: str):
    # Arm and load_arm import MuJoCo; loaded on first use, so that the command line can report a
    # MuJoCo that cannot start (a GL backend it cannot load) in one line instead of a traceback.
    if name in ("Arm", "load_arm"):
        from mjredund import model

        return getattr(model, name)
    raise AttributeError(f"module 'mjredund' has no attribute {name!r}")
