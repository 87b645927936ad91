"""A test-only method that reports the process it runs in (``--plugin process_hooks``): it raises, and its
error row carries, between the markers, what MuJoCo and numba read when they loaded there."""

from __future__ import annotations

import json
import os

from mjredund import solvers

MARK = "@@"


def _environment(problem, params=None, rng=None):
    import mujoco
    import numba

    seen = {"MUJOCO_GL": os.environ.get("MUJOCO_GL"), "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR"),
            "numba_cache": numba.config.CACHE_DIR, "gl": mujoco.GLContext.__module__.rsplit(".", 1)[-1]}
    raise RuntimeError(f"{MARK}{json.dumps(seen)}{MARK}")


solvers.METHODS["test-environment"] = solvers.Method("test-environment", _environment, None, paper=False)
