"""The references of eq. 25 and the pose error's angle wrap-around."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mjredund import kinematics
from mjredund.task import TOLERANCE, pose_error, references, within_tolerance, wrap_angle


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
    assert TOLERANCE[2] == pytest.approx(math.radians(0.1))
