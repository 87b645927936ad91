"""The strategies, one module each, behind one registry that the CLI and the tests read.

Every solver is ``solve(problem, params=None, rng=None) -> Result``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from mjredund.errors import MjRedundError
from mjredund.solvers import ejm, ga, gpm, optimal
from mjredund.solvers.base import CLEARANCE_MODES, Problem, Result

Solver = Callable[..., Result]

# The paper's four strategies (SPEC §2).
SOLVERS: dict[str, Solver] = {
    "gpm-mxdc": gpm.solve_mxdc,
    "gpm-rpf": gpm.solve_rpf,
    "ejm": ejm.solve,
    "ga": ga.solve,
}
# Beyond the paper: the reference every method is scored against.
METHODS: dict[str, Solver] = {**SOLVERS, "optimal": optimal.solve}


def get_solver(name: str) -> Solver:
    """The solver registered as ``name``; ValueError listing the valid names otherwise."""
    try:
        return METHODS[name]
    except KeyError:
        raise MjRedundError(f"Unknown method '{name}'; valid: {', '.join(METHODS)}, all") from None


def solve(name: str, problem: Problem, params=None, rng: np.random.Generator | None = None) -> Result:
    return get_solver(name)(problem, params, rng)


__all__ = ["CLEARANCE_MODES", "METHODS", "SOLVERS", "Problem", "Result", "get_solver", "solve"]
