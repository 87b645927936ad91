"""mink on the seven-joint arms: its planning copy guards every (guard × obstacle) pair, the table's too,
and measures what the task measures; it walks both arms in both modes with the pose within ε_d, its
defaults give the module docstring's figures on the flagship tasks, and run.py runs it."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import mink
import mujoco
import numpy as np
import pytest

from mjredund import arms, clearance, cli
from mjredund.requirements import CAPSULES, LINK_TOUCH_MARGIN
from mjredund.solvers import mink_ik
from mjredund.spatial_task import SPATIAL_POSE, SpatialProblem, load_spatial_arm

MODELS = Path(__file__).resolve().parents[1] / "models"
ARMS = ["panda", "iiwa"]


@pytest.fixture(scope="module", params=ARMS)
def spatial(request):
    return load_spatial_arm(MODELS / f"{request.param}.xml")


def geom_names(model, ids) -> set[str]:
    return {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, int(g)) for g in ids}


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_every_guard_meets_every_obstacle_the_table_too(spatial, mode):
    problem = SpatialProblem(spatial, mode)
    model = mink_ik.planning_model(spatial)
    obstacles = geom_names(spatial.model, spatial.obstacle_geom_ids)
    assert obstacles == {"obstacle", "table"}
    capsules = sorted(geom_names(spatial.model, CAPSULES.members(spatial)[1]))
    spheres = [mink_ik.CCP_GEOM.format(i + 1) for i in range(len(spatial.ccp_site_ids))]
    expected = {"links": [(capsules, problem.d0)],
                "ccp": [(spheres, problem.d0 - mink_ik.CCP_RADIUS), (capsules, LINK_TOUCH_MARGIN)]}[mode]
    groups = mink_ik.guarded_pairs(problem)
    assert [(sorted(g), set(o), m) for g, o, m in groups] == [(g, obstacles, m) for g, m in expected]
    # A safety margin moves every minimum distance out by itself, and nothing else.
    wider = mink_ik.guarded_pairs(problem, 0.003)
    assert [(g, o) for g, o, _ in wider] == [(g, o) for g, o, _ in groups]
    assert [m for *_, m in wider] == [m + 0.003 for *_, m in groups]
    for guarded, obstacle_names, _ in groups:
        limit = mink.CollisionAvoidanceLimit(model, [(guarded, obstacle_names)])
        pairs = {frozenset(geom_names(model, p)) for p in limit.geom_id_pairs}
        # mink's filter keeps every pair, link 1 (whose parent is the world) and the table included.
        assert pairs == {frozenset(p) for p in itertools.product(guarded, obstacle_names)}
        assert len(limit.geom_id_pairs) == len(guarded) * 2


def test_the_planning_copy_measures_what_the_task_measures(spatial):
    """At random configurations the copy's distances to the nearest obstacle (capsules; CCP spheres plus
    their radius) and its ee site equal the task's numpy reference; at some of them the table is the
    nearer obstacle, so its pairs are measured too."""
    model = mink_ik.planning_model(spatial)
    data = mujoco.MjData(model)
    obstacles = [model.geom(name).id for name in ("obstacle", "table")]
    capsules = [model.geom(n).id for n in sorted(geom_names(spatial.model, CAPSULES.members(spatial)[1]),
                                                 key=lambda n: int(n.removeprefix("link")))]
    spheres = [model.geom(mink_ik.CCP_GEOM.format(i + 1)).id for i in range(len(spatial.ccp_site_ids))]
    qadr = [model.joint(mujoco.mj_id2name(spatial.model, mujoco.mjtObj.mjOBJ_JOINT, int(j))).qposadr[0]
            for j in spatial.joint_ids]
    low, high = spatial.joint_ranges.T
    table_nearer = 0
    for qt in np.random.default_rng(4).uniform(low, high, (40, spatial.n)):
        data.qpos[qadr] = qt
        mujoco.mj_kinematics(model, data)
        each = np.array([[mujoco.mj_geomDistance(model, data, g, o, 2.0, None) for o in obstacles] for g in capsules])
        closed = clearance.split(spatial.link_distances(qt))[0]
        clear = closed > 0  # MuJoCo's penetration depth is its collider's estimate, the distance is exact
        np.testing.assert_allclose(each.min(axis=1)[clear], closed[clear], rtol=0, atol=1e-8)
        table_nearer += int(np.any(clear & (each[:, 1] < each[:, 0])))
        d_ccp = [min(mujoco.mj_geomDistance(model, data, g, o, 2.0, None) for o in obstacles) + mink_ik.CCP_RADIUS
                 for g in spheres]
        np.testing.assert_allclose(d_ccp, spatial.ccp_distances(qt), rtol=0, atol=1e-8)
        np.testing.assert_allclose(SPATIAL_POSE.of_site(data.site("ee").xpos, data.site("ee").xmat),
                                   SPATIAL_POSE.at(spatial, qt), rtol=0, atol=1e-12)
    assert table_nearer > 0


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_mink_walks_a_few_steps_of_each_arm_within_eps_d(spatial, mode):
    full = SpatialProblem(spatial, mode)
    problem = SpatialProblem(spatial, mode, pose_references=full.pose_references[:6])
    assert arms.why_not("mink", problem) is None
    result = mink_ik.solve(problem)
    assert result.success, result.message
    assert result.q.shape == (6, 7) and problem.first_violation(result.q) is None
    errors = problem.pose_error(result.q[1:], np.arange(1, 6))
    assert np.all(np.abs(errors) <= problem.tolerance)
    again = mink_ik.solve(problem)
    assert np.array_equal(again.q, result.q)


@pytest.mark.parametrize(("name", "mode", "params", "message", "total"), [
    ("panda", "ccp", {}, "step 35: link 4 touches the obstacle (-5.72 mm)", 7.57),
    ("panda", "links", {}, "step 33: link 4 is 8.87 mm from the obstacle, needs ≥ 10 mm", 7.23),
    ("panda", "ccp", {"dt": 1.0, "detection_distance": 0.02}, "ok", 13.68),
    ("panda", "links", {"dt": 1.0, "detection_distance": 0.02}, "ok", 14.04),
    ("iiwa", "ccp", {}, "ok", 6.62),
    ("iiwa", "links", {}, "ok", 6.62),
])
def test_the_flagship_figures_of_the_module_docstring(name, mode, params, message, total):
    problem = SpatialProblem(load_spatial_arm(MODELS / f"{name}.xml"), mode)
    result = mink_ik.solve(problem, mink_ik.MinkParams(**params))
    assert result.message == message
    assert round(float(np.abs(np.diff(result.q, axis=0)).sum()), 2) == total
    assert result.iterations.max() <= 2
    if result.success:
        assert problem.first_violation(result.q) is None


def test_a_safety_margin_keeps_the_links_that_much_farther_off():
    # The Panda's links task, whose link 4 passes nearest the post (10.06 mm at dt 1 with no margin).
    problem = SpatialProblem(load_spatial_arm(MODELS / "panda.xml"), "links")
    least = {}
    for margin in (0.0, 0.005):
        params = mink_ik.MinkParams(dt=1.0, detection_distance=0.02, safety_margin=margin)
        result = mink_ik.solve(problem, params)
        assert result.success, result.message
        least[margin] = clearance.split(problem.arm.link_distances(result.q))[0].min()
    assert problem.d0 <= least[0.0] < problem.d0 + 0.001
    assert problem.d0 + 0.005 <= least[0.005] < problem.d0 + 0.006


def test_run_py_runs_mink_on_the_panda(capsys, tmp_path):
    record_path = tmp_path / "mink.json"
    code = cli.main(["--model", str(MODELS / "panda.xml"), "--method", "mink", "--param", "dt=1", "--param",
                     "detection_distance=0.02", "--json", str(record_path), "--quiet"])
    _, err = capsys.readouterr()
    assert (code, err) == (0, "")
    record = json.loads(record_path.read_text())
    assert record["method"] == "mink" and record["success"]
    assert record["sim"]["ok"] and record["sim"]["contacts"] == 0
    # With its defaults it stops where the walk finds d0 broken, and says so in one line.
    code = cli.main(["--model", str(MODELS / "panda.xml"), "--method", "mink", "--no-sim", "--quiet"])
    _, err = capsys.readouterr()
    assert (code, err) == (1, "mink: FAILED: step 35: link 4 touches the obstacle (-5.72 mm)\n")
