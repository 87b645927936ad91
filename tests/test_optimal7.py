"""The optimum of the seven-joint arms (mjredund.solvers.optimal7): its compiled requirement against the
numpy one, exact poses, the 10° rule and the task's contract on the flagship tasks, optimality against
every other method, a task built to be infeasible, refinement, the memory refusal, determinism, and the
record the optimal method writes for a spatial arm."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from mjredund import chain, solvers
from mjredund import selfmotion7 as s7
from mjredund.arms import why_not
from mjredund.errors import ParameterError
from mjredund.failures import FailureKind
from mjredund.solvers import optimal, optimal7
from mjredund.solvers.optimal import OptimalParams
from mjredund.spatial_task import TOLERANCE, SpatialProblem, load_spatial_arm, spatial_arm
from mjredund.task import MAX_JOINT_STEP, total_joint_displacement

MODELS = Path(__file__).parents[1] / "models"
ARMS = ("panda", "iiwa")
MODES = ("ccp", "links")
SHORT = 20  # steps of the truncated flagship tasks (the assertions hold on any prefix of a task)


@pytest.fixture(scope="module", params=ARMS)
def arm(request):
    return load_spatial_arm(MODELS / f"{request.param}.xml")


def _short(arm, mode: str = "ccp", steps: int = SHORT) -> SpatialProblem:
    return SpatialProblem(arm, mode, pose_references=SpatialProblem(arm).pose_references[:steps + 1])


@pytest.fixture(scope="module")
def plans(arm):
    """The default plan of each mode on the arm's truncated flagship task."""
    return {mode: (_short(arm, mode), optimal7.plan(_short(arm, mode))) for mode in MODES}


def test_the_compiled_requirement_is_the_numpy_one(arm):
    for mode in MODES:
        problem = SpatialProblem(arm, mode)
        task = optimal7._Task.of(problem, OptimalParams())
        q, _ = task.states(np.full(60, 10), np.linspace(-2.8, 2.8, 60))
        q = q[np.isfinite(q).all(axis=-1)]
        expected = problem.requirement.margin(arm, q, problem.d0, planned=True)
        if arm.name == "panda":  # its self-motion set there reaches into the post: both signs are compared
            assert (expected < 0).any() and (expected > 0).any()
        assert np.abs(task.margins(q) - expected).max() < 1e-12


def test_the_compiled_closed_forms_are_selfmotion7s(arm):
    problem = SpatialProblem(arm)
    task = optimal7._Task.of(problem, OptimalParams())
    rng = np.random.default_rng(5)
    steps, t = rng.integers(0, task.steps, 400), rng.uniform(-3.0, 3.0, 400)
    q, ok = task.states(steps, t)
    offsets = task.solver.solve(task.pos[steps], task.rot[steps], t)
    expected, in_range = s7.into_range(np.stack([arm.chain.qpos0 + offsets[label]
                                                 for label in sorted(offsets, reverse=True)], axis=1), task.ranges)
    np.testing.assert_array_equal(np.isfinite(q).all(-1), np.isfinite(expected).all(-1))
    both = np.isfinite(q).all(-1) & np.isfinite(expected).all(-1)
    assert both.sum() > 400 and not ok[~in_range].any()
    # Joints are compared modulo a turn: an angle at the end of its range may land on either end.
    assert np.abs(np.mod(q[both] - expected[both] + np.pi, 2 * np.pi) - np.pi).max() < 1e-9


def test_the_sampled_sets_are_selfmotion7s(arm):
    solver = s7.solver_for(arm.model, "ee")
    refs = SpatialProblem(arm).pose_references[[3, 17]]
    q, ok = optimal7.sampled_sets(solver, refs[:, :3], refs[:, 3:].reshape(-1, 3, 3), solver.grid(90))
    assert q.shape == (2, 90, 8, 7) and ok.any()
    for k, ref in enumerate(refs):
        motion = solver.self_motion(ref[:3], ref[3:].reshape(3, 3), 90)
        for b in range(8):
            got, (want, _) = q[k][:, b][ok[k][:, b]], motion.on_branch(b)
            assert got.shape == want.shape
            assert np.abs(np.mod(got - want + np.pi, 2 * np.pi) - np.pi).max(initial=0.0) < 1e-9


def test_the_path_meets_every_pose_the_step_rule_and_the_contract(plans):
    for problem, out in plans.values():
        assert out.failed_step is None, out.message
        assert out.q.shape == (problem.steps + 1, 7)
        np.testing.assert_array_equal(out.q[0], problem.arm.home)
        # Step 0 is home, which meets reference 0 to the keyframe's digits; every other is the closed form's.
        err = problem.pose_error(out.q[1:], np.arange(1, problem.steps + 1))
        assert np.abs(err).max() < 1e-9
        assert np.abs(np.diff(out.q, axis=0)).max() <= MAX_JOINT_STEP + 1e-12
        assert problem.first_violation(out.q) is None
        assert abs(out.cost - total_joint_displacement(out.q)) < 1e-9
        assert out.certified and out.parameter == ("q7" if problem.arm.name == "panda" else "arm angle")
        assert out.apart == 0  # no singular passage the subdivision could not close


def test_the_optimum_is_at_most_every_method_that_succeeds(arm, plans):
    problem, out = plans["ccp"]
    succeeded = []
    for name in solvers.METHODS:
        if name == "optimal" or why_not(name, problem) is not None:
            continue
        result = solvers.solve(name, problem, None, np.random.default_rng(0))
        if result.success and problem.first_violation(result.q) is None:
            succeeded.append(name)
            assert out.cost <= total_joint_displacement(result.q) + 1e-9, name
    assert "ejm" in succeeded or arm.name == "iiwa"


def test_refinement_never_raises_the_cost_and_its_bound_is_small(plans):
    for problem, out in plans.values():
        coarse = optimal7.plan(problem, OptimalParams(refine=False))
        assert coarse.cost == out.grid_cost
        assert out.cost <= out.grid_cost
        assert out.passes > 0 and 0 <= out.bound < 1e-6 and out.finest <= OptimalParams().refine_tol * 4


def test_a_finer_grid_finds_the_same_optimum(arm):
    problem = _short(arm, steps=8)
    costs = [optimal7.plan(problem, OptimalParams(grid=g)).cost for g in (60, 120)]
    assert abs(costs[0] - costs[1]) < 1e-6


def test_the_programme_is_deterministic(arm):
    problem = _short(arm, steps=6)
    a, b = optimal7.plan(problem), optimal7.plan(problem)
    np.testing.assert_array_equal(a.q, b.q)
    assert a.cost == b.cost


def _narrowed(upper: float):
    """The Panda with joint 4's range ending at ``upper`` [rad]: its elbow straightens along the contour,
    so from some step on no configuration of the self-motion set is in range."""
    spec = mujoco.MjSpec.from_file(str(MODELS / "panda.xml"))
    joint = spec.joint("joint4")
    joint.range = [joint.range[0], upper]
    return spatial_arm(spec.compile(), "narrowed")


def test_a_task_without_a_path_names_the_first_step_no_path_reaches():
    arm = load_spatial_arm(MODELS / "panda.xml")
    problem = SpatialProblem(arm)
    solver = s7.solver_for(arm.model, "ee")
    refs = problem.pose_references
    # The least joint 4 of each step's whole self-motion set; the new bound falls between steps 29 and 30's.
    low4 = np.array([solver.self_motion(r[:3], r[3:].reshape(3, 3), 3600).q[:, 3].min() for r in refs[:40]])
    dead = 30
    assert np.all(low4[:dead] < low4[dead])
    narrowed = SpatialProblem(_narrowed(0.5 * (low4[:dead].max() + low4[dead])), pose_references=refs[:40])
    out = optimal7.plan(narrowed, OptimalParams(refine=False))
    assert out.failed_step == dead
    assert out.failure_kind is FailureKind.DEAD_END
    assert out.message.startswith(f"step {dead}: no configuration meets the pose with every CCP 15 mm and links 1-7 "
                                  "0.05 mm clear of the obstacle inside the joint ranges within 10° per joint of any "
                                  f"path that reaches step {dead - 1} (q7 grid ")
    assert "(q7 grid " in out.message and "\n" not in out.message
    assert len(out.q) == out.failed_step
    assert narrowed.first_violation(out.q, partial=True) is None


def test_a_programme_past_two_gib_is_refused_in_one_line():
    arm = load_spatial_arm(MODELS / "panda.xml")
    refs = SpatialProblem(arm).pose_references
    problem = SpatialProblem(arm, pose_references=np.repeat(refs[:1], 2000, axis=0))
    with pytest.raises(ParameterError, match=r"^the optimum's programme would take about [\d.]+ GiB .*at most 2 GiB"
                                             r": lower `grid`$"):
        optimal7.plan(problem, OptimalParams(grid=720))


def test_a_task_of_another_redundancy_is_refused(arm):
    class FiveRows(SpatialProblem):
        rows = chain.POSE_ROWS[:5]

    with pytest.raises(ParameterError, match=r"^the optimum searches one degree of redundancy \(n − m = 1\); "
                                             r"the task has 2$"):
        optimal7.plan(FiveRows(arm, pose_references=SpatialProblem(arm).pose_references[:3],
                               tolerance=TOLERANCE[:5]))


def test_the_optimal_method_dispatches_a_spatial_problem_and_records_the_certificate(arm):
    problem = _short(arm, steps=5)
    result = optimal.solve(problem)
    assert result.method == "optimal" and result.success
    assert result.params["certified"] is True
    assert result.params["grid_spacing"] == optimal7.plan(problem).spacing
    assert result.params["joint_spacing"] == result.params["grid_spacing"] / 4 and result.params["bound"] >= 0
    assert result.params["grid"] == OptimalParams().grid
    np.testing.assert_array_equal(result.q, optimal7.plan(problem).q)
    assert problem.first_violation(result.q) is None



def test_an_arm_without_a_closed_form_gets_the_continuations_optimum_uncertified():
    # The test arm with its sixth joint moved off the wrist: neither SRS nor Panda-like.
    spec = mujoco.MjSpec.from_file(str(Path(__file__).parent / "models" / "seven.xml"))
    spec.body("link6").pos = [0.012, 0.0, 0.1]
    arm = spatial_arm(spec.compile(), "offset")
    assert s7.solver_for(arm.model, "ee") is None
    problem = _short(arm, steps=2)
    result = optimal.solve(problem)
    assert result.success and problem.first_violation(result.q) is None
    assert np.abs(problem.pose_error(result.q[1:], np.arange(1, 3))).max() < 1e-9
    assert result.params["certified"] is False and result.params["parameter"] == "continuation"
    assert result.params["bound"] is None and result.params["cells_apart"] is None


def test_a_post_on_the_contour_is_named_by_the_optimum_at_the_step_every_method_fails(tmp_path):
    """A small post on the tool's path at reference 12 (30 mm behind the tip): the optimum proves that no
    configuration meets reference 6, where the tool first reaches it, and every method stops there too."""
    from mjredund.arms import load_any, problem_for
    from mjredund.solvers import METHODS, solve

    arm = load_spatial_arm(MODELS / "panda.xml")
    ref = SpatialProblem(arm).pose_references[12]
    centre = ref[:3] - 0.03 * ref[3:].reshape(3, 3)[:, 2]
    text = (MODELS / "panda.xml").read_text()
    text = text.replace('data="obstacle table"', 'data="obstacle obstacle2 table"')
    text = text.replace("  <worldbody>\n", '  <worldbody>\n    <geom name="obstacle2" type="sphere" size="0.015" '
                        f'pos="{" ".join(repr(float(c)) for c in centre)}" contype="0" conaffinity="1"/>\n', 1)
    text = text.replace('name="contour_steps" data="60"', 'name="contour_steps" data="20"')
    path = tmp_path / "blocked.xml"
    path.write_text(text)
    problem = problem_for(load_any(path), "links")
    results = {m: solve(m, problem) for m in METHODS}
    best = results["optimal"]
    assert not best.success and best.failed_step == 6
    assert best.message == "step 6: the pose puts the tool 1.82 mm into the obstacle (at most 0.5 mm)"
    assert {m: (r.success, r.failed_step) for m, r in results.items()} == {m: (False, 6) for m in METHODS}
