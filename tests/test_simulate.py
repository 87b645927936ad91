"""Rollout: start at rest, smooth targets, recording aligned with the state, tracking within spec."""

import copy
import dataclasses
import math

import mujoco
import numpy as np
import pytest
from conftest import contour_arc_path

from mjredund import clearance, kinematics, task
from mjredund.clearance import MujocoProbe
from mjredund.errors import MjRedundError, ParameterError
from mjredund.simulate import DEFAULT_STEP_TIME, actuator_targets, reference_path, rollout


def waving_path(arm, steps=60):
    """Large joint moves (up to ~8° a step) with the arm pointing away from the obstacle."""
    k = np.arange(steps + 1)[:, None]
    amp = np.array([0.6, 0.6, 0.55, 0.5])
    freq = np.array([1.0, 1.5, 2.0, 2.5]) * 2 * np.pi / steps
    return np.array([np.pi, 0.3, -0.4, 0.5]) + amp * np.sin(freq * k)


def path_errors(arm, ro):
    """Executed tool pose against FK of the interpolated joint reference, at every physics step."""
    ref = kinematics.tool_pose(arm, reference_path(ro.q_refs, ro.step_time, ro.time))
    err = task.pose_error(ro.tool_pose, ref)
    return np.linalg.norm(err[:, :2], axis=1), np.abs(err[:, 2])


@pytest.fixture(scope="module")
def arc(arm):
    q = contour_arc_path(arm)
    return q, rollout(arm, q)


def test_contour_arc_is_a_clear_motion(arm, arc):
    q, _ = arc
    assert np.abs(np.diff(q, axis=0)).max() < task.MAX_JOINT_STEP
    assert clearance.link_distances(arm, q)[:, :3].min() > 0.012
    err = task.pose_error(kinematics.tool_pose(arm, q[1:]), task.references(arm)[1 : len(q)])
    assert np.abs(err).max() < 1e-9


def test_starts_at_rest_at_the_first_reference(arm, arc):
    q, ro = arc
    assert np.array_equal(ro.qpos[0], q[0])
    assert np.array_equal(ro.ctrl[0], q[0])
    assert ro.time[0] == 0.0
    assert ro.time[-1] == pytest.approx((len(q) - 1) * DEFAULT_STEP_TIME)
    assert np.allclose(np.diff(ro.time), arm.model.opt.timestep)


def test_replaying_ctrl_alone_reproduces_the_motion(arm, arc):
    """Only ctrl drives the simulation: stepping a fresh MjData with the recorded ctrl gives qpos bit for bit."""
    q, ro = arc
    data = mujoco.MjData(arm.model)
    data.qpos[arm.qpos_adr] = q[0]
    for i in range(len(ro.time) - 1):
        assert np.array_equal(data.qpos[arm.qpos_adr], ro.qpos[i]), i
        data.ctrl[arm.actuator_ids] = ro.ctrl[i]
        mujoco.mj_step(arm.model, data)


def test_recording_describes_the_recorded_state(arm, arc):
    """Tool pose, distances and contacts at sample i belong to qpos[i], not to the next state."""
    _, ro = arc
    probe = MujocoProbe(arm)
    rng = np.random.default_rng(4)
    for i in rng.choice(len(ro.time), 25, replace=False):
        probe.set(ro.qpos[i])
        assert np.allclose(probe.link_distances(), ro.link_distances[i], atol=1e-12)
        assert np.allclose(task.pose_error(probe.tool_pose(), ro.tool_pose[i]), 0, atol=1e-12)
    assert not ro.contacts.any()


def test_reference_path_passes_the_samples_smoothly(arm):
    q = waving_path(arm, steps=12)
    st = 0.05
    assert np.allclose(reference_path(q, st, np.arange(len(q)) * st), q, atol=1e-12)
    # C² at the interior knots: one-sided differences agree on both sides.
    eps = 1e-5
    for k in range(1, len(q) - 1):
        t = k * st + np.array([-2 * eps, -eps, 0, eps, 2 * eps])
        p = reference_path(q, st, t)
        left_v, right_v = (p[2] - p[1]) / eps, (p[3] - p[2]) / eps
        assert np.allclose(left_v, right_v, atol=1e-3 * (1 + np.abs(left_v).max()))
        left_a = (p[2] - 2 * p[1] + p[0]) / eps**2
        right_a = (p[4] - 2 * p[3] + p[2]) / eps**2
        assert np.allclose(left_a, right_a, rtol=2e-2, atol=2e-2 * np.abs(left_a).max() + 1e-3)
    # At rest at both ends.
    for t0, sign in ((0.0, 1), ((len(q) - 1) * st, -1)):
        p = reference_path(q, st, t0 + sign * np.array([0, eps]))
        assert np.abs(p[1] - p[0]).max() / eps < 1e-3


def test_reference_path_is_exact_on_a_ramp(arm):
    q = np.linspace(0, 1, 9)[:, None] * np.array([1.0, -2.0, 0.5, 3.0])
    t = np.linspace(0.05, 0.35, 97)  # interior segments only
    assert np.allclose(reference_path(q, 0.05, t), (t / 0.4)[:, None] * q[-1], atol=1e-12)


def test_targets_have_no_jumps(arm, arc):
    """ctrl moves per physics step by about what the reference itself moves: the arm is never kicked."""
    _, ro = arc
    dq = np.abs(np.diff(ro.q_target, axis=0)).max()
    assert np.abs(np.diff(ro.ctrl, axis=0)).max() < 3 * dq


def test_tracks_the_contour_within_spec(arm, arc):
    q, ro = arc
    pos, ang = path_errors(arm, ro)
    assert pos.max() < 1e-3 and ang.max() < math.radians(0.2)
    # At the sample times the executed tool sits on the references' own poses.
    idx = ro.ref_index
    err = task.pose_error(ro.tool_pose[idx], kinematics.tool_pose(arm, q))
    assert np.linalg.norm(err[:, :2], axis=1).max() < 1e-3
    assert np.abs(err[:, 2]).max() < math.radians(0.2)


def test_tracks_large_fast_moves_within_spec(arm):
    q = waving_path(arm)
    assert np.abs(np.diff(q, axis=0)).max() < task.MAX_JOINT_STEP
    ro = rollout(arm, q)
    assert ro.link_distances[:, :3].min() > 0.05
    pos, ang = path_errors(arm, ro)
    assert pos.max() < 1e-3 and ang.max() < math.radians(0.2)


def test_without_feed_forward_a_plain_servo_lags(arm):
    """The feed-forward matters: the bare target q_d leaves the tool far off (checks the test can fail)."""
    q = waving_path(arm, steps=30)
    ro = rollout(arm, q)
    data = mujoco.MjData(arm.model)
    data.qpos[arm.qpos_adr] = q[0]
    worst = 0.0
    for i in range(len(ro.time)):
        worst = max(worst, np.abs(data.qpos[arm.qpos_adr] - ro.q_target[i]).max())
        data.ctrl[arm.actuator_ids] = ro.q_target[i]
        mujoco.mj_step(arm.model, data)
    assert worst > 10 * np.abs(ro.qpos - ro.q_target).max()


@pytest.mark.parametrize("scale", [0.75, 1.25])
def test_servo_gains_hold_the_path_when_the_feed_forward_model_is_wrong(arm, scale):
    """The gains are tuned for a feed-forward whose masses, inertias and armature are 25 % off."""
    wrong = copy.copy(arm.model)
    for field in (wrong.body_mass, wrong.body_inertia, wrong.dof_armature):
        field *= scale
    q = waving_path(arm)
    ro = rollout(arm, q)
    ctrl = actuator_targets(dataclasses.replace(arm, model=wrong), ro.q_target)
    ctrl[0] = q[0]
    data = mujoco.MjData(arm.model)
    data.qpos[arm.qpos_adr] = q[0]
    qpos = np.empty_like(ro.qpos)
    for i in range(len(ro.time)):
        qpos[i] = data.qpos[arm.qpos_adr]
        data.ctrl[arm.actuator_ids] = ctrl[i]
        mujoco.mj_step(arm.model, data)
    assert np.abs(qpos - ro.q_target).max() > 2 * np.abs(ro.qpos - ro.q_target).max()  # it is wrong
    err = task.pose_error(kinematics.tool_pose(arm, qpos), kinematics.tool_pose(arm, ro.q_target))
    assert np.linalg.norm(err[:, :2], axis=1).max() < 1e-3
    assert np.abs(err[:, 2]).max() < math.radians(0.2)


def test_other_step_times_track_too(arm):
    q = contour_arc_path(arm, steps=20)
    for step_time in (0.02, 0.031, 0.2):
        ro = rollout(arm, q, step_time)
        assert np.allclose(ro.time[ro.ref_index], np.arange(len(q)) * step_time, atol=arm.model.opt.timestep / 2)
        pos, ang = path_errors(arm, ro)
        assert pos.max() < 1e-3 and ang.max() < math.radians(0.2), step_time


@pytest.mark.parametrize("bad", [0, -0.05, float("nan"), float("inf")])
def test_step_time_must_be_positive(arm, bad):
    with pytest.raises(ParameterError) as exc:
        rollout(arm, np.tile(arm.home, (3, 1)), step_time=bad)
    assert str(exc.value) == f"step_time must be > 0 [s], got {bad!r}"


def test_step_time_at_least_the_timestep(arm):
    h = arm.model.opt.timestep
    with pytest.raises(ParameterError) as exc:
        rollout(arm, np.tile(arm.home, (3, 1)), step_time=h / 2)
    assert str(exc.value) == f"step_time must be at least the model timestep {h:g} s, got {h / 2!r}"


@pytest.mark.parametrize("shape", [(4,), (1, 4), (5, 3), (2, 3, 4)])
def test_q_refs_shape_checked(arm, shape):
    with pytest.raises(ParameterError) as exc:
        rollout(arm, np.zeros(shape))
    assert str(exc.value) == f"q_refs must have shape (K + 1, 4) with K >= 1, got {shape}"


def test_q_refs_must_be_finite(arm):
    q = np.tile(arm.home, (3, 1))
    q[1, 2] = np.nan
    with pytest.raises(ParameterError) as exc:
        rollout(arm, q)
    assert str(exc.value).startswith("q_refs must be finite; row 1 is")


@pytest.fixture
def quiet_mujoco():
    """Collect MuJoCo's warnings instead of letting it write MUJOCO_LOG.TXT into the working directory."""
    seen = []
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(seen.append)
    yield seen
    mujoco.set_mju_user_warning(previous)


def test_a_diverging_simulation_is_refused(arm, quiet_mujoco):
    """MuJoCo would reset a diverged state to qpos0 and carry on; the rollout must not record that."""
    model = copy.copy(arm.model)
    model.opt.timestep = 0.05  # ω·h ≫ 2 for the stiff servos on a chain without motor inertia
    model.dof_armature[:] = 1e-7
    fast = dataclasses.replace(arm, model=model)
    with pytest.raises(MjRedundError) as exc:
        rollout(fast, waving_path(fast, steps=10), step_time=0.05)
    assert str(exc.value).startswith("the simulation diverged (MuJoCo warning ")
    assert any("unstable" in w for w in quiet_mujoco)
