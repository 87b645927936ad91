"""Closed-form link and CCP clearance against MuJoCo, and its gradients against finite differences."""

from __future__ import annotations

import numpy as np
import pytest

from mjredund import clearance
from mjredund.clearance import MujocoProbe


def _random_q(arm, count, seed):
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, (count, arm.n))


@pytest.mark.parametrize("which", ["arm", "arm5"])
def test_closed_form_link_distance_equals_mj_geomDistance_when_separated(which, request):
    arm = request.getfixturevalue(which)
    probe = MujocoProbe(arm)
    q = _random_q(arm, 300, seed=5)
    closed = clearance.link_distances(arm, q)
    checked = 0
    for qi, ci in zip(q, closed, strict=True):
        probe.set(qi)
        mj = probe.link_distances()
        sep = ci > 1e-4
        np.testing.assert_allclose(ci[sep], mj[sep], atol=1e-9)
        checked += int(sep.sum())
    assert checked > 300


def test_pose_through_the_obstacle_is_negative(arm):
    # Links 1 and 2 straight along x: link 2 runs through the obstacle centre (0.2, 0).
    q = np.array([0.0, 0.0, np.pi / 2, 0.0])
    closed = clearance.link_distances(arm, q)
    probe = MujocoProbe(arm)
    probe.set(q)
    mj = probe.link_distances()
    assert closed[1] == pytest.approx(-0.035)
    assert mj[1] < 0
    data = arm.make_data(q)  # mj_forward runs collision detection
    assert 1 in probe.link_contacts(data)


def test_ccp_distances_equal_mujoco_sites(arm):
    probe = MujocoProbe(arm)
    q = _random_q(arm, 20, seed=6)
    for qi in q:
        probe.set(qi)
        np.testing.assert_allclose(clearance.ccp_distances(arm, qi), probe.ccp_distances(), atol=1e-12)


def test_distance_gradients_match_finite_differences(arm):
    q = _random_q(arm, 30, seed=7)
    h = 1e-7
    for qi in q:
        for f, grad in ((clearance.ccp_distances, clearance.ccp_distance_gradient),
                        (clearance.link_distances, clearance.link_distance_gradient)):
            num = np.stack([(f(arm, qi + h * e) - f(arm, qi - h * e)) / (2 * h) for e in np.eye(arm.n)], axis=-1)
            np.testing.assert_allclose(grad(arm, qi), num, atol=1e-6)


def test_home_tool_touches_the_contour(arm):
    tool = clearance.link_distances(arm, arm.home)[-1]
    # θ0 is rounded in the paper: its tip is about 0.9 mm inside the contour.
    assert -1.5e-3 < tool < 0
