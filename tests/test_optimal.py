"""The optimal method: exact poses (MuJoCo), constraints, its cost, optimality against other paths."""

import numpy as np
import pytest

from mjredund import kinematics, selfmotion, solvers
from mjredund.clearance import MujocoProbe
from mjredund.errors import MjRedundError
from mjredund.model import DEFAULT_MODEL, load_arm, load_arm_from_string
from mjredund.solvers import optimal
from mjredund.task import MAX_JOINT_STEP, Problem, pose_error, wrap_angle

MODES = ("ccp", "links")


def _total(q: np.ndarray) -> float:
    return float(np.abs(np.diff(q, axis=0)).sum())


@pytest.fixture(scope="module")
def arm():
    return load_arm()


@pytest.fixture(scope="module")
def runs(arm):
    """One default plan per clearance mode (the expensive part, shared by the tests)."""
    return {mode: (Problem(arm, mode), optimal.plan(Problem(arm, mode))) for mode in MODES}


# --- the self-motion manifold ---------------------------------------------------------------

def test_self_motion_meets_the_pose_exactly(arm):
    rng = np.random.default_rng(3)
    refs = Problem(arm).references
    pose = refs[rng.integers(0, len(refs), 200)]
    q, ok = selfmotion.configurations(arm, pose, rng.uniform(-np.pi, np.pi, 200), rng.choice([1.0, -1.0], 200))
    assert ok.sum() > 50
    err = pose_error(kinematics.tool_pose(arm, q[ok]), pose[ok])
    assert np.abs(err).max() < 1e-12


def test_holding_keeps_the_joint_and_finds_the_configuration(arm):
    rng = np.random.default_rng(4)
    pose = Problem(arm).references[37]
    q, ok = selfmotion.configurations(arm, pose, rng.uniform(-1.0, 1.5, 40), rng.choice([1.0, -1.0], 40))
    q = q[ok]
    for joint in range(arm.n):
        theta1, elbow = selfmotion.holding(arm, pose, joint, q[:, joint])
        found, reach = selfmotion.configurations(arm, pose, theta1, elbow)
        assert reach.all()
        assert np.abs(wrap_angle(found[..., joint] - q[:, joint, None])).max() < 1e-12
        # One of the (up to) two solutions is the configuration the joint value came from.
        gap = np.abs(wrap_angle(found - q[:, None, :])).max(axis=-1).min(axis=1)
        assert gap.max() < 1e-12


# --- the optimum ----------------------------------------------------------------------------

@pytest.mark.parametrize("mode", MODES)
def test_cost_is_the_cost_of_its_path(runs, mode):
    problem, plan = runs[mode]
    assert plan.failed_step is None and plan.message == "ok"
    assert plan.q.shape == (problem.steps + 1, problem.arm.n)
    np.testing.assert_array_equal(plan.q[0], problem.arm.home)
    # The programme's own bookkeeping against Σ|Δθ| of the joint path it returns.
    assert plan.cost == pytest.approx(_total(plan.q), abs=1e-9)
    assert plan.cost <= plan.grid_cost + 1e-12


def test_solve_returns_the_plan_as_a_result(runs):
    problem, plan = runs["ccp"]
    result = optimal.solve(problem)
    assert result.success and result.message == "ok" and result.method == "optimal"
    np.testing.assert_array_equal(result.q, plan.q)  # deterministic
    assert len(result.step_times) == len(result.iterations) == problem.steps
    assert result.solve_time > 0
    assert result.params == {"grid": 90, "subslots": 16, "refine": True, "refine_tol": 1e-6, "tube": 8}


@pytest.mark.parametrize("mode", MODES)
def test_every_pose_is_exact_in_mujoco(runs, mode):
    problem, result = runs[mode]
    ev = MujocoProbe(problem.arm).evaluate(result.q)
    err = pose_error(ev["pose"][1:], problem.references[1:])
    assert np.abs(err).max() < 1e-9


@pytest.mark.parametrize("mode", MODES)
def test_constraints_hold_in_mujoco(runs, mode):
    problem, result = runs[mode]
    ev = MujocoProbe(problem.arm).evaluate(result.q)
    if mode == "links":
        assert ev["links"][1:, :-1].min() >= 0.010 - 1e-9
    else:
        assert ev["ccp"][1:].min() >= 0.015 - 1e-9
    assert ev["links"][1:, -1].min() >= -5e-4  # the tool rides on the contour
    assert np.abs(np.diff(result.q, axis=0)).max() <= MAX_JOINT_STEP + 1e-9


@pytest.mark.parametrize("mode", MODES)
def test_meets_the_issue_targets(runs, mode):
    # Issue 6: links ≤ 13.10 rad, ccp ≤ 12.50 rad (the paper's GA: 13.49 rad, CCPs only).
    assert _total(runs[mode][1].q) <= {"ccp": 12.50, "links": 13.10}[mode]


def _greedy_path(problem: Problem, samples: int = 3600) -> np.ndarray | None:
    """A feasible path built without the programme: at each step the cheapest feasible point of a
    fine θ1 sampling within the joint limit; None at a dead end."""
    arm = problem.arm
    theta1 = np.linspace(-np.pi, np.pi, samples, endpoint=False)
    path = [arm.home.astype(float)]
    for k in range(1, problem.steps + 1):
        q, ok = selfmotion.configurations(arm, problem.references[k], theta1[None, :],
                                          np.array([[1.0], [-1.0]]))
        q = q.reshape(-1, arm.n)[ok.ravel()]
        q = q[np.all(problem.distances(q) >= problem.d0, axis=-1)]
        step = wrap_angle(q - path[-1])
        allowed = np.abs(step).max(axis=1) <= MAX_JOINT_STEP
        if not allowed.any():
            return None
        cost = np.abs(step).sum(axis=1)
        cost[~allowed] = np.inf
        path.append(path[-1] + step[int(np.argmin(cost))])
    return np.array(path)


@pytest.mark.parametrize("mode", MODES)
def test_not_worse_than_a_greedy_path(runs, mode):
    problem, result = runs[mode]
    greedy = _greedy_path(problem)
    assert greedy is not None, "the greedy comparison path ran into a dead end"
    assert np.abs(pose_error(kinematics.tool_pose(problem.arm, greedy[1:]), problem.references[1:])).max() < 1e-9
    assert _total(result.q) <= _total(greedy)


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("method", [m for m in solvers.METHODS if solvers.METHODS[m].paper])
def test_not_worse_than_any_other_method(runs, mode, method):
    problem = runs[mode][0]
    other = solvers.METHODS[method].solve(problem, None, np.random.default_rng(0))
    assert other.success, other.message
    assert _total(runs[mode][1].q) <= _total(other.q) + 1e-9


@pytest.mark.parametrize("mode", MODES)
def test_a_finer_grid_is_never_worse(runs, mode):
    problem, fine = runs[mode]
    coarse = optimal.plan(problem, optimal.OptimalParams(grid=45))  # every node of it is one at 90
    # Up to the refinement's resolution (refine_tol = 1e-6 rad in θ1).
    assert fine.cost <= coarse.cost + 1e-6


def test_refinement_off_returns_the_grid_optimum(runs):
    problem, refined = runs["ccp"]
    raw = optimal.plan(problem, optimal.OptimalParams(refine=False))
    assert raw.passes == 0 and raw.cost == raw.grid_cost
    assert raw.cost == pytest.approx(refined.grid_cost, abs=1e-12)
    assert raw.cost == pytest.approx(_total(raw.q), abs=1e-9)



def test_an_infeasible_task_fails_at_the_step_that_cannot_be_reached(arm):
    result = optimal.solve(Problem(arm, "links", d0=0.03))  # a clearance no configuration keeps at some step
    assert not result.success
    k = result.failed_step
    assert k is not None and result.message.startswith(f"step {k}: no configuration meets the pose")
    assert len(result.q) == k  # steps 0 … k − 1
    assert len(result.step_times) == k


def _five_link_xml() -> str:
    """The seed arm with its tool split into two links of 25 mm; home (joint 5 at 0) is unchanged."""
    xml = DEFAULT_MODEL.read_text()
    old = """            <geom name="link4" class="tool" fromto="0 0 0 0.045 0 0"/>
            <site name="ee" pos="0.05 0 0"/>"""
    new = """            <geom name="link4" class="link" fromto="0 0 0 0.025 0 0"/>
            <body name="link5" pos="0.025 0 0">
              <joint name="joint5"/>
              <geom name="link5" class="tool" fromto="0 0 0 0.020 0 0"/>
              <site name="ee" pos="0.025 0 0"/>
            </body>"""
    assert old in xml
    xml = xml.replace(old, new)
    xml = xml.replace('<position name="joint4" joint="joint4" class="planar4r"/>',
                      '<position name="joint4" joint="joint4" class="planar4r"/>\n'
                      '    <position name="joint5" joint="joint5" class="planar4r"/>')
    return xml.replace('qpos="0.72 5.49 5.55 3.93" ctrl="0.72 5.49 5.55 3.93"',
                       'qpos="0.72 5.49 5.55 3.93 0" ctrl="0.72 5.49 5.55 3.93 0"')


def test_refuses_another_degree_of_redundancy():
    arm5 = load_arm_from_string(_five_link_xml(), "planar5r")
    assert arm5.n == 5
    with pytest.raises(MjRedundError) as err:
        optimal.solve(Problem(arm5, "ccp"))
    assert str(err.value) == (
        "the self-motion manifold is parameterised for one degree of redundancy (n − m = 1: 4 joints "
        "for the planar pose task); model 'planar5r' has 5 joints (n − m = 2)")
