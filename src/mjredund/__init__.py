"""mjredund: redundancy resolution with obstacle avoidance for a planar arm, on MuJoCo."""

import ctypes.util
import os

# MuJoCo picks its GL backend at import time, and `import mujoco` itself fails when the chosen
# backend's library is missing. Off-screen EGL is what works on a headless machine, so it is the
# default where libEGL exists; elsewhere only rendering fails, with a message saying why.
if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("EGL"):
    os.environ["MUJOCO_GL"] = "egl"

from mjredund.errors import MjRedundError, ModelError, ParameterError  # noqa: E402

__all__ = ["Arm", "ModelError", "MjRedundError", "ParameterError", "load_arm"]


def __getattr__(name: str):
    # Arm and load_arm import MuJoCo; loaded on first use, so that the command line can report a
    # MuJoCo that cannot start (a GL backend it cannot load) in one line instead of a traceback.
    if name in ("Arm", "load_arm"):
        from mjredund import model

        return getattr(model, name)
    raise AttributeError(f"module 'mjredund' has no attribute {name!r}")
