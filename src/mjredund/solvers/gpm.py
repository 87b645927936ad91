"""Placeholder: being written in this session (see the issue); replaced before commit."""

from mjredund.solvers.base import Problem, Result


def _todo(problem: Problem, params=None, rng=None) -> Result:
    raise NotImplementedError("gpm is not written yet")


solve = solve_mxdc = solve_rpf = _todo
