"""EJM (eq. 15–19): the null-space basis of eq. 17, f_c and the extended Jacobian, the seed task, params."""

from __future__ import annotations

import numpy as np
import pytest

from mjredund import kinematics
from mjredund.clearance import MujocoProbe
from mjredund.solvers import ejm
from mjredund.solvers.linalg import (
    Chain,
    evaluate,
    extended_system_small,
    null_basis,
    null_basis_derivative,
    pose_jacobian_derivative,
    solve_small,
    transpose_step_small,
)
from mjredund.task import TOLERANCE, Problem, wrap_angle

PAPER_DISPLACEMENT = 19.3


@pytest.mark.parametrize("n", [4, 5, 6, 7])
def test_null_basis_spans_the_null_space(n):
    rng = np.random.default_rng(n)
    for _ in range(10):
        J = rng.normal(size=(3, n))
        N = null_basis(J)
        assert N.shape == (n, n - 3)
        assert np.allclose(J @ N, 0, atol=1e-12)
        assert np.linalg.matrix_rank(N) == n - 3
        # Eq. 17 as printed, where J_a is invertible.
        Ja, Jb = J[:, :3], J[:, 3:]
        assert np.allclose(N, np.linalg.det(Ja) * np.vstack([np.linalg.solve(Ja, Jb), -np.eye(n - 3)]))


def test_null_basis_of_the_arm(arm, arm5):
    rng = np.random.default_rng(2)
    for a in (arm, arm5):
        for q in a.home + rng.uniform(-1, 1, size=(10, a.n)):
            J = kinematics.pose_jacobian(a, q)
            N = null_basis(J)
            assert np.allclose(J @ N, 0, atol=1e-12) and np.linalg.matrix_rank(N) == a.n - 3


ITERATIONS = ("transpose", "newton")


@pytest.fixture(scope="module")
def all_runs(arm):
    """One EJM run per clearance mode and iteration on the seed task, shared by the tests (≲ 1 s each)."""
    return {(mode, it): ejm.solve(Problem(arm, mode), ejm.EjmParams(iteration=it))
            for mode in ("ccp", "links") for it in ITERATIONS}


@pytest.fixture(scope="module")
def runs(all_runs):
    """The Newton runs: they end on f_c ≈ 0, the configurations the Jacobian checks start from."""
    return {mode: all_runs[mode, "newton"] for mode in ("ccp", "links")}


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_distance_hessian_and_basis_derivative_match_finite_differences(arm, arm5, mode):
    h = 1e-6
    for a in (arm, arm5):
        chain = Chain.of(Problem(a, mode))
        for q in a.home + np.random.default_rng(5).uniform(-1.5, 1.5, size=(30, a.n)):
            t = evaluate(chain, q, hessian=True)
            num = np.stack([(evaluate(chain, q + h * e).grad - evaluate(chain, q - h * e).grad) / (2 * h)
                            for e in np.eye(a.n)], axis=-1)
            assert np.allclose(t.hess, num, atol=1e-7)
            dN = null_basis_derivative(t.J, pose_jacobian_derivative(t.joints))
            num = np.stack([(null_basis(evaluate(chain, q + h * e).J) - null_basis(evaluate(chain, q - h * e).J))
                            / (2 * h) for e in np.eye(a.n)])
            assert np.allclose(dN, num, atol=1e-8)


def near_obstacle_configs(problem, run, count=6):
    """Configurations near a solved run (off f_c = 0, so that f_c is not ~0), clear of the obstacle."""
    rng = np.random.default_rng(3)
    q = run.q
    q = q[np.linspace(1, len(q) - 1, count).astype(int)] + rng.uniform(-0.1, 0.1, size=(count, problem.arm.n))
    return q[np.all(problem.distances(q) > 2e-3, axis=1)]


def numeric_jacobian(fun, q, h):
    return np.stack([(fun(q + h * e) - fun(q - h * e)) / (2 * h) for e in np.eye(len(q))], axis=-1)


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_constraint_and_extended_jacobian_match_finite_differences(arm, runs, mode):
    problem = Problem(arm, mode)

    def g(q):
        return np.sum(1.0 / problem.distances(q))

    qs = near_obstacle_configs(problem, runs[mode])
    assert len(qs) >= 4
    for q in qs:
        # f_c = Nᵀ ∂g/∂θ with ∂g/∂θ by differences of g itself (not of the analytic gradient).
        dg = numeric_jacobian(g, q, 1e-6)
        N = null_basis(kinematics.pose_jacobian(arm, q))
        scale = np.abs(N).max() * np.abs(dg).max()
        assert np.allclose(ejm.constraint(problem, q), N.T @ dg, rtol=1e-5, atol=1e-7 * scale)
        Jx = ejm.extended_jacobian(problem, q)
        assert np.allclose(Jx[:3], numeric_jacobian(lambda x: kinematics.tool_pose(arm, x), q, 1e-6), atol=1e-8)
        lower = numeric_jacobian(lambda x: ejm.constraint(problem, x), q, 1e-4)
        assert np.allclose(Jx[3:], lower, rtol=1e-4, atol=1e-6 * np.abs(lower).max())
        assert abs(np.linalg.det(Jx)) > 0


def test_converged_steps_are_stationary(arm, runs):
    """Where a step ends on its Newton test, g is stationary along the self-motion (f_c ≈ 0)."""
    problem = Problem(arm, "ccp")
    result = runs["ccp"]
    q = result.q[60]
    fc = ejm.constraint(problem, q)
    N = null_basis(kinematics.pose_jacobian(arm, q))
    scale = np.abs(N).max() * np.abs(ejm.objective_gradient(problem, q)).max()
    assert abs(fc[0]) <= 1e-3 * scale


def seed_figures(arm, all_runs, mode, iteration):
    problem = Problem(arm, mode)
    result = all_runs[mode, iteration]
    assert result.success, result.message
    ev = MujocoProbe(arm).evaluate(result.q)
    err = ev["pose"][1:] - problem.references[1:]
    err[:, 2] = wrap_angle(err[:, 2])
    return result, err, ev


@pytest.mark.parametrize("iteration", ITERATIONS)
@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_seed_task_tolerance_and_clearance(arm, all_runs, mode, iteration):
    result, err, ev = seed_figures(arm, all_runs, mode, iteration)
    assert np.all(np.abs(err) <= TOLERANCE)
    links = ev["links"][1:, :-1]
    assert links.min() > (0 if mode == "ccp" else 0.010)
    assert ev["links"][1:, -1].min() >= -0.5e-3
    assert np.abs(np.diff(result.q, axis=0)).max() <= np.radians(10)


def test_seed_task_displacement_within_paper(arm, all_runs):
    """The default (transpose, eq. 19 as printed) reading: at most the paper's 19.3 rad."""
    assert ejm.EjmParams().iteration == "transpose"
    result, _, _ = seed_figures(arm, all_runs, "ccp", "transpose")
    assert np.abs(np.diff(result.q, axis=0)).sum() <= PAPER_DISPLACEMENT


@pytest.mark.xfail(strict=True, reason="measured 22.45 rad > the paper's 19.3: the Newton reading holds g = Σ 1/d "
                                        "at its minimum along the self-motion (links ≥ 26 mm off) at every step, "
                                        "which costs joint motion")
def test_newton_displacement_within_paper(arm, all_runs):
    result, _, _ = seed_figures(arm, all_runs, "ccp", "newton")
    assert np.abs(np.diff(result.q, axis=0)).sum() <= PAPER_DISPLACEMENT


def test_five_link_model_runs_with_newton(arm5):
    problem = Problem(arm5, "ccp")
    result = ejm.solve(problem, ejm.EjmParams(iteration="newton"))
    assert result.success, result.message
    for k in range(1, problem.steps + 1):
        assert np.all(np.abs(problem.pose_error(result.q[k], k)) <= TOLERANCE)


def test_five_link_transpose_names_the_clearance_it_loses(arm5):
    """EJM has no hard constraint: on the 5-link arm the transpose reading lets a CCP under d0 late in
    the circle, and the walk stops it there, naming the CCP and the distance."""
    result = ejm.solve(Problem(arm5, "ccp"), ejm.EjmParams(iteration="transpose"))
    assert not result.success and result.failed_step > 100
    assert "CCP" in result.message and "needs ≥ 15 mm" in result.message


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_float_path_equals_numpy_path(arm, arm5, mode):
    """The solver's float inner loop computes the same N, f_c and J_ext as the numpy reference."""
    rng = np.random.default_rng(6)
    for a in (arm, arm5):
        chain = Chain.of(Problem(a, mode))
        for q in a.home + rng.uniform(-1.5, 1.5, size=(40, a.n)):
            t, N, fc, Jx = ejm._extended(chain, q)
            if t.d.min() < 2e-3:
                continue
            pose, J, d, N2, fc2, Jx2 = extended_system_small(chain, q.tolist())
            assert np.allclose(pose, t.pose, atol=1e-14) and np.allclose(J, t.J, atol=1e-14)
            assert np.allclose(d, t.d, atol=1e-14)
            assert np.allclose(N2, N, atol=1e-14)
            assert np.allclose(fc2, fc, rtol=1e-9, atol=1e-12 * np.abs(fc).max())
            assert np.allclose(Jx2, Jx, rtol=1e-9, atol=1e-9 * np.abs(Jx).max())
            b = rng.normal(size=a.n)
            assert np.allclose(solve_small(Jx2, b.tolist()), np.linalg.solve(Jx, b), rtol=1e-6, atol=1e-9)


def test_singular_matrix_is_reported():
    with pytest.raises(ZeroDivisionError):
        solve_small([[1.0, 2.0], [2.0, 4.0]], [1.0, 0.0])


def equilibrated(A, e):
    """Rows of ``A`` and ``e`` divided by the row norms of ``A`` (the transpose step's scaling)."""
    D = 1.0 / np.linalg.norm(A, axis=1)
    return A * D[:, None], e * D


def test_transpose_step_is_buss_step_on_equilibrated_rows():
    """Numpy reference; the step is invariant to a positive scale of any row; it minimises the
    linearised scaled residual along Âᵀê (so it never increases it)."""
    rng = np.random.default_rng(7)
    for n in (4, 5, 6):
        for _ in range(20):
            A, e = rng.normal(size=(n, n)) * rng.uniform(1e-3, 1e3, size=(n, 1)), rng.normal(size=n)
            dq = np.array(transpose_step_small(A.tolist(), e.tolist()))
            Ah, eh = equilibrated(A, e)
            g = Ah.T @ eh
            alpha = eh @ (Ah @ g) / np.sum((Ah @ g) ** 2)
            assert np.allclose(dq, alpha * g, rtol=1e-10, atol=1e-14)
            s = rng.uniform(1e-4, 1e4, size=n)
            assert np.allclose(transpose_step_small((A * s[:, None]).tolist(), (e * s).tolist()), dq, rtol=1e-9)
            res = np.linalg.norm(eh - Ah @ dq)
            assert res < np.linalg.norm(eh)
            for beta in (0.9, 1.1):
                assert res <= np.linalg.norm(eh - beta * Ah @ dq) + 1e-12
            # rows=3 uses the pose rows only.
            dq3 = transpose_step_small(A.tolist(), e.tolist(), rows=3)
            assert np.allclose(dq3, transpose_step_small(A[:3].tolist(), e[:3].tolist()), rtol=1e-12)


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_literal_transpose_step_reduces_the_residual(arm, all_runs, mode):
    """One step of eq. 19 (δθ = α Ĵ_extᵀ ε̂) on the nonlinear system lowers ‖ε̂‖ near the path."""
    problem = Problem(arm, mode)
    chain = Chain.of(problem)
    rng = np.random.default_rng(8)
    result = all_runs[mode, "transpose"]
    for k in range(5, problem.steps + 1, 10):
        ref = problem.references[k]
        q = result.q[k] + rng.uniform(-5e-3, 5e-3, size=arm.n)

        def residual(x, ref=ref):
            pose, _, _, _, fc, _ = extended_system_small(chain, x.tolist())
            err = ref - np.array(pose)
            err[2] = wrap_angle(err[2])
            return np.concatenate([err, -np.array(fc)])

        Jx = ejm.extended_jacobian(problem, q)
        eps = residual(q)
        dq = np.array(transpose_step_small(Jx.tolist(), eps.tolist()))
        D = 1.0 / np.linalg.norm(Jx, axis=1)
        assert np.linalg.norm(D * residual(q + dq)) < np.linalg.norm(D * eps)


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_transpose_steps_stop_on_the_pose(arm, all_runs, mode):
    """Every step ends within ε_d (checked by MuJoCo), its tool polished onto the contour, within the
    iteration caps."""
    problem = Problem(arm, mode)
    result = all_runs[mode, "transpose"]
    assert result.success, result.message
    params = ejm.EjmParams()
    assert np.all(result.iterations >= 1)
    assert np.all(result.iterations <= 2 * params.transpose_iterations + params.max_iterations)
    ev = MujocoProbe(arm).evaluate(result.q)
    err = ev["pose"][1:] - problem.references[1:]
    err[:, 2] = wrap_angle(err[:, 2])
    assert np.all(np.abs(err[:, :2]) <= 1e-5) and np.all(np.abs(err[:, 2]) <= 1e-5)


def test_transpose_f_c_row_drives_toward_stationarity(arm, all_runs):
    """With the f_c row the path is much nearer f_c = 0 (g stationary along the self-motion) than the
    same iteration on the pose alone (a motion budget too small for any f_c step), which also lets the
    links into the obstacle."""
    problem = Problem(arm, "ccp")

    def stationarity(q):
        N = null_basis(kinematics.pose_jacobian(arm, q))[:, 0]
        g = ejm.objective_gradient(problem, q)
        return abs(N @ g) / np.linalg.norm(N) / np.linalg.norm(g)

    pose_only = ejm.solve(problem, ejm.EjmParams(max_reference_move=1e-9))
    # Without the f_c row the CCPs come down to the obstacle, and the walk stops it there.
    assert not pose_only.success and "CCP" in pose_only.message and pose_only.failed_step > 50
    reached = len(pose_only.q)
    with_fc = np.median([stationarity(q) for q in all_runs["ccp", "transpose"].q[1:reached]])
    without = np.median([stationarity(q) for q in pose_only.q[1:]])
    assert with_fc < 0.5 * without


def test_transpose_cap_is_a_named_failure(arm):
    """A cap too small for ε_d stops the walk at that step and says why (never a silent continue)."""
    result = ejm.solve(Problem(arm, "ccp"), ejm.EjmParams(transpose_iterations=1))
    assert not result.success and result.failed_step == 1
    assert result.message.startswith("step 1: the transpose iteration missed ε_d after ")
