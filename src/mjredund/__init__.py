"""mjredund: redundancy resolution with obstacle avoidance for a planar arm, on MuJoCo.

Importing it changes nothing in the process: :func:`setup_process` (:mod:`mjredund.process`) chooses
MuJoCo's GL backend and numba's cache folder, as the command line does, when called before MuJoCo and
numba load.
"""

from mjredund.errors import MjRedundError, ModelError, ParameterError
from mjredund.process import setup_process

__all__ = ["Arm", "ModelError", "MjRedundError", "ParameterError", "load_arm", "setup_process"]


def __getattr__(name: str):
    # Arm and load_arm import MuJoCo; loaded on first use, so that the command line can report a
    # MuJoCo that cannot start (a GL backend it cannot load) in one line instead of a traceback.
    if name in ("Arm", "load_arm"):
        from mjredund import model

        return getattr(model, name)
    raise AttributeError(f"module 'mjredund' has no attribute {name!r}")
