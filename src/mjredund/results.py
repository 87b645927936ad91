"""The result record of SPEC §5: figures recomputed by MuJoCo from the joint trajectory, never the solver's."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from mjredund.clearance import MujocoProbe
from mjredund.solvers.base import TOOL_CLEARANCE, Problem, Result
from mjredund.task import MAX_JOINT_STEP, pose_error

# mj_geomDistance and the closed form agree to ~1e-11; a solver that keeps exactly d0 must pass.
_CLEARANCE_SLACK = 1e-9  # [m]


def total_joint_displacement(q: np.ndarray) -> float:
    """Σ_k Σ_i |θ_i(k) − θ_i(k−1)| [rad] (eq. 22 summed over the path)."""
    return float(np.abs(np.diff(q, axis=0)).sum())


def reference_record(problem: Problem, result: Result, seed: int | None) -> dict[str, Any]:
    """The SPEC §5 keys for one method's references, each figure recomputed with MuJoCo."""
    arm = problem.arm
    q = np.asarray(result.q, dtype=float)
    figures = MujocoProbe(arm).evaluate(q)
    err = pose_error(figures["pose"], problem.references[: len(q)])
    later = err[1:]
    link = figures["links"][:, :-1]
    tool = figures["links"][1:, -1]
    record: dict[str, Any] = {
        "method": result.method,
        "model": str(arm.path),
        "clearance_mode": problem.clearance,
        "params": result.params,
        "seed": seed,
        "joint_references": q.tolist(),
        "steps_completed": len(q) - 1,
        "total_joint_displacement": total_joint_displacement(q),
        "max_position_error": float(np.abs(later[:, :2]).max()) if len(later) else 0.0,
        "max_orientation_error": float(np.abs(later[:, 2]).max()) if len(later) else 0.0,
        "min_ccp_clearance": float(figures["ccp"].min()),
        "min_link_clearance": float(link.min()),
        "min_link_clearance_step": int(np.unravel_index(np.argmin(link), link.shape)[0]),
        "min_tool_clearance": float(tool.min()) if len(tool) else float(figures["links"][0, -1]),
        "solve_time": result.solve_time,
        "step_times": np.asarray(result.step_times).tolist(),
        "iterations": np.asarray(result.iterations).tolist(),
    }
    failure = result.message if not result.success else _broken_requirement(problem, q, err, link, tool)
    record["success"] = failure is None
    record["message"] = "ok" if failure is None else failure
    return record


def _broken_requirement(problem: Problem, q, err, link, tool) -> str | None:
    """The first requirement the references break, named with its step, or None."""
    if len(q) != problem.steps + 1:
        return f"only {len(q) - 1} of {problem.steps} steps were solved"
    over = np.abs(err[1:]) > problem.tolerance
    if over.any():
        k = int(np.argmax(over.any(axis=1))) + 1
        e = err[k]
        return (f"step {k}: pose error ({e[0] * 1e3:.3f} mm, {e[1] * 1e3:.3f} mm, "
                f"{math.degrees(e[2]):.3f}°) exceeds ε_d")
    jumps = np.abs(np.diff(q, axis=0)).max(axis=1)
    if (jumps > MAX_JOINT_STEP).any():
        k = int(np.argmax(jumps > MAX_JOINT_STEP)) + 1
        return f"step {k}: a joint jumps {math.degrees(jumps[k - 1]):.1f}° (at most 10° between references)"
    need = 0.0 if problem.clearance == "ccp" else problem.d0
    bad = link < need - _CLEARANCE_SLACK if need > 0 else link <= 0
    if bad.any():
        k, i = (int(v) for v in np.argwhere(bad)[0])
        return (f"step {k}: link {i + 1} is {link[k, i] * 1e3:.2f} mm from the obstacle "
                f"(MuJoCo), {'needs > 0' if need == 0 else f'needs ≥ {need * 1e3:g} mm'}")
    if (tool < TOOL_CLEARANCE).any():
        k = int(np.argmax(tool < TOOL_CLEARANCE)) + 1
        return (f"step {k}: the tool is {-tool[k - 1] * 1e3:.2f} mm inside the obstacle "
                f"(at most {-TOOL_CLEARANCE * 1e3:g} mm)")
    return None


def write_json(path: str | Path, payload: Any) -> Path:
    """Write ``payload`` as JSON through a temporary file and a rename: never a half-written file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(payload, fh, indent=1)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
