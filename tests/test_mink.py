"""mink as a method: its planning copy expresses each mode's clearance faithfully, its defaults are mink's,
and through the command line it is walked, rolled out and verified like every other method."""

from __future__ import annotations

import inspect
import json
import re

import mink
import mujoco
import numpy as np
import pytest
import qpsolvers

from mjredund import clearance, cli, kinematics
from mjredund.errors import ParameterError
from mjredund.solvers import METHODS, mink_ik
from mjredund.task import Problem


def test_the_planning_copy_guards_link_1_and_the_user_model_is_untouched(arm):
    ngeom = arm.model.ngeom
    model = mink_ik.planning_model(arm)
    pairs = mink.CollisionAvoidanceLimit(model, [([f"link{i + 1}" for i in range(arm.n - 1)], ["obstacle"])])
    names = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) for pair in pairs.geom_id_pairs for g in pair}
    assert names == {"link1", "link2", "link3", "obstacle"}
    assert model.body(mink_ik.OBSTACLE.format("obstacle")).mocapid[0] >= 0
    # On the model as given, mink drops link 1 (its parent, the world, holds the obstacle).
    given = mink.CollisionAvoidanceLimit(arm.model, [(["link1", "link2", "link3"], ["obstacle"])])
    assert len(given.geom_id_pairs) == 2
    assert arm.model.ngeom == ngeom


def test_the_planning_copy_measures_what_the_task_measures(arm):
    """Faithful in both modes: link distances, the tool pose, and each CCP sphere's distance plus its
    radius (the CCP's d_p) in the copy equal the task's closed forms."""
    model = mink_ik.planning_model(arm)
    data = mujoco.MjData(model)
    obstacle = model.geom("obstacle").id
    links = [model.geom(f"link{i + 1}").id for i in range(arm.n - 1)]
    spheres = [model.geom(mink_ik.CCP_GEOM.format(i + 1)).id for i in range(len(arm.ccp_site_ids))]
    for qt in np.random.default_rng(3).uniform(-np.pi, np.pi, (50, arm.n)):
        data.qpos[:] = qt
        mujoco.mj_kinematics(model, data)
        d_links = [mujoco.mj_geomDistance(model, data, g, obstacle, 1.0, None) for g in links]
        d_ccp = [mujoco.mj_geomDistance(model, data, g, obstacle, 1.0, None) + mink_ik.CCP_RADIUS for g in spheres]
        closed = clearance.link_distances(arm, qt)[:-1]
        clear = closed > 0  # MuJoCo's penetration depth is its collider's estimate, the distance is exact
        assert np.allclose(np.array(d_links)[clear], closed[clear], atol=1e-9)
        assert np.allclose(d_ccp, clearance.ccp_distances(arm, qt), atol=1e-9)
        assert np.allclose(data.site("ee").xpos[:2], kinematics.tool_pose(arm, qt)[:2], atol=1e-12)


@pytest.mark.parametrize(("mode", "message", "total"), [
    ("ccp", "step 104: CCP 2 is 13.96 mm from the obstacle, needs ≥ 15 mm", 12.15),
    ("links", "step 101: link 3 is 9.18 mm from the obstacle, needs ≥ 10 mm", 11.92)])
def test_the_seed_task_figures_of_the_module_docstring(arm, mode, message, total):
    result = mink_ik.solve(Problem(arm, mode))
    assert result.message == message
    assert round(float(np.abs(np.diff(result.q, axis=0)).sum()), 2) == total
    assert result.iterations.max() == 1


def test_defaults_are_minks_own_where_it_has_one():
    solve_ik = inspect.signature(mink.solve_ik).parameters
    limit = inspect.signature(mink.CollisionAvoidanceLimit).parameters
    params = mink_ik.MinkParams()
    assert params.damping == solve_ik["damping"].default
    assert params.detection_distance == limit["collision_detection_distance"].default
    assert params.collision_gain == limit["gain"].default


def test_a_solver_that_is_not_installed_is_refused():
    missing = next(s for s in mink_ik.SOLVERS if s not in qpsolvers.available_solvers)
    with pytest.raises(ParameterError) as exc:
        mink_ik.MinkParams(solver=missing)
    assert str(exc.value).startswith(f"`solver` '{missing}' is not installed; installed: ")


def test_same_problem_same_path_bit_for_bit(arm):
    problem = Problem(arm, "links", references=Problem(arm).references[:21])
    a, b = mink_ik.solve(problem), mink_ik.solve(problem)
    assert np.array_equal(a.q, b.q) and a.message == b.message


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_mink_is_walked_rolled_out_and_verified_through_the_command_line(capsys, tmp_path, mode, arm):
    path = tmp_path / "mink.json"
    code = cli.main(["--method", "mink", "--clearance", mode, "--json", str(path), "--quiet"])
    _, err = capsys.readouterr()
    record = json.loads(path.read_text())
    assert METHODS["mink"].paper is False
    assert code == (0 if record["success"] else 1)
    q = np.array(record["joint_references"])
    # The verdict is the task's own check: mink's d0 is the mode's, and where it broke it the walk stopped.
    broken = Problem(arm, mode).first_violation(q)
    if record["success"]:
        assert broken is None and len(q) == arm.contour_steps + 1
    else:
        assert re.search(rf"^mink: FAILED: step {len(q)}: ", err, re.M)
        assert broken is not None and broken.kind == "incomplete"  # the steps it kept are sound
    assert record["d0"] == Problem(arm, mode).d0
    # Rolled out and verified over every reference it reached.
    sim = record["sim"]
    assert len(sim["qpos"]) == len(q) and sim["ok"], sim["message"]
    assert sim["contacts"] == 0
