"""The GA strategy: operators, generations (bounds, elitism, scores), seeds, the seed task, failures."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from mjredund import clearance
from mjredund import core_kernels as ck
from mjredund.core import core_of
from mjredund.errors import ParameterError
from mjredund.requirements import TOOL_CLEARANCE
from mjredund.solvers import ga
from mjredund.solvers import ga_operators as ops
from mjredund.task import Problem, within_tolerance

RAD = math.radians


@pytest.fixture(scope="module")
def runs(arm):
    """One full circle per mode at the default settings and seed 7 (the expensive part, shared)."""
    return {mode: ga.solve(Problem(arm, mode), None, np.random.default_rng(7)) for mode in ("ccp", "links")}


def _box(arm):
    half = ga.GAParams().box(arm.n)
    return arm.home - half, arm.home + half


# --- operators -------------------------------------------------------------------------------------

def test_bounce_back_reflects_into_the_box_and_keeps_inner_points():
    rng = np.random.default_rng(0)
    lo, hi = np.array([-1.0, 0.0, 2.0]), np.array([1.0, 0.5, 2.1])
    x = rng.normal(0.0, 5.0, (1000, 3))
    y = ops.bounce_back(x.copy(), lo, hi)
    assert y.shape == x.shape and np.all((y >= lo) & (y <= hi))
    inside = np.all((x >= lo) & (x <= hi), axis=1)
    np.testing.assert_array_equal(y[inside], x[inside])
    # A small overshoot is mirrored at the bound it crossed.
    np.testing.assert_allclose(ops.bounce_back(np.array([[1.25, -0.1, 2.05]]), lo, hi), [[0.75, 0.1, 2.05]])


def test_mut_gauss_stays_in_bounds_and_changes_every_row():
    rng = np.random.default_rng(1)
    lo, hi = -np.ones(4), np.ones(4)
    x = ops.uniform_population(lo, hi, 200, rng)
    y = ops.mut_gauss(x, np.full(4, 0.5), 0.0, lo, hi, rng)
    assert y.shape == x.shape and np.all((y >= lo) & (y <= hi))
    # rate 0: exactly one gene per row moves.
    assert np.all(np.sum(y != x, axis=1) == 1)


def test_single_point_crossover_takes_a_prefix_from_a_and_the_rest_from_b():
    rng = np.random.default_rng(2)
    a, b = np.zeros((500, 4)), np.ones((500, 4))
    child = ops.crossover_single_point(a, b, rng)
    assert child.shape == (500, 4)
    cut = np.sum(child == 0.0, axis=1)
    assert set(cut) == {1, 2, 3}  # never a plain copy of a parent
    np.testing.assert_array_equal(child, np.arange(4) >= cut[:, None])


def test_deb_rank_puts_feasible_first_by_fitness_then_infeasible_by_violation():
    f = np.array([5.0, 1.0, 0.5, 3.0, 2.0])
    cv = np.array([0.0, 0.0, 2.0, 0.0, 0.1])
    rank = ops.deb_rank(f, cv)
    np.testing.assert_array_equal(np.argsort(rank), [1, 3, 0, 4, 2])
    # Ties keep index order.
    np.testing.assert_array_equal(ops.deb_rank(np.array([1.0, 1.0, 0.5]), np.array([0.0, 0.0, 0.0])), [1, 2, 0])
    np.testing.assert_array_equal(ops.deb_rank(np.zeros(3), np.array([0.3, 0.1, 0.3])), [1, 0, 2])


def test_tournament_winner_is_the_best_entrant():
    rng = np.random.default_rng(3)
    rank = rng.permutation(50)
    win = ops.tournament(rank, 1000, 50, rng)  # 50 draws from 50: the winner is rarely not the best
    assert np.mean(rank[win] == 0) > 0.6
    assert ops.tournament(rank, 10, 1, rng).shape == (10,)


# --- generations: bounds and elitism ----------------------------------------------------------------

@pytest.mark.parametrize("repair", [True, False])
def test_every_generation_keeps_bounds_and_elites(arm, repair):
    params = ga.GAParams(repair=repair, max_generations=40, stall_generations=1000 if repair else 5)
    problem = Problem(arm, "ccp")
    last, gens = ga.StepGA(problem, params).run(1, arm.home, np.random.default_rng(6), trace=True)
    assert len(gens) == last.index + 1 >= 20
    np.testing.assert_array_equal(gens[-1].x, last.x)
    lo, hi = _box(arm)
    core = core_of(problem)  # the problem's own, not the GA's: the scores are those of the task
    work = ck.core_work(core)
    for prev, cur in itertools.pairwise(gens):
        assert cur.x.shape == (params.population, arm.n)
        assert np.all((cur.x >= lo) & (cur.x <= hi))
        elite = np.argsort(prev.rank)[:params.elite]
        np.testing.assert_array_equal(cur.x[:params.elite], prev.x[elite])
        # The best never gets worse under Deb's order.
        b0, b1 = np.argmin(prev.rank), np.argmin(cur.rank)
        key0 = (prev.violation[b0] > 0, prev.violation[b0] if prev.violation[b0] > 0 else prev.fitness[b0])
        key1 = (cur.violation[b1] > 0, cur.violation[b1] if cur.violation[b1] > 0 else cur.fitness[b1])
        assert key1 <= key0
        # The scores are those of the individuals.
        f, g = ck.population_scores(core, work, cur.x, arm.home, problem.pose_references[1],
                                    problem.tolerance, problem.d0)
        np.testing.assert_array_equal(f, cur.fitness)
        np.testing.assert_array_equal(g, cur.g)
    assert np.all(gens[0].x >= lo) and np.all(gens[0].x <= hi)
    if repair:
        assert gens[-1].violation[np.argmin(gens[-1].rank)] == 0.0


# --- seeds ------------------------------------------------------------------------------------------

def test_same_seed_same_references_other_seed_different(arm, runs):
    problem = Problem(arm, "ccp")
    again = ga.solve(problem, None, np.random.default_rng(7))
    np.testing.assert_array_equal(again.q, runs["ccp"].q)
    np.testing.assert_array_equal(again.iterations, runs["ccp"].iterations)
    other = ga.solve(problem, None, np.random.default_rng(8))
    assert other.success and not np.array_equal(other.q, runs["ccp"].q)


def test_no_rng_means_the_documented_default_seed(arm):
    problem = Problem(arm, "ccp", references=Problem(arm).references[:6])
    a = ga.solve(problem)
    b = ga.solve(problem, None, np.random.default_rng(ga.DEFAULT_SEED))
    np.testing.assert_array_equal(a.q, b.q)


# --- the seed task, verified by MuJoCo -----------------------------------------------------------------

@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_seed_task(arm, runs, mode):
    res = runs[mode]
    assert res.success, res.message
    assert res.q.shape == (arm.contour_steps + 1, arm.n)
    assert len(res.iterations) == arm.contour_steps and np.all(res.iterations >= 1)
    problem = Problem(arm, mode)
    probe = clearance.MujocoProbe(arm).evaluate(res.q)
    err = probe["pose"][1:] - problem.references[1:]
    err[:, 2] = (err[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert np.all(within_tolerance(err, problem.tolerance))
    assert np.all(np.abs(np.diff(res.q, axis=0)) <= ga.GAParams().box(arm.n) + 1e-12)
    links = probe["links"][1:]
    assert links[:, -1].min() >= TOOL_CLEARANCE  # the tool at most 0.5 mm in
    if mode == "ccp":
        assert np.abs(np.diff(res.q, axis=0)).sum() <= 13.49  # the paper's GA
        assert probe["ccp"][1:].min() >= problem.d0
        assert links[:, :-1].min() > 0.0
    else:
        assert links[:, :-1].min() >= problem.d0


def test_five_link_arm_gets_the_documented_default_box(arm5):
    params = ga.GAParams()
    np.testing.assert_allclose(params.box(5), ga.DEFAULT_DELTA_THETA)
    problem = Problem(arm5, "links", references=Problem(arm5).references[:11])
    res = ga.solve(problem, params, np.random.default_rng(0))
    assert res.success, res.message
    assert clearance.MujocoProbe(arm5).evaluate(res.q)["links"][1:, :-1].min() >= problem.d0


# --- failures name the step and the constraint ---------------------------------------------------------


def test_impossible_clearance_stops_at_step_one_naming_it(arm):
    res = ga.solve(Problem(arm, "ccp", d0=0.2), ga.GAParams(max_generations=10), np.random.default_rng(0))
    assert not res.success and res.failed_step == 1 and len(res.q) == 1
    assert res.message.startswith("step 1: no individual satisfies the constraints after 10 generations")
    assert "the best breaks: CCP clearance" in res.message and "< d0 = 200 mm" in res.message
    assert "pose" not in res.message


def test_unreachable_box_stops_naming_the_pose(arm):
    params = ga.GAParams(max_generations=10, delta_theta=(RAD(0.1),) * 4)
    res = ga.solve(Problem(arm, "links"), params, np.random.default_rng(0))
    assert not res.success and res.failed_step == 1
    assert "the best breaks: pose outside ε_d" in res.message and "link clearance" not in res.message


# --- parameters -------------------------------------------------------------------------------------

def test_box_of_the_wrong_length_is_refused(arm):
    with pytest.raises(ParameterError) as info:
        ga.solve(Problem(arm), ga.GAParams(delta_theta=(0.05,) * 3))
    assert str(info.value) == "`delta_theta` has 3 entries, the arm has 4 joints"


def test_paper_box_for_the_seed_arm():
    np.testing.assert_allclose(np.degrees(ga.GAParams().box(4)), [4, 7, 8, 4])


# --- spatial arms -------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def panda():
    from mjredund.spatial_task import load_spatial_arm

    return load_spatial_arm("models/panda.xml")


def test_spatial_arm_gets_the_task_step_as_its_box():
    np.testing.assert_allclose(ga.GAParams().box(7, spatial=True), RAD(10.0))
    np.testing.assert_allclose(ga.GAParams().box(7), ga.DEFAULT_DELTA_THETA)


def test_spatial_steps_meet_the_pose_and_stay_in_the_box(panda):
    from mjredund.spatial_task import SpatialProblem

    problem = SpatialProblem(panda, "links", pose_references=SpatialProblem(panda).pose_references[:6])
    res = ga.solve(problem, None, np.random.default_rng(3))
    assert res.success, res.message
    assert problem.first_violation(res.q) is None
    assert np.all(np.abs(np.diff(res.q, axis=0)) <= RAD(10.0) + 1e-12)


def test_box_stops_at_a_joint_range(panda):
    """A step that starts at a joint's limit samples nothing past it: every individual of every generation."""
    from mjredund.spatial_task import SpatialProblem

    problem = SpatialProblem(panda, "links", pose_references=SpatialProblem(panda).pose_references[:3])
    step = ga.StepGA(problem, ga.GAParams(max_generations=5, stall_generations=5))
    low, high = panda.joint_ranges.T
    centre = panda.home.astype(float)
    centre[3] = low[3]  # joint 4 at its lower limit
    _, history = step.run(1, centre, np.random.default_rng(0), trace=True)
    xs = np.concatenate([g.x for g in history])
    assert np.all(xs >= low) and np.all(xs <= high)
    assert xs[:, 3].min() == pytest.approx(low[3], abs=RAD(10.0))  # it does sample near the limit
