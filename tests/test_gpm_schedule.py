"""GPM-MXDC's ψ schedule: the paper's ramp ψ_max·k/n_g against a constant ψ_max."""

from __future__ import annotations

import numpy as np
import pytest

from mjredund.errors import ParameterError
from mjredund.solvers import gpm, make_params
from mjredund.task import Problem


def _z_ratio(params: gpm.MxdcParams, problem: Problem, k: int) -> float:
    """z at step k over z at step n_g, on the same distances and gradient."""
    d, grad = [0.02, 0.03], [[0.1, -0.2, 0.3, 0.05], [-0.1, 0.4, 0.0, 0.2]]
    z = gpm.mxdc(params, problem)
    return float(np.linalg.norm(z(d, grad, k)) / np.linalg.norm(z(d, grad, problem.steps)))


def test_ramp_is_the_default_and_grows_with_k(arm):
    problem = Problem(arm)
    assert gpm.MxdcParams().psi_schedule == "ramp"
    assert _z_ratio(gpm.MxdcParams(), problem, 30) == pytest.approx(30 / problem.steps)


def test_constant_is_psi_max_at_every_step(arm):
    problem = Problem(arm)
    params = gpm.MxdcParams(psi_schedule="constant")
    for k in (1, 30, problem.steps):
        assert _z_ratio(params, problem, k) == pytest.approx(1.0)
    # At k = n_g both schedules give ψ_max.
    d, grad = [0.02], [[0.1, -0.2, 0.3, 0.05]]
    assert gpm.mxdc(params, problem)(d, grad, problem.steps) == gpm.mxdc(gpm.MxdcParams(), problem)(
        d, grad, problem.steps)


def test_constant_schedule_changes_the_path(arm):
    problem = Problem(arm)
    ramp = gpm.solve_mxdc(problem)
    const = gpm.solve_mxdc(problem, make_params("gpm-mxdc", {"psi_schedule": "constant"}))
    assert ramp.success and const.success
    assert not np.array_equal(ramp.q, const.q)


def test_unknown_schedule_is_refused():
    with pytest.raises(ParameterError, match="psi_schedule"):
        gpm.MxdcParams(psi_schedule="linear")
