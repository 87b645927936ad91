"""GPM-MXDC's ψ schedule: the paper's ramp ψ_max·k/n_g against a constant ψ_max."""

from __future__ import annotations

import numpy as np
import pytest

from mjredund.errors import ParameterError
from mjredund.solvers import gpm, make_params
from mjredund.task import Problem


def _gain(monkeypatch, problem: Problem, params: gpm.MxdcParams):
    """The gain ψ(k) that solve_mxdc hands to the GPM walk."""
    seen = {}

    def capture(problem, criterion, gain, *rest):
        seen["gain"] = gain

    monkeypatch.setattr(gpm, "solve_gpm", capture)
    gpm.solve_mxdc(problem, params)
    return seen["gain"]


def test_ramp_is_the_default_and_grows_with_k(arm, monkeypatch):
    problem = Problem(arm)
    assert gpm.MxdcParams().psi_schedule == "ramp"
    gain = _gain(monkeypatch, problem, gpm.MxdcParams(psi_max=0.3))
    for k in (1, 30, problem.steps):
        assert gain(k) == pytest.approx(0.3 * k / problem.steps)


def test_constant_is_psi_max_at_every_step(arm, monkeypatch):
    problem = Problem(arm)
    gain = _gain(monkeypatch, problem, gpm.MxdcParams(psi_max=0.3, psi_schedule="constant"))
    assert [gain(k) for k in (1, 30, problem.steps)] == [0.3] * 3


def test_constant_schedule_changes_the_path(arm):
    problem = Problem(arm)
    ramp = gpm.solve_mxdc(problem)
    const = gpm.solve_mxdc(problem, make_params("gpm-mxdc", {"psi_schedule": "constant"}))
    assert ramp.success and const.success
    assert not np.array_equal(ramp.q, const.q)
    assert const.params["psi_schedule"] == "constant"


def test_unknown_schedule_is_refused():
    with pytest.raises(ParameterError, match="psi_schedule"):
        gpm.MxdcParams(psi_schedule="linear")
