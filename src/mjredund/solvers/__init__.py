"""The strategies, one module each, behind one registry that the command line, the sweeps and the tests read.

Every solver is ``solve(problem, params=None, rng=None) -> Result``; ``params`` is an instance of the
method's parameter dataclass (None: its defaults, the paper's values where the paper has them) and
``rng`` a ``numpy.random.Generator`` (used by stochastic methods only).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from mjredund.errors import MjRedundError
from mjredund.params import parse_text, specs
from mjredund.solvers import ejm, ga, gpm, mink_ik, optimal, pink_ik
from mjredund.solvers.base import Result
from mjredund.task import Problem

Solver = Callable[..., Result]


@dataclass(frozen=True)
class Method:
    """One registered method: its name, solve function, parameter dataclass and what the sweep, the
    command line and the tables need to know of it without knowing its name."""

    name: str
    solve: Solver
    params: type
    stochastic: bool = False  # draws from its random generator: each seed is its own case
    paper: bool = True  # one of the paper's strategies (not the optimum or a peer solver)
    scores_others: bool = False  # an optimum: every other method's gap is its total over this one's
    needs_redundancy: int | None = None  # the only r = n − m it is written for (None: any)
    planar_only: bool = False  # reads the planar arm's own obstacle and references (not a spatial arm's)

    def applies_to(self, redundancy: int) -> bool:
        """Whether the method can run on a task of ``redundancy`` r = n − m."""
        return self.needs_redundancy is None or redundancy == self.needs_redundancy

    def why_not(self, redundancy: int) -> str | None:
        """Why the method cannot run on a task of ``redundancy``, in words; None where it can."""
        if self.applies_to(redundancy):
            return None
        return f"{self.name} needs redundancy n − m = {self.needs_redundancy}, the task has {redundancy}"

    def make_params(self, overrides: Mapping[str, Any] | None = None):
        """The parameters with ``overrides`` applied (values already typed), validated."""
        overrides = dict(overrides or {})
        valid = specs(self.params)
        for key in overrides:
            if key not in valid:
                raise MjRedundError(f"unknown parameter '{key}' for {self.name}; valid: {', '.join(valid)}")
        return self.params(**overrides)

    def parse_params(self, items: Mapping[str, str]):
        """The parameters from command-line text ``{name: text}``, each typed by its field."""
        try:
            return self.make_params({k: parse_text(self.params, k, v) for k, v in items.items()})
        except MjRedundError as exc:
            raise type(exc)(f"{self.name}: {exc}") from None


METHODS: dict[str, Method] = {m.name: m for m in (
    Method("gpm-mxdc", gpm.solve_mxdc, gpm.MxdcParams),
    Method("gpm-rpf", gpm.solve_rpf, gpm.RpfParams),
    Method("ejm", ejm.solve, ejm.EjmParams),
    Method("ga", ga.solve, ga.GAParams, stochastic=True),
    # The optimum searches the closed-form self-motion curves, which exist for one degree of redundancy.
    Method("optimal", optimal.solve, optimal.OptimalParams, paper=False, scores_others=True, needs_redundancy=1),
    Method("mink", mink_ik.solve, mink_ik.MinkParams, paper=False),
    Method("pink", pink_ik.solve, pink_ik.PinkParams, paper=False),
)}


def get_method(name: str) -> Method:
    """The method registered as ``name``; MjRedundError listing the valid names otherwise."""
    try:
        return METHODS[name]
    except KeyError:
        raise MjRedundError(f"unknown method '{name}'; valid: {', '.join(METHODS)}, all") from None


def get_solver(name: str) -> Solver:
    """The solve function of method ``name``."""
    return get_method(name).solve


def make_params(name: str, overrides: Mapping[str, Any]):
    """The parameters of method ``name`` with typed ``overrides`` applied, validated."""
    return get_method(name).make_params(overrides)


def solve(name: str, problem: Problem, params=None, rng: np.random.Generator | None = None) -> Result:
    return get_method(name).solve(problem, params, rng)


__all__ = ["METHODS", "Method", "Problem", "Result", "get_method", "get_solver", "make_params", "solve"]
