"""chain_kernels against the numpy reference (kinematics.py, clearance.py) and finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from mjredund import chain_kernels as ck
from mjredund import clearance, kinematics
from mjredund.requirements import TOOL_CLEARANCE
from mjredund.task import Problem, within_tolerance

ARMS = ["arm", "arm5"]
MODES = ["ccp", "links"]


def configurations(arm, seed, count=40, spread=1.5):
    return arm.home + np.random.default_rng(seed).uniform(-spread, spread, size=(count, arm.n))


def central_difference(fun, q, h):
    """∂fun/∂q by central differences, the derivative index last."""
    return np.stack([(fun(q + h * e) - fun(q - h * e)) / (2 * h) for e in np.eye(len(q))], axis=-1)


@pytest.fixture(params=[(a, m) for a in ARMS for m in MODES], ids=lambda p: f"{p[0]}-{p[1]}")
def setting(request):
    """(arm, problem, chain) for both arms in both modes."""
    arm = request.getfixturevalue(request.param[0])
    problem = Problem(arm, request.param[1])
    return arm, problem, ck.chain_of(problem)


# --- against the numpy reference -------------------------------------------------------------------

def test_forward_matches_kinematics(setting):
    arm, _, chain = setting
    for q in configurations(arm, 1):
        P, cs, ss, pose, J = ck.forward(chain, q)
        np.testing.assert_allclose(P, kinematics.joint_positions(arm, q), atol=1e-14)
        np.testing.assert_allclose(pose, kinematics.tool_pose(arm, q), atol=1e-14)
        np.testing.assert_allclose(J, kinematics.pose_jacobian(arm, q), atol=1e-14)
        s = kinematics.link_angles(arm, q)
        np.testing.assert_allclose(np.stack([cs, ss]), [np.cos(s), np.sin(s)], atol=1e-15)


def test_guards_match_clearance(setting):
    arm, problem, chain = setting
    for q in configurations(arm, 2):
        d, grad, _, tool = ck.guards(chain, q, False)
        np.testing.assert_allclose(d, problem.distances(q), atol=1e-14)
        np.testing.assert_allclose(grad, problem.distance_gradient(q), atol=1e-13)
        assert tool == pytest.approx(clearance.link_distances(arm, q)[-1], abs=1e-14)


def test_population_scores_match_problem_functions(setting):
    arm, problem, chain = setting
    x = configurations(arm, 3, count=64, spread=0.3)
    centre, k = x[0], 5
    f, g = ck.population_scores(chain, x, centre, problem.references[k], problem.tolerance, problem.d0,
                                TOOL_CLEARANCE)
    np.testing.assert_allclose(f, np.sum(np.abs(x - centre), axis=1), atol=1e-15)
    np.testing.assert_allclose(g[:, :3], np.abs(problem.pose_error(x, k)) - problem.tolerance, atol=1e-14)
    np.testing.assert_allclose(g[:, 3], problem.d0 - problem.distances(x).min(axis=1), atol=1e-14)
    np.testing.assert_allclose(g[:, 4], TOOL_CLEARANCE - clearance.link_distances(arm, x)[:, -1], atol=1e-14)


# --- derivatives against central differences ---------------------------------------------------------

def test_distance_hessian_matches_finite_differences(setting):
    arm, _, chain = setting
    for q in configurations(arm, 5, count=30):
        hess = ck.guards(chain, q, True)[2]
        num = central_difference(lambda x: ck.guards(chain, x, False)[1], q, 1e-6)
        np.testing.assert_allclose(hess, num, atol=1e-7)


def test_objective_derivatives_match_finite_differences(setting):
    """g = Σ 1/d: its gradient from differences of g itself, its Hessian from differences of the gradient."""
    arm, problem, chain = setting
    qs = [q for q in configurations(arm, 6, count=60, spread=0.8) if problem.distances(q).min() > 5e-3]
    assert len(qs) >= 10
    for q in qs:
        g, dg, H = ck.objective(chain, q)
        assert g == pytest.approx(np.sum(1 / problem.distances(q)), rel=1e-13)
        num = central_difference(lambda x: np.array(ck.objective(chain, x)[0]), q, 1e-7)
        np.testing.assert_allclose(dg, num, rtol=1e-5, atol=1e-6 * np.abs(num).max())
        num = central_difference(lambda x: ck.objective(chain, x)[1], q, 1e-7)
        np.testing.assert_allclose(H, num, rtol=1e-5, atol=1e-6 * np.abs(num).max())


def test_null_basis_derivative_matches_finite_differences(setting):
    arm, _, chain = setting
    for q in configurations(arm, 7, count=20):
        P, _, _, _, J = ck.forward(chain, q)
        num = central_difference(lambda x: ck.null_basis(ck.forward(chain, x)[4]), q, 1e-6)  # (n, r, k)
        np.testing.assert_allclose(ck.null_basis_derivative(J, P), np.moveaxis(num, -1, 0), atol=1e-8)


def test_extended_jacobian_matches_finite_differences(setting):
    """J_ext (eq. 16): the pose rows from differences of the pose, the f_c rows from differences of f_c;
    f_c itself = Nᵀ ∂g/∂θ with ∂g/∂θ from differences of g."""
    arm, problem, chain = setting
    qs = [q for q in configurations(arm, 8, count=60, spread=0.8) if problem.distances(q).min() > 5e-3]
    assert len(qs) >= 10
    for q in qs:
        pose, J, _, N, fc, Jx = ck.extended_system(chain, q)
        dg = central_difference(lambda x: np.array(ck.objective(chain, x)[0]), q, 1e-7)
        np.testing.assert_allclose(fc, N.T @ dg, rtol=1e-5, atol=1e-6 * np.abs(N).max() * np.abs(dg).max())
        upper = central_difference(lambda x: ck.forward(chain, x)[3], q, 1e-6)
        np.testing.assert_allclose(Jx[:3], upper, atol=1e-8)
        lower = central_difference(lambda x: ck.extended_system(chain, x)[4], q, 1e-6)
        np.testing.assert_allclose(Jx[3:], lower, rtol=1e-4, atol=1e-6 * np.abs(lower).max())


# --- Jacobian algebra -------------------------------------------------------------------------------------

@pytest.mark.parametrize("n", [4, 5, 6, 7])
def test_null_basis_spans_the_null_space(n):
    rng = np.random.default_rng(n)
    for _ in range(10):
        J = rng.normal(size=(3, n))
        N = ck.null_basis(J)
        assert N.shape == (n, n - 3)
        np.testing.assert_allclose(J @ N, 0, atol=1e-12)
        assert np.linalg.matrix_rank(N) == n - 3
        # Eq. 17 as printed, where J_a is invertible.
        Ja, Jb = J[:, :3], J[:, 3:]
        np.testing.assert_allclose(N, np.linalg.det(Ja) * np.vstack([np.linalg.solve(Ja, Jb), -np.eye(n - 3)]),
                                   atol=1e-12)


def test_null_basis_of_the_arm_is_annihilated_by_its_jacobian(setting):
    arm, _, chain = setting
    for q in configurations(arm, 9, count=20):
        J = ck.forward(chain, q)[4]
        N = ck.null_basis(J)
        np.testing.assert_allclose(J @ N, 0, atol=1e-14)
        assert np.linalg.matrix_rank(N) == arm.n - 3


def test_pseudoinverse_and_gpm_step(setting):
    """J⁺v equals numpy's SVD pseudoinverse; eq. 8 moves the pose by dx whatever z is (first order);
    the capped null-space term keeps its direction."""
    arm, _, chain = setting
    rng = np.random.default_rng(10)
    for q in configurations(arm, 10, count=20):
        J = ck.forward(chain, q)[4]
        dx, z = rng.normal(size=3) * 1e-3, rng.normal(size=arm.n)
        np.testing.assert_allclose(ck.pinv_apply(J, dx), np.linalg.pinv(J) @ dx, atol=1e-12)
        full = ck.gpm_step(J, dx, z, np.inf)
        np.testing.assert_allclose(J @ full, dx, atol=1e-12)
        np.testing.assert_allclose(full - ck.pinv_apply(J, dx), (np.eye(arm.n) - np.linalg.pinv(J) @ J) @ z,
                                   atol=1e-10)
        null = full - ck.pinv_apply(J, dx)
        capped = ck.gpm_step(J, dx, z, 0.01) - ck.pinv_apply(J, dx)
        assert np.abs(capped).max() == pytest.approx(min(0.01, np.abs(null).max()))
        np.testing.assert_allclose(capped / np.abs(capped).max(), null / np.abs(null).max(), atol=1e-12)


def test_transpose_step_is_buss_step_on_equilibrated_rows():
    """α Âᵀê with α = ⟨ê, ÂÂᵀê⟩/‖ÂÂᵀê‖²; invariant to a positive scale of any row; it minimises the
    linearised scaled residual along Âᵀê (so never increases it); ``rows`` takes the first rows only."""
    rng = np.random.default_rng(11)
    for n in (4, 5, 6):
        for _ in range(20):
            A, e = rng.normal(size=(n, n)) * rng.uniform(1e-3, 1e3, size=(n, 1)), rng.normal(size=n)
            dq = ck.transpose_step(A, e, n)
            D = 1.0 / np.linalg.norm(A, axis=1)
            Ah, eh = A * D[:, None], e * D
            g = Ah.T @ eh
            np.testing.assert_allclose(dq, (eh @ (Ah @ g) / np.sum((Ah @ g) ** 2)) * g, rtol=1e-10, atol=1e-14)
            s = rng.uniform(1e-4, 1e4, size=n)
            np.testing.assert_allclose(ck.transpose_step(A * s[:, None], e * s, n), dq, rtol=1e-9)
            res = np.linalg.norm(eh - Ah @ dq)
            assert res < np.linalg.norm(eh)
            for beta in (0.9, 1.1):
                assert res <= np.linalg.norm(eh - beta * Ah @ dq) + 1e-12
            np.testing.assert_allclose(ck.transpose_step(A, e, 3), ck.transpose_step(A[:3].copy(), e[:3].copy(), 3),
                                       rtol=1e-12)
    # A zero row is left out, not divided by.
    A = np.vstack([np.zeros(4), rng.normal(size=(3, 4))])
    assert np.all(np.isfinite(ck.transpose_step(A, np.ones(4), 4)))


def test_solve_matches_numpy_and_reports_a_singular_matrix():
    rng = np.random.default_rng(12)
    for n in (2, 4, 6):
        A, b = rng.normal(size=(n, n)), rng.normal(size=n)
        x, ok = ck.solve(A, b)
        assert ok
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-9, atol=1e-12)
    assert not ck.solve(np.array([[1.0, 2.0], [2.0, 4.0]]), np.array([1.0, 0.0]))[1]


def test_repair_lands_on_the_reference_which_random_sampling_almost_never_does(arm):
    problem = Problem(arm)
    chain, ref = ck.chain_of(problem), problem.references[1]
    half = np.radians([4.0, 7.0, 8.0, 4.0])
    x = arm.home + np.random.default_rng(13).uniform(-1, 1, size=(20000, arm.n)) * half
    raw = within_tolerance(problem.pose_error(x, 1), problem.tolerance)
    fixed = x.copy()
    ck.repair_into(chain, fixed, ref, 2, 1e-12)
    assert raw.mean() < 1e-3 and within_tolerance(problem.pose_error(fixed, 1), problem.tolerance).mean() > 0.999


# --- reproducible ----------------------------------------------------------------------------------------

def test_same_input_same_bits_whatever_came_before(setting):
    """The kernels reuse scratch arrays: a result must not depend on what was computed before it
    (a population in reverse order, a second call) down to the last bit."""
    arm, problem, chain = setting
    x = configurations(arm, 14, count=32, spread=0.5)
    ref = problem.references[7]
    args = (x[0], ref, problem.tolerance, problem.d0, TOOL_CLEARANCE)
    f, g = ck.population_scores(chain, x, *args)
    f2, g2 = ck.population_scores(chain, x[::-1].copy(), *args)
    assert np.array_equal(f, f2[::-1]) and np.array_equal(g, g2[::-1])
    first = [ck.extended_system(chain, q) for q in x]
    again = [ck.extended_system(chain, q) for q in x[::-1]][::-1]
    for a, b in zip(first, again, strict=True):
        assert all(np.array_equal(u, v) for u, v in zip(a, b, strict=True))
