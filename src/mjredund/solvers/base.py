"""What every strategy shares: the problem, the result, the clearance criterion and the step walk."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mjredund import clearance, kinematics
from mjredund.errors import ParameterError
from mjredund.model import Arm
from mjredund.task import CLEARANCE_MODES, MAX_JOINT_STEP, TOLERANCE, pose_error, references, within_tolerance

CCP_D0 = 0.015  # [m] paper's d0, CCP to obstacle surface (ccp mode)
LINK_D0 = 0.010  # [m] surface clearance of links 1..n-1 (links mode; SPEC §3)
# The tool rides on the contour by design; its capsule may dip this far into the obstacle (SPEC §3).
TOOL_CLEARANCE = -0.5e-3  # [m]


@dataclass(frozen=True, eq=False)
class Problem:
    """One contour task on one arm in one clearance mode."""

    arm: Arm
    clearance: str = "ccp"
    references: np.ndarray = field(default=None)  # (n_g + 1, 3); default: eq. 25 from the model
    tolerance: np.ndarray = field(default_factory=lambda: TOLERANCE.copy())

    def __post_init__(self):
        if self.clearance not in CLEARANCE_MODES:
            raise ParameterError(f"clearance mode must be one of {', '.join(CLEARANCE_MODES)}, "
                                 f"not '{self.clearance}'")
        if self.references is None:
            object.__setattr__(self, "references", references(self.arm))

    @property
    def steps(self) -> int:
        return len(self.references) - 1

    @property
    def d0(self) -> float:
        """The clearance each guarded distance must keep [m]."""
        return CCP_D0 if self.clearance == "ccp" else LINK_D0

    def distances(self, q: np.ndarray) -> np.ndarray:
        """The guarded distances ``(..., g)`` [m]: CCPs (ccp mode) or links 1..n-1 (links mode)."""
        if self.clearance == "ccp":
            return clearance.ccp_distances(self.arm, q)
        return clearance.link_distances(self.arm, q)[..., :-1]

    def distance_gradient(self, q: np.ndarray) -> np.ndarray:
        """∂distances/∂q, ``(..., g, n)``."""
        if self.clearance == "ccp":
            return clearance.ccp_distance_gradient(self.arm, q)
        return clearance.link_distance_gradient(self.arm, q)[..., :-1, :]

    def pose_error(self, q: np.ndarray, k: int) -> np.ndarray:
        """Tool pose error at configuration(s) ``q`` against reference ``k``, ``(..., 3)``."""
        return pose_error(kinematics.tool_pose(self.arm, q), self.references[k])


@dataclass(frozen=True, eq=False)
class Result:
    """What a solver returns. On failure ``q`` holds the steps reached, k = 0 … failed_step − 1."""

    method: str
    q: np.ndarray  # (k + 1, n) [rad], k = 0 first
    success: bool
    message: str
    iterations: np.ndarray  # (steps done,) inner iterations (GA: generations) per step
    step_times: np.ndarray  # (steps done,) [s]
    params: dict[str, Any]
    failed_step: int | None = None

    @property
    def solve_time(self) -> float:
        return float(np.sum(self.step_times))


@dataclass(frozen=True)
class StepOutcome:
    """One step's answer from a strategy: the configuration, its iterations, and why it failed."""

    q: np.ndarray
    iterations: int
    failure: str | None = None


StepFn = Callable[[int, np.ndarray], StepOutcome]


def walk(problem: Problem, method: str, params: dict[str, Any], step: StepFn) -> Result:
    """Walk the references k = 1 … n_g with ``step(k, q_prev)``, timing each step.

    A step fails when the strategy says so, when it misses ε_d, or when a joint would jump more than
    MAX_JOINT_STEP; the walk then stops there and the result names the step and the reason.
    """
    arm = problem.arm
    qs = [arm.home.astype(float).copy()]
    iters: list[int] = []
    times: list[float] = []
    for k in range(1, problem.steps + 1):
        t0 = time.perf_counter()
        out = step(k, qs[-1])
        times.append(time.perf_counter() - t0)
        iters.append(out.iterations)
        failure = out.failure
        if failure is None:
            err = problem.pose_error(out.q, k)
            if not within_tolerance(err, problem.tolerance):
                failure = (f"pose error ({err[0] * 1e3:.3f} mm, {err[1] * 1e3:.3f} mm, "
                           f"{math.degrees(err[2]):.3f}°) exceeds ε_d")
        if failure is None:
            jump = float(np.max(np.abs(out.q - qs[-1])))
            if jump > MAX_JOINT_STEP:
                failure = (f"a joint would jump {math.degrees(jump):.1f}° "
                           f"(at most {math.degrees(MAX_JOINT_STEP):g}° between references)")
        if failure is not None:
            return Result(method, np.array(qs), False, f"step {k}: {failure}", np.array(iters),
                          np.array(times), params, failed_step=k)
        qs.append(np.asarray(out.q, dtype=float).copy())
    return Result(method, np.array(qs), True, "ok", np.array(iters), np.array(times), params)


def check_positive(name: str, value: float, unit: str = "") -> None:
    """Raise ParameterError unless ``value`` is a finite number > 0."""
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
        raise ParameterError(f"`{name}` must be a positive number{unit}, it is {value!r}")
