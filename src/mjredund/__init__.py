"""mjredund: redundancy resolution with obstacle avoidance for a planar arm, on MuJoCo."""

import os

# MuJoCo picks its GL backend at import time; off-screen EGL is the only one that works on a
# headless machine, so default to it unless the user chose another (MUJOCO.md).
os.environ.setdefault("MUJOCO_GL", "egl")

from mjredund.errors import ModelError, MjRedundError, ParameterError  # noqa: E402
from mjredund.model import Arm, load_arm  # noqa: E402

__all__ = ["Arm", "ModelError", "MjRedundError", "ParameterError", "load_arm"]
