"""GPM (eq. 8) with MXDC and RPF: pseudoinverse limit, criterion gradients and sign, the seed task, params."""

from __future__ import annotations

import numpy as np
import pytest

from mjredund import kinematics
from mjredund.clearance import MujocoProbe
from mjredund.paper import PAPER_TOTALS
from mjredund.solvers import gpm
from mjredund.task import TOLERANCE, Problem, wrap_angle

SOLVE = {"gpm-mxdc": gpm.solve_mxdc, "gpm-rpf": gpm.solve_rpf}


def pinv_walk(problem, tol=1e-6, max_iterations=20):
    """Closed-loop J⁺ tracking written independently of the solver (numpy's SVD pseudoinverse)."""
    q = problem.arm.home.copy()
    out = [q.copy()]
    for k in range(1, problem.steps + 1):
        for _ in range(max_iterations):
            err = problem.pose_error(q, k)
            if np.all(np.abs(err) <= tol):
                break
            q = q - np.linalg.pinv(kinematics.pose_jacobian(problem.arm, q)) @ err
        out.append(q.copy())
    return np.array(out)


@pytest.mark.parametrize("solve, params", [(gpm.solve_mxdc, gpm.MxdcParams(psi_max=0.0)),
                                           (gpm.solve_rpf, gpm.RpfParams(eta=0.0))])
def test_zero_criterion_gain_gives_pseudoinverse_solution(arm, solve, params):
    # Without a criterion a link runs into the obstacle late in the circle; until then the path is J⁺'s.
    problem = Problem(arm, "ccp", d0=0.005)
    result = solve(problem, params)
    assert not result.success and "touches the obstacle" in result.message and result.failed_step > 100
    assert np.allclose(result.q, pinv_walk(problem)[: len(result.q)], atol=1e-8)


def numeric_gradient(fun, q, h=1e-6):
    return np.array([(fun(q + h * e) - fun(q - h * e)) / (2 * h) for e in np.eye(len(q))])


def mxdc(d, grad, d_ref=0.015):
    dF = np.empty(grad.shape[-1])
    return gpm.mxdc_criterion(d, grad, d_ref, dF), dF


def rpf(d, grad, eta=0.3, rho0=0.02):
    dU = np.empty(grad.shape[-1])
    return gpm.rpf_potential(d, grad, eta, rho0, dU), dU


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_criterion_gradients_match_finite_differences(arm, mode):
    """∂F/∂θ and ∂U/∂θ against differences of F and U over the numpy reference distances."""
    problem = Problem(arm, mode)
    # Late pinv configurations come close to the obstacle: inside ρ0 and where 1/d is steep.
    qs = pinv_walk(problem)[85:106:4]
    qs = qs[np.all(problem.distances(qs) > 2e-3, axis=1)]
    assert len(qs) >= 3
    inside = 0
    for q in qs:
        d, grad = problem.distances(q), problem.distance_gradient(q)
        F, dF = mxdc(d, grad)
        num = numeric_gradient(lambda x: mxdc(problem.distances(x), problem.distance_gradient(x))[0], q)
        assert np.allclose(dF, num, rtol=1e-5, atol=1e-7 * np.abs(num).max())
        U, dU = rpf(d, grad)
        num = numeric_gradient(lambda x: rpf(problem.distances(x), problem.distance_gradient(x))[0], q)
        assert np.allclose(dU, num, rtol=1e-5, atol=1e-7 * max(np.abs(num).max(), 1e-12))
        inside += U > 0
    assert inside >= 2  # the RPF check is not vacuous


def test_criteria_push_away_from_the_obstacle(arm):
    """The sign of eq. 11 fixed: the null-space step increases the smallest guarded distance."""
    problem = Problem(arm, "ccp")
    q = pinv_walk(problem)[105]
    J = kinematics.pose_jacobian(arm, q)
    d, grad = problem.distances(q), problem.distance_gradient(q)
    for criterion, gain, length in ((gpm.MXDC, 0.4 * 105 / 120, 0.015), (gpm.RPF, 0.3, 0.02)):
        z = np.empty(arm.n)
        gpm.null_input_into(criterion, gain, length, d, grad, z)
        dq = (np.eye(arm.n) - np.linalg.pinv(J) @ J) @ z
        assert np.abs(dq).max() > 0
        step = 1e-3 / np.abs(dq).max()
        assert problem.distances(q + step * dq).min() > problem.distances(q).min()


def check_seed_run(arm, result, mode, bound):
    assert result.success, result.message
    problem = Problem(arm, mode)
    q = result.q
    assert q.shape == (problem.steps + 1, arm.n)
    ev = MujocoProbe(arm).evaluate(q)
    err = ev["pose"][1:] - problem.references[1:]
    err[:, 2] = wrap_angle(err[:, 2])
    assert np.all(np.abs(err) <= TOLERANCE)
    links = ev["links"][1:, :-1]
    if mode == "ccp":
        assert links.min() > 0
    else:
        assert links.min() >= 0.010
    assert ev["links"][1:, -1].min() >= -0.5e-3  # the tool rides the contour
    assert np.abs(np.diff(q, axis=0)).sum() <= bound
    assert np.abs(np.diff(q, axis=0)).max() <= np.radians(10)


@pytest.mark.parametrize("method", ["gpm-mxdc", "gpm-rpf"])
@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_seed_task(arm, method, mode):
    result = SOLVE[method](Problem(arm, mode))
    # ccp mode: the paper's figure is the bound; links mode has no paper figure.
    bound = PAPER_TOTALS[method] if mode == "ccp" else np.inf
    check_seed_run(arm, result, mode, bound)
    assert len(result.step_times) == len(result.iterations) == 120
    assert result.iterations.min() >= 1


@pytest.mark.parametrize(("mode", "method"), [("ccp", "gpm-mxdc"), ("links", "gpm-mxdc"), ("links", "gpm-rpf")])
def test_five_link_model_runs(arm5, mode, method):
    for solve in [SOLVE[method]]:
        problem = Problem(arm5, mode)
        result = solve(problem)
        assert result.success, result.message
        for k in range(1, problem.steps + 1):
            assert np.all(np.abs(problem.pose_error(result.q[k], k)) <= TOLERANCE)


def test_params_recorded(arm):
    result = gpm.solve_mxdc(Problem(arm, "links"), gpm.MxdcParams(max_iterations=5))
    assert result.params["d_ref"] == 0.010 and result.params["max_iterations"] == 5
    assert result.method == "gpm-mxdc"


def test_five_link_rpf_in_ccp_mode_is_stopped_where_a_link_touches(arm5):
    """ccp mode guards the CCPs only; on the 5-link arm RPF lets link 2 touch, and the walk names it."""
    result = SOLVE["gpm-rpf"](Problem(arm5, "ccp"))
    assert not result.success and result.failed_step > 100
    assert "link 2 touches the obstacle" in result.message
