"""Headless clearance checks: bad joint paths are caught, between samples too; a good path passes."""

import dataclasses
import json
import math

import numpy as np
import pytest
from conftest import contour_arc_path

from mjredund import clearance, results, task
from mjredund.errors import ParameterError
from mjredund.requirements import REQUIREMENTS
from mjredund.simulate import rollout
from mjredund.solvers import METHODS
from mjredund.task import Problem
from mjredund.verify import verify_rollout

# What links mode's links keep over the executed motion with its default d0 [m].
EXECUTED_LINKS_CLEARANCE = REQUIREMENTS["links"].executed_link_need(REQUIREMENTS["links"].d0).value


def straight_arm(arm, offsets):
    """The stretched arm at angles ``offsets`` [rad] from the base–obstacle direction, ``(P, n)``."""
    bearing = math.atan2(*(arm.obstacle_centre - arm.base)[::-1]) - arm.base_yaw
    q = np.zeros((len(offsets), arm.n))
    q[:, 0] = bearing + np.asarray(offsets)
    return q


@pytest.fixture(scope="module")
def good(arm):
    q = contour_arc_path(arm)
    return q, rollout(arm, q)


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_good_path_passes(arm, good, mode):
    q, ro = good
    v = verify_rollout(arm, ro, mode, references=task.references(arm)[: len(q)])
    assert v.ok, v.message
    assert v.message.startswith("ok: ")
    assert v.contacts == 0 and v.contact_steps == 0
    # The executed minimum is MuJoCo's, over every physics step: no larger than at the samples.
    at_samples = clearance.link_distances(arm, q)[:, : arm.n - 1].min()
    assert EXECUTED_LINKS_CLEARANCE < v.min_link_clearance <= at_samples + 1e-5
    # The tool rides the contour; between samples its tip cuts the chord by only ~10 µm.
    assert v.min_tool_clearance == pytest.approx(clearance.link_distances(arm, q)[:, -1].min(), abs=5e-5)
    assert v.max_path_position_error < 1e-3 and v.max_path_orientation_error < math.radians(0.2)
    # References met to 1e-9 by the closed form: what remains is tracking (and θ0 at k = 0 is excluded).
    assert v.max_position_error < 1e-4 and v.max_orientation_error < math.radians(0.01)


def test_sweep_through_the_obstacle_is_caught(arm):
    q = straight_arm(arm, np.radians(np.arange(-30, 31, 3)))
    assert clearance.link_distances(arm, q)[:, 1].min() < 0  # some samples are inside already
    v = verify_rollout(arm, rollout(arm, q), "ccp")
    assert not v.ok
    assert v.contacts > 0 and v.min_link_clearance < 0
    assert v.message.startswith("link ") and " at t = " in v.message and "(step " in v.message


def test_cut_between_two_clear_samples_is_caught(arm):
    # Rest on one side, one step across, rest on the other side: every sample clear, the motion not.
    q = straight_arm(arm, np.radians([-14, -14, 14, 14]))
    at_samples = clearance.link_distances(arm, q)[:, : arm.n - 1]
    assert at_samples.min() > 0.01
    ro = rollout(arm, q)
    v = verify_rollout(arm, ro, "ccp")
    assert not v.ok
    assert v.contacts > 0 and v.min_link_clearance < 0
    assert v.min_link_clearance_step == 2  # the motion from reference 1 to reference 2
    assert ro.step_time < v.min_link_clearance_time < 2 * ro.step_time
    assert v.min_link_clearance_link in (2, 3)
    assert "touches the obstacle" in v.message and "(step 2)" in v.message


def test_links_mode_needs_its_margin_where_ccp_mode_passes(arm):
    # Held still 12.5° beside the obstacle: a few mm clear, below the links-mode 9.5 mm.
    q = straight_arm(arm, np.radians([12.5, 12.5, 12.5]))
    ro = rollout(arm, q)
    assert verify_rollout(arm, ro, "ccp").ok
    v = verify_rollout(arm, ro, "links")
    assert not v.ok and v.contacts == 0
    assert 0 < v.min_link_clearance < EXECUTED_LINKS_CLEARANCE
    assert v.message.startswith(f"link {v.min_link_clearance_link} clearance ")
    assert "t = 0.000 s (step 0)" in v.message and "required ≥ 9.5 mm (links mode)" in v.message


def test_the_executed_limit_follows_the_tasks_d0(arm):
    # Held still 12.5° beside the obstacle, 8.3 mm clear: d0 − 0.5 mm just below that passes, just above fails.
    ro = rollout(arm, straight_arm(arm, np.radians([12.5, 12.5, 12.5])))
    low = verify_rollout(arm, ro, "links").min_link_clearance
    for d0, ok in ((low + 0.4e-3, True), (low + 0.6e-3, False)):
        assert verify_rollout(arm, ro, "links", d0=d0).ok is ok
        record = {"success": True}  # the record's verdict through the Problem's d0
        results.attach_verification(Problem(arm, "links", d0=d0), record, ro)
        assert record["success"] is ok and record["sim"]["ok"] is ok
    assert record["message"].endswith(f"required ≥ {(low + 0.1e-3) * 1e3:g} mm (links mode)")
    # ccp mode's links only must not touch, whatever d0.
    assert verify_rollout(arm, ro, "ccp", d0=0.05).ok


def test_tracking_loss_is_named_with_time_and_step(arm, good):
    _, ro = good
    i = int(np.argmax(ro.time > 5.5 * ro.step_time))  # inside step 6
    for column, offset in ((0, 1.2e-3), (2, math.radians(0.25))):
        pose = ro.tool_pose.copy()
        pose[i, column] += offset
        v = verify_rollout(arm, dataclasses.replace(ro, tool_pose=pose), "ccp")
        assert not v.ok
        assert v.message.startswith(f"the servos could not follow the reference path at a step time of "
                                    f"{ro.step_time:g} s: the tool is ")
        assert f"off it at t = {ro.time[i]:.3f} s (step 6) (allowed 1 mm, 0.2°); try a longer step time" in v.message


def test_the_earliest_broken_requirement_is_named(arm, good):
    """Recorded data edited at two times: the message names the earlier one, with its link."""
    _, ro = good
    dist, contacts = ro.link_distances.copy(), ro.contacts.copy()
    late, early = int(np.argmax(ro.time > 30 * ro.step_time)), int(np.argmax(ro.time > 10.5 * ro.step_time))
    dist[late, 0], contacts[late, 0] = -2e-3, 1  # link 1 touches late
    dist[early, 2] = -1e-6  # link 3 just overlaps earlier, no contact reported
    v = verify_rollout(arm, dataclasses.replace(ro, link_distances=dist, contacts=contacts), "ccp")
    assert not v.ok and v.contacts == 1
    assert v.message.startswith(f"link 3 clearance -0.00 mm at t = {ro.time[early]:.3f} s (step 11)")
    assert (v.min_link_clearance, v.min_link_clearance_link) == (-2e-3, 1)
    assert v.min_link_clearance_time == ro.time[late] and v.min_link_clearance_step == 31


def test_sim_dict_has_the_spec_keys_and_is_json(arm, good):
    q, ro = good
    sim = verify_rollout(arm, ro, "ccp").to_sim_dict()
    for key in ("time", "qpos", "max_position_error", "max_orientation_error", "min_link_clearance",
                "min_tool_clearance", "contacts", "realtime_factor"):
        assert key in sim
    assert len(sim["time"]) == len(sim["qpos"]) == len(q)
    assert np.allclose(sim["time"], np.arange(len(q)) * ro.step_time)
    assert np.array_equal(np.array(sim["qpos"])[0], q[0])
    json.dumps(sim)


def test_clearance_mode_checked(arm, good):
    with pytest.raises(ParameterError) as exc:
        verify_rollout(arm, good[1], "capsules")
    assert str(exc.value) == "clearance_mode must be 'ccp' or 'links', got 'capsules'"


def test_references_shape_checked(arm, good):
    with pytest.raises(ParameterError) as exc:
        verify_rollout(arm, good[1], "ccp", references=np.zeros((3, 3)))
    assert str(exc.value) == f"references must have shape ({len(good[0])}, 3), got (3, 3)"


@pytest.mark.parametrize("mode", ["ccp", "links"])
@pytest.mark.parametrize("method", sorted(m for m in METHODS if METHODS[m].paper))
def test_every_method_executes_clear_and_on_track(arm, method, mode):
    """The seed task end to end: each strategy's references, rolled out and verified."""
    result = METHODS[method].solve(Problem(arm, clearance=mode), None, np.random.default_rng(0))
    assert result.success, result.message
    v = verify_rollout(arm, rollout(arm, result.q), mode, references=task.references(arm))
    assert v.ok, v.message
    assert v.contacts == 0
    assert v.min_link_clearance > (0 if mode == "ccp" else EXECUTED_LINKS_CLEARANCE)
    assert v.max_path_position_error < 1e-3 and v.max_path_orientation_error < math.radians(0.2)
