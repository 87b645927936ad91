"""The strategies, one module each, behind one registry that the CLI and the tests read.

Every solver is ``solve(problem, params=None, rng=None) -> Result``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from mjredund.errors import MjRedundError, ParameterError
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


# Each method's parameter dataclass; its defaults are the paper's values where the paper has them.
PARAMS: dict[str, type] = {
    "gpm-mxdc": gpm.MxdcParams,
    "gpm-rpf": gpm.RpfParams,
    "ejm": ejm.EjmParams,
    "ga": ga.GAParams,
    "optimal": optimal.OptimalParams,
}


def make_params(name: str, overrides: Mapping[str, Any]):
    """The parameters of method ``name`` with ``overrides`` applied, validated by the dataclass."""
    get_solver(name)
    cls = PARAMS[name]
    valid = [f.name for f in dataclasses.fields(cls)]
    for key in overrides:
        if key not in valid:
            raise ParameterError(f"unknown parameter '{key}' for {name}; valid: {', '.join(valid)}")
    try:
        return cls(**overrides)
    except TypeError as exc:  # a value of the wrong kind, caught before __post_init__ could say it better
        raise ParameterError(f"bad parameter for {name}: {exc}") from None


def get_solver(name: str) -> Solver:
    """The solver registered as ``name``; ValueError listing the valid names otherwise."""
    try:
        return METHODS[name]
    except KeyError:
        raise MjRedundError(f"Unknown method '{name}'; valid: {', '.join(METHODS)}, all") from None


def solve(name: str, problem: Problem, params=None, rng: np.random.Generator | None = None) -> Result:
    return get_solver(name)(problem, params, rng)


__all__ = ["CLEARANCE_MODES", "METHODS", "PARAMS", "SOLVERS", "Problem", "Result", "get_solver", "make_params",
           "solve"]
