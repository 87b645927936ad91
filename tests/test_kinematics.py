"""Batch FK and Jacobians against MuJoCo and finite differences, for the seed arm and a 5-link arm."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from mjredund import kinematics

ARMS = ["arm", "arm5"]


def _mujoco_site(arm, q, site):
    data = mujoco.MjData(arm.model)
    data.qpos[arm.qpos_adr] = q
    mujoco.mj_kinematics(arm.model, data)
    mujoco.mj_comPos(arm.model, data)  # mj_jacSite is wrong after mj_kinematics alone
    jacp, jacr = np.zeros((3, arm.model.nv)), np.zeros((3, arm.model.nv))
    mujoco.mj_jacSite(arm.model, data, jacp, jacr, site)
    xmat = data.site_xmat[site]
    return data.site_xpos[site].copy(), math.atan2(xmat[3], xmat[0]), jacp[:, arm.dof_adr], jacr[:, arm.dof_adr]


@pytest.fixture(params=ARMS)
def any_arm(request):
    return request.getfixturevalue(request.param)


def _random_q(arm, count=20, seed=0):
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, (count, arm.n)) + arm.home


def test_tool_pose_and_jacobian_equal_mujoco(any_arm):
    q = _random_q(any_arm)
    pose = kinematics.tool_pose(any_arm, q)
    jac = kinematics.pose_jacobian(any_arm, q)
    for qi, pi, ji in zip(q, pose, jac, strict=True):
        pos, angle, jacp, jacr = _mujoco_site(any_arm, qi, any_arm.ee_site_id)
        np.testing.assert_allclose(pi[:2], pos[:2], atol=1e-12)
        assert math.remainder(pi[2] - angle, 2 * math.pi) == pytest.approx(0, abs=1e-12)
        np.testing.assert_allclose(ji[:2], jacp[:2], atol=1e-12)
        np.testing.assert_allclose(ji[2], jacr[2], atol=1e-12)


def test_ccp_positions_and_jacobian_equal_mujoco(any_arm):
    q = _random_q(any_arm, seed=1)
    pts = kinematics.ccp_positions(any_arm, q)
    jac = kinematics.ccp_jacobian(any_arm, q)
    for qi, pi, ji in zip(q, pts, jac, strict=True):
        for c, site in enumerate(any_arm.ccp_site_ids):
            pos, _, jacp, _ = _mujoco_site(any_arm, qi, site)
            np.testing.assert_allclose(pi[c], pos[:2], atol=1e-12)
            np.testing.assert_allclose(ji[c], jacp[:2], atol=1e-12)


def test_joint_positions_equal_mujoco_body_origins(any_arm):
    q = _random_q(any_arm, seed=2)
    pts = kinematics.joint_positions(any_arm, q)
    data = mujoco.MjData(any_arm.model)
    for qi, pi in zip(q, pts, strict=True):
        data.qpos[any_arm.qpos_adr] = qi
        mujoco.mj_kinematics(any_arm.model, data)
        np.testing.assert_allclose(pi[:-1], data.xpos[any_arm.body_ids, :2], atol=1e-12)
        np.testing.assert_allclose(pi[-1], data.site_xpos[any_arm.ee_site_id, :2], atol=1e-12)


def test_jacobians_match_central_differences(any_arm):
    q = _random_q(any_arm, count=5, seed=3)
    h = 1e-6
    for qi in q:
        num_pose = np.empty((3, any_arm.n))
        num_ccp = np.empty((len(any_arm.ccp_links), 2, any_arm.n))
        for j in range(any_arm.n):
            dq = np.zeros(any_arm.n)
            dq[j] = h
            num_pose[:, j] = (kinematics.tool_pose(any_arm, qi + dq) - kinematics.tool_pose(any_arm, qi - dq)) / (2 * h)
            num_ccp[..., j] = (kinematics.ccp_positions(any_arm, qi + dq)
                               - kinematics.ccp_positions(any_arm, qi - dq)) / (2 * h)
        np.testing.assert_allclose(kinematics.pose_jacobian(any_arm, qi), num_pose, atol=1e-8)
        np.testing.assert_allclose(kinematics.ccp_jacobian(any_arm, qi), num_ccp, atol=1e-8)


def test_batch_equals_one_at_a_time(arm):
    q = _random_q(arm, count=7, seed=4)
    batch = kinematics.pose_jacobian(arm, q)
    for i, qi in enumerate(q):
        np.testing.assert_array_equal(kinematics.pose_jacobian(arm, qi), batch[i])
    assert kinematics.joint_positions(arm, q.reshape(7, 1, arm.n)).shape == (7, 1, arm.n + 1, 2)
