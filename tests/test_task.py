"""The task contract: the references of eq. 25, the pose error, and the one check of a path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjredund import clearance, kinematics
from mjredund.errors import ParameterError
from mjredund.task import (
    DEFAULT_D0,
    Problem,
    pose_error,
    references,
    within_tolerance,
    wrap_angle,
)


def test_references_ride_the_contour_pointing_at_the_centre(arm):
    ref = references(arm)
    assert ref.shape == (121, 3)
    rel = ref[:, :2] - arm.obstacle_centre
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), arm.obstacle_radius, atol=1e-15)
    # Tool orientation φ_d points from the tip at the centre: opposite to the radius vector.
    heading = np.stack([np.cos(ref[:, 2]), np.sin(ref[:, 2])], axis=1)
    np.testing.assert_allclose(heading, -rel / arm.obstacle_radius, atol=1e-12)
    np.testing.assert_allclose(ref[-1, 2] - ref[0, 2], 2 * math.pi, atol=1e-12)


def test_home_is_about_a_millimetre_off_its_reference(arm):
    err = pose_error(kinematics.tool_pose(arm, arm.home), references(arm)[0])
    assert 0.5e-3 < np.hypot(err[0], err[1]) < 1.5e-3
    assert abs(err[2]) < math.radians(2)


def test_pose_error_wraps_the_angle():
    ref = np.array([0.0, 0.0, 5 * math.pi])
    pose = np.array([0.0005, -0.0005, math.pi + math.radians(0.05)])
    err = pose_error(pose, ref)
    assert err[2] == pytest.approx(math.radians(0.05))
    assert within_tolerance(err)
    assert not within_tolerance(err + np.array([0, 0.002, 0]))
    assert wrap_angle(math.pi) == pytest.approx(-math.pi)
    assert not within_tolerance(np.array([0.0, 0.0, math.radians(0.11)]))


@pytest.fixture(scope="module")
def exact_path(arm):
    """A path that meets every reference's pose exactly (the optimum's closed form), clear in both modes
    for its first 40 steps; ``contour_arc_path`` in conftest."""
    from conftest import contour_arc_path

    return contour_arc_path(arm, 40)


def test_a_clear_path_passes_and_a_short_one_is_incomplete(arm, exact_path):
    for mode in ("ccp", "links"):
        problem = Problem(arm, mode, references=references(arm)[:41])
        assert problem.first_violation(exact_path) is None
        broken = problem.first_violation(exact_path[:30])
        assert (broken.kind, broken.message) == ("incomplete", "only 29 of 40 steps were solved")
        assert problem.first_violation(exact_path[:30], partial=True) is None


def test_each_requirement_names_its_step(arm, exact_path):
    problem = Problem(arm, "links", references=references(arm)[:41])
    off = exact_path.copy()
    off[7, 0] += 0.02  # the pose at step 7 moves ~2 mm
    v = problem.first_violation(off)
    assert (v.step, v.kind) == (7, "pose") and v.message.startswith("step 7: pose error (") \
        and v.message.endswith("exceeds ε_d")
    jump = exact_path.copy()
    jump[12:, 1] += 2 * math.pi  # the same poses, but joint 2 turns a full circle between 11 and 12
    v = problem.first_violation(jump)
    assert v.step == 12 and v.kind == "jump" and v.message.startswith("step 12: a joint jumps 36")
    assert v.message.endswith("° (at most 10° between references)")


def test_the_requirement_of_each_mode_is_its_d0_and_links_not_touching(arm, exact_path):
    q = exact_path
    ccp = clearance.ccp_distances(arm, q[1:]).min()
    links = clearance.link_distances(arm, q[1:])[:, :-1].min()
    refs = references(arm)[:41]
    # Just above and just below each mode's measured minimum.
    assert Problem(arm, "ccp", d0=ccp - 1e-6, references=refs).first_violation(q) is None
    v = Problem(arm, "ccp", d0=ccp + 1e-4, references=refs).first_violation(q)
    assert v.kind == "ccp_clearance" and "CCP" in v.message and f"needs ≥ {(ccp + 1e-4) * 1e3:g} mm" in v.message
    assert Problem(arm, "links", d0=links - 1e-6, references=refs).first_violation(q) is None
    v = Problem(arm, "links", d0=links + 1e-4, references=refs).first_violation(q)
    assert v.kind == "link_clearance" and v.message.startswith(f"step {v.step}: link ")
    # The margin agrees with the check: its sign is whether the configuration meets the requirement.
    for mode in ("ccp", "links"):
        p = Problem(arm, mode, references=refs)
        assert np.all(p.clearance_margin(q[1:]) >= 0) == (p.first_violation(q) is None)


def test_ccp_mode_also_refuses_a_touching_link(arm):
    """Joint 3 at the obstacle's centre: links 2 and 3 run into it while both CCPs stay clear of it."""
    a = math.acos(0.1 / 0.12)  # the isosceles triangle base – joint 2 – joint 3 = (0.2, 0)
    q = np.array([[a, -2 * a, a, 0.0]] * 2)  # at rest there: a path of one step
    assert clearance.ccp_distances(arm, q[1]).min() > 0.015  # the paper's requirement alone would pass
    problem = Problem(arm, "ccp", references=kinematics.tool_pose(arm, q))
    v = problem.first_violation(q)
    assert v.kind == "link_contact" and v.message.startswith("step 1: link 2 touches the obstacle (")


def test_d0_defaults_per_mode_and_is_checked(arm):
    assert Problem(arm, "ccp").d0 == DEFAULT_D0["ccp"] and Problem(arm, "links").d0 == DEFAULT_D0["links"]
    for bad in (0, -0.01, math.nan, True):
        with pytest.raises(ParameterError, match="^`d0` must be a positive length"):
            Problem(arm, "ccp", d0=bad)
    with pytest.raises(ParameterError, match="^clearance mode must be one of ccp, links, not 'tool'"):
        Problem(arm, "tool")
