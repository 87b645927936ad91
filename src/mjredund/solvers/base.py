"""What every strategy shares: the result type and the walk along the references."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from mjredund.failures import Failure, FailureKind, step_prefix
from mjredund.task import Problem


@dataclass(frozen=True, eq=False)
class Result:
    """What a solver returns. On failure ``q`` holds the steps reached, k = 0 … failed_step − 1, and
    ``failure_kind`` says what broke (None on success)."""

    method: str
    q: np.ndarray  # (k + 1, n) [rad], k = 0 first
    success: bool
    message: str
    iterations: np.ndarray  # (steps done,) inner iterations (GA: generations) per step
    step_times: np.ndarray  # (steps done,) [s]
    params: dict[str, Any]
    failed_step: int | None = None
    failure_kind: FailureKind | None = None

    @property
    def solve_time(self) -> float:
        return float(np.sum(self.step_times))


@dataclass(frozen=True)
class StepOutcome:
    """One step's answer from a strategy: the configuration, its iterations, and why it failed."""

    q: np.ndarray
    iterations: int
    failure: Failure | None = None  # its sentence does not name the step: the walk does


StepFn = Callable[[int, np.ndarray], StepOutcome]


def walk(problem: Problem, method: str, params: dict[str, Any], step: StepFn) -> Result:
    """Walk the references k = 1 … n_g with ``step(k, q_prev)``, timing each step.

    A step fails when the strategy says so or when its configuration breaks the task's requirement
    (:meth:`~mjredund.task.Problem.first_violation`: ε_d, the 10° rule, joint ranges, clearance); the
    walk then stops there and the result names the step and the reason. Only ``step`` is timed.
    """
    qs = [problem.arm.home.astype(float).copy()]
    iters: list[int] = []
    times: list[float] = []
    for k in range(1, problem.steps + 1):
        t0 = time.perf_counter()
        out = step(k, qs[-1])
        times.append(time.perf_counter() - t0)
        iters.append(out.iterations)
        q = np.asarray(out.q, dtype=float)
        if out.failure is not None:
            failure = out.failure.prefixed(step_prefix(k))
        else:
            broken = problem.first_violation(np.stack([qs[-1], q]), first_step=k, partial=True)
            failure = None if broken is None else Failure(broken.kind, broken.message)
        if failure is not None:
            return Result(method, np.array(qs), False, failure.text, np.array(iters), np.array(times), params,
                          failed_step=k, failure_kind=failure.kind)
        qs.append(q.copy())
    return Result(method, np.array(qs), True, "ok", np.array(iters), np.array(times), params)
