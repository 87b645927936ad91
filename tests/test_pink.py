"""pink as a method: Pinocchio's reading of the MJCF is MuJoCo's (joints by name, frame ee, the guarded
distances), its defaults are pink's where it has one, and it is walked, rolled out and verified like mink."""

from __future__ import annotations

import inspect
import math
from pathlib import Path

import mujoco
import numpy as np
import pink
import pinocchio as pin
import pytest
import qpsolvers
from pink.barriers import SelfCollisionBarrier
from pink.limits import ConfigurationLimit

from mjredund import simulate, task, verify
from mjredund.errors import ModelError, ParameterError
from mjredund.model import DEFAULT_MODEL, load_arm, load_arm_from_string
from mjredund.requirements import CAPSULES
from mjredund.results import run_method
from mjredund.solvers import METHODS, get_method, pink_ik
from mjredund.spatial_task import SpatialProblem, load_spatial_arm
from mjredund.task import Problem

ROOT = Path(__file__).resolve().parents[1]
SEVEN = ROOT / "tests" / "models" / "seven.xml"
ARMS = [DEFAULT_MODEL, SEVEN, ROOT / "models" / "panda.xml", ROOT / "models" / "iiwa.xml"]


def read(path: Path):
    return load_arm(path) if path == DEFAULT_MODEL else load_spatial_arm(path)


@pytest.fixture(scope="module")
def seven():
    return load_spatial_arm(SEVEN)


def random_configurations(arm, count: int, seed: int) -> np.ndarray:
    """``(count, n)`` uniform inside each joint's range ([−π, π] for a joint without one)."""
    low = np.where(np.isfinite(arm.joint_ranges[:, 0]), arm.joint_ranges[:, 0], -math.pi)
    high = np.where(np.isfinite(arm.joint_ranges[:, 1]), arm.joint_ranges[:, 1], math.pi)
    return np.random.default_rng(seed).uniform(low, high, (count, arm.n))


@pytest.mark.parametrize("path", ARMS, ids=[p.stem for p in ARMS])
def test_the_joints_map_by_name_and_frame_ee_is_mujocos_site(path):
    """Pinocchio's q holds each chain joint where its name says, and its frame ee is MuJoCo's site ee
    (position and rotation) at 200 random configurations within 1e-9."""
    arm = read(path)
    model, index = pink_ik.pinocchio_model(arm)
    names = [mujoco.mj_id2name(arm.model, mujoco.mjtObj.mjOBJ_JOINT, int(j)) for j in arm.joint_ids]
    assert [model.joints[model.getJointId(name)].idx_q for name in names] == index.tolist()
    data, mj = model.createData(), mujoco.MjData(arm.model)
    frame = model.getFrameId("ee")
    for qc in random_configurations(arm, 200, 5):
        q = pin.neutral(model)
        q[index] = qc
        pin.framesForwardKinematics(model, data, q)
        mj.qpos[arm.qpos_adr] = qc
        mujoco.mj_kinematics(arm.model, mj)
        placement = data.oMf[frame]
        np.testing.assert_allclose(placement.translation, mj.site_xpos[arm.ee_site_id], rtol=0, atol=1e-9)
        np.testing.assert_allclose(placement.rotation.ravel(), mj.site_xmat[arm.ee_site_id], rtol=0, atol=1e-9)


@pytest.mark.parametrize(("path", "mode"), [(DEFAULT_MODEL, "ccp"), (DEFAULT_MODEL, "links"), (SEVEN, "ccp"),
                                            (SEVEN, "links")])
def test_the_barrier_measures_what_the_task_measures(path, mode):
    """Every pair's coal distance less d_min is the task's margin of that guard: the guarded links' surface
    distance less their need, and in ccp mode each CCP sphere's distance less d_min is the CCP's d_p less d0."""
    arm = read(path)
    problem = (Problem if path == DEFAULT_MODEL else SpatialProblem)(arm, mode)
    model, index = pink_ik.pinocchio_model(arm)
    geometry, d_min = pink_ik.collision_model(problem, model)
    point_need, link_need = problem.requirement.planned_needs(problem.d0)
    assert d_min == link_need
    data, collision_data = model.createData(), pin.GeometryData(geometry)
    for request in collision_data.distanceRequests:
        request.gjk_tolerance = request.epa_tolerance = pink_ik.DISTANCE_TOLERANCE
    for qc in random_configurations(arm, 100, 3):
        q = pin.neutral(model)
        q[index] = qc
        pin.computeDistances(model, data, geometry, collision_data, q)
        coal = np.array([r.min_distance for r in collision_data.distanceResults]) - d_min
        links = CAPSULES.distances(arm, qc) - link_need
        expected = links if mode == "links" else np.concatenate(
            [links, problem.requirement.guard.distances(arm, qc) - point_need])
        clear = expected > -link_need  # coal's depth inside an obstacle is its own estimate
        np.testing.assert_allclose(coal[clear], expected[clear], rtol=0, atol=1e-8)


def test_defaults_are_pinks_own_where_it_has_one():
    params = pink_ik.PinkParams()
    assert params.damping == inspect.signature(pink.solve_ik).parameters["damping"].default
    assert params.lm_damping == inspect.signature(pink.FrameTask).parameters["lm_damping"].default
    assert params.limit_gain == inspect.signature(ConfigurationLimit).parameters["config_limit_gain"].default
    barrier = inspect.signature(SelfCollisionBarrier).parameters
    assert params.barrier_gain == barrier["gain"].default
    assert params.safe_displacement_gain == barrier["safe_displacement_gain"].default
    assert (params.position_cost, params.orientation_cost) == (1e3, 573.0)  # one per ε_d of the paper's task
    assert METHODS["pink"].paper is False and METHODS["pink"].params is pink_ik.PinkParams


@pytest.mark.parametrize(("text", "message"), [
    ({"dt": "0"}, "pink: `dt` must be a number in (0, 10] [s], it is 0.0"),
    ({"max_iterations": "0"}, "pink: `max_iterations` must be an integer in [1, 10000], it is 0"),
    ({"position_cost": "-1"}, "pink: `position_cost` must be a number in (0, 1e+06] [1/m], it is -1.0"),
    ({"limit_gain": "1.5"}, "pink: `limit_gain` must be a number in (0, 1], it is 1.5"),
    ({"margin": "nan"}, "pink: `margin` must be a number in [0, 0.1] [m], it is nan"),
    ({"solver": "nope"}, "pink: `solver` must be one of " + ", ".join(pink_ik.mink_ik.SOLVERS) + ", it is 'nope'"),
    ({"damping_x": "1"}, "pink: unknown parameter 'damping_x'; valid: position_cost, orientation_cost"),
])
def test_bad_parameters_are_refused_in_one_line(text, message):
    with pytest.raises(ParameterError) as exc:
        get_method("pink").parse_params(text)
    assert str(exc.value).startswith(message) and "\n" not in str(exc.value)


def test_a_solver_that_is_not_installed_is_refused():
    missing = next(s for s in pink_ik.mink_ik.SOLVERS if s not in qpsolvers.available_solvers)
    with pytest.raises(ParameterError, match=rf"^`solver` '{missing}' is not installed; installed: [^\n]*$"):
        pink_ik.PinkParams(solver=missing)


def test_a_model_without_a_file_is_refused():
    arm = load_arm_from_string(DEFAULT_MODEL.read_text())
    with pytest.raises(ModelError, match="^pink reads the model file, and model '.*' has none$"):
        pink_ik.solve(Problem(arm))


def test_same_problem_same_path_bit_for_bit(arm):
    problem = Problem(arm, "links", references=Problem(arm).references[:21])
    a, b = pink_ik.solve(problem), pink_ik.solve(problem)
    assert np.array_equal(a.q, b.q) and a.message == b.message


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_pink_walks_the_seed_task_and_every_reference_meets_the_contract(arm, mode):
    problem = Problem(arm, mode)
    result = pink_ik.solve(problem)
    record, _ = run_method(problem, "pink")
    assert record["method"] == "pink" and record["success"] == result.success
    assert record["joint_references"] == result.q.tolist() and record["message"] == result.message
    assert record["params"] == pink_ik.PinkParams().record()
    assert len(result.iterations) == len(result.step_times) == len(result.q) - 1 + (not result.success)
    assert result.iterations.max() <= pink_ik.PinkParams().max_iterations
    # Every reference it returned meets the walk's contract up to where it stopped.
    assert problem.first_violation(result.q, partial=True) is None
    if result.success:
        assert record["failed_step"] is None and len(result.q) == problem.steps + 1
        assert problem.first_violation(result.q) is None
        assert record["total_joint_displacement"] == pytest.approx(task.total_joint_displacement(result.q))
    else:
        assert record["failed_step"] == len(result.q) and result.message.startswith(f"step {len(result.q)}: ")


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_pink_walks_the_seven_joint_chain_and_the_motion_verifies(seven, mode):
    problem = SpatialProblem(seven, mode)
    result = pink_ik.solve(problem)
    assert result.success, result.message
    assert result.q.shape == (problem.steps + 1, 7) and problem.first_violation(result.q) is None
    v = verify.verify_rollout(seven, simulate.rollout(seven, result.q), mode, references=problem.pose_references,
                              d0=problem.d0)
    assert v.ok, v.message


def test_a_step_of_pinks_own_past_its_limits_is_a_failure_not_an_error():
    # A generated iiwa task (tests/models/iiwa_pink_past_limit.xml) on which pink's integration leaves joint
    # 5's range by 1.03e-6 rad, past the 1e-6 its next solve_ik accepts: pink stops there.
    problem = SpatialProblem(load_spatial_arm(Path(__file__).parent / "models" / "iiwa_pink_past_limit.xml"), "ccp")
    record, _ = run_method(problem, "pink")
    assert not record["success"] and record["failure_kind"] is not None
    assert record["failed_step"] == 30 and "jumps" in record["message"]
