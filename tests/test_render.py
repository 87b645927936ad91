"""Off-screen frames and videos: what a frame shows, where, and what a video file holds."""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys

import imageio_ffmpeg
import mujoco
import numpy as np
import pytest
import render_helpers
from conftest import contour_path

from mjredund import clearance, kinematics, render, task
from mjredund.errors import MjRedundError
from mjredund.model import DEFAULT_MODEL, load_arm_from_string
from mjredund.simulate import Rollout

STEPS = 20  # a 1 s rollout at 0.05 s a step keeps every video test short
STEP_TIME = 0.05


@pytest.fixture(scope="module")
def gl() -> None:
    """Skip without GL, except in CI, where the rendering tests must run."""
    try:
        render.check_gl()
    except MjRedundError as exc:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI=true but no GL: {exc}")
        pytest.skip(str(exc))






@pytest.fixture(scope="module")
def rollout(arm) -> Rollout:
    return render_helpers.kinematic_rollout(arm, contour_path(arm, STEPS), STEP_TIME, dt=0.001)


def n_frames(duration: float, fps: float) -> int:
    return int(np.floor(duration * fps + 1e-9)) + 1


def video_info(path) -> tuple[int, tuple[int, int]]:
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(path))
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    reader.close()
    return frames, tuple(meta["size"])


def expected_pixel(arm, point, size) -> np.ndarray:
    """Where the model's orthographic camera ``top`` (looking down, x right, y up) puts ``point``."""
    cam = mujoco.mj_name2id(arm.model, mujoco.mjtObj.mjOBJ_CAMERA, "top")
    width, height = size
    centre, extent = arm.model.cam_pos[cam][:2], arm.model.cam_fovy[cam]
    scale = height / extent  # [px/m]
    return np.array([width / 2 + (point[0] - centre[0]) * scale, height / 2 - (point[1] - centre[1]) * scale])


def grey_blob(image: np.ndarray, around: np.ndarray, radius: float) -> tuple[np.ndarray, int]:
    """Centroid (col, row) and area [px] of the mid-grey pixels within 2.5 radii of ``around``:
    the obstacle is the only grey there (table light, arm blue, tool orange, markers coloured)."""
    rgb = image.astype(int)
    grey = (np.ptp(rgb, axis=2) < 12) & (rgb.mean(axis=2) > 90) & (rgb.mean(axis=2) < 190)
    rows, cols = np.nonzero(grey)
    near = np.hypot(cols - around[0], rows - around[1]) < 2.5 * radius
    return np.array([cols[near].mean(), rows[near].mean()]), int(near.sum())


def test_kinematic_rollout_passes_the_references_at_their_times(arm, rollout):
    q_refs = rollout.q_refs
    at = np.searchsorted(rollout.time, np.arange(STEPS + 1) * STEP_TIME - 1e-9)
    np.testing.assert_allclose(rollout.qpos[at], q_refs, atol=1e-12)
    pose = kinematics.tool_pose(arm, rollout.qpos)
    np.testing.assert_allclose(task.pose_error(rollout.tool_pose, pose), 0, atol=1e-9)
    np.testing.assert_allclose(rollout.link_distances, clearance.link_distances(arm, rollout.qpos),
                               atol=1e-7)


def test_gl_error_is_one_line_naming_the_backend_and_packages(monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    msg = render.gl_error_message("eglQueryString failed\nsecond line")
    assert "\n" not in msg
    assert "MUJOCO_GL=egl (eglQueryString failed)" in msg
    assert "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri" in msg


def test_check_gl_fails_with_the_message_when_no_backend_works():
    # glfw without a display cannot make a context: the situation of a headless machine without EGL.
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = "glfw"
    code = ("import sys\nfrom mjredund import render, MjRedundError\n"
            "try:\n    render.check_gl()\nexcept MjRedundError as e:\n    print(e)\n    sys.exit(3)\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 3, out.stderr
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 1
    assert lines[0].startswith("off-screen rendering failed with MUJOCO_GL=glfw (")
    assert render.GL_PACKAGES in lines[0]


@pytest.mark.skipif(not ctypes.util.find_library("EGL"), reason="mjredund picks egl only where libEGL exists")
def test_check_gl_says_when_mujoco_was_imported_before_the_process_was_set_up():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    code = ("import sys, mujoco, mjredund\nmjredund.setup_process()\nfrom mjredund import render, MjRedundError\n"
            "try:\n    render.check_gl()\nexcept MjRedundError as e:\n    print(e)\n    sys.exit(3)\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 3, out.stderr
    assert ("(mujoco was imported before MUJOCO_GL was set and loaded glfw; call mjredund.setup_process() first)"
            in out.stdout)


def test_frame_is_lit_and_obstacle_sits_at_its_projection(gl, arm, rollout):
    size = (640, 480)
    image = render.frame_at(arm, rollout, 0.0, label="test", size=size)
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    assert image.mean() > 100  # a frame before mj_forward would be black
    centre = np.array([*arm.obstacle_centre, 0.0])
    want = expected_pixel(arm, centre, size)
    radius_px = arm.obstacle_radius * size[1] / arm.model.cam_fovy[0]
    got, area = grey_blob(image, want, radius_px)
    np.testing.assert_allclose(got, want, atol=2.0)
    assert area == pytest.approx(np.pi * radius_px**2, rel=0.2)
    # pixel_of reads the same place off the renderer's own camera.
    with mujoco.Renderer(arm.model, size[1], size[0]) as renderer:
        renderer.update_scene(arm.make_data(), "top")
        np.testing.assert_allclose(render_helpers.pixel_of(renderer.scene, centre, size), want, atol=0.5)


def test_frame_shows_the_arm_where_kinematics_puts_it(gl, arm, rollout):
    size = (640, 480)
    t = 0.5
    image = render.frame_at(arm, rollout, t, size=size).astype(int)
    q = rollout.qpos[np.searchsorted(rollout.time, t, side="right") - 1]
    joints = kinematics.joint_positions(arm, q)
    def colour(point):
        col, row = np.round(expected_pixel(arm, point, size)).astype(int)
        return image[row, col]

    # Links are blue a quarter along, the CCPs (middles of links 2 and 3) red, the tool orange.
    for i in range(arm.n - 1):
        r, g, b = colour(0.75 * joints[i] + 0.25 * joints[i + 1])
        assert b > r + 60, (i, r, g, b)
    for p in kinematics.ccp_positions(arm, q):
        r, g, b = colour(p)
        assert r > 150 and g < 80 and b < 80, (p, r, g, b)
    r, g, b = colour(0.5 * (joints[-2] + joints[-1]))
    assert r > b + 60, (r, g, b)


def test_arm_pixels_move_between_frames(gl, arm, rollout):
    blue = [(lambda im: (im[..., 2].astype(int) - im[..., 0] > 60))(
        render.frame_at(arm, rollout, t, size=(320, 240))) for t in (0.0, 0.9)]
    assert blue[0].sum() > 200 and blue[1].sum() > 200
    assert np.logical_xor(*blue).sum() > 0.3 * blue[0].sum()


def test_video_has_real_time_frame_count_and_size(gl, arm, rollout, tmp_path):
    path = render.render_rollout(arm, rollout, tmp_path / "one.mp4", label="test", fps=30)
    assert path == tmp_path / "one.mp4"
    assert video_info(path) == (n_frames(rollout.time[-1], 30), (640, 480))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.mp4"]  # no temporary file left
    assert oct(path.stat().st_mode & 0o777) != oct(0o600)  # an ordinary file, not mkstemp's 0600


def test_comparison_is_one_grid_as_long_as_the_longest(gl, arm, rollout, tmp_path):
    short = render_helpers.kinematic_rollout(arm, rollout.q_refs[:11], STEP_TIME, dt=0.001)
    rollouts = {"a": rollout, "b": short, "c": rollout}
    path = render.render_comparison(arm, rollouts, tmp_path / "sub" / "compare.mp4",
                                    captions={"a": "first", "b": "second"}, fps=20, tile=(320, 240))
    assert video_info(path) == (n_frames(rollout.time[-1], 20), (640, 480))
    # The spare fourth cell lists the captions: dark text on a light panel, not the empty grey.
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    first = np.frombuffer(next(reader), dtype=np.uint8).reshape(meta["size"][1], meta["size"][0], 3)
    reader.close()
    spare = first[242:, 322:].astype(int)
    assert (spare.mean(axis=2) < 80).mean() > 0.002
    assert abs(float(np.median(spare)) - 245) < 6


def test_failure_mid_video_leaves_nothing_and_keeps_the_old_file(gl, arm, rollout, tmp_path,
                                                               monkeypatch):
    target = tmp_path / "one.mp4"
    target.write_bytes(b"previous video")
    real = render._Tile.frame
    calls = []

    def failing(self, t):
        calls.append(t)
        if len(calls) > 5:
            raise RuntimeError("renderer died")
        return real(self, t)

    monkeypatch.setattr(render._Tile, "frame", failing)
    with pytest.raises(RuntimeError, match="renderer died"):
        render.render_rollout(arm, rollout, target, label="test")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["one.mp4"]
    assert target.read_bytes() == b"previous video"


def test_bad_path_is_one_error_and_leaves_nothing(gl, arm, rollout, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(MjRedundError, match=r"^cannot write .*file/one\.mp4: "):
        render.render_rollout(arm, rollout, blocker / "one.mp4", label="test")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_bad_arguments_are_refused_with_exact_messages(arm, rollout, tmp_path):
    with pytest.raises(MjRedundError, match=r"^video path must end in \.mp4, not 'one\.avi'$"):
        render.render_rollout(arm, rollout, tmp_path / "one.avi", label="x")
    with pytest.raises(MjRedundError, match=r"^frame size must be two positive even numbers \(H\.264\), "
                                            r"not \(641, 480\)$"):
        render.render_rollout(arm, rollout, tmp_path / "one.mp4", label="x", size=(641, 480))
    with pytest.raises(MjRedundError, match=r"^frame size 4000x480 exceeds the model's off-screen "
                                            r"buffer 1920x1080; raise <visual>"):
        render.render_rollout(arm, rollout, tmp_path / "one.mp4", label="x", size=(4000, 480))
    with pytest.raises(MjRedundError, match=r"^fps must be a positive number, not 0$"):
        render.render_rollout(arm, rollout, tmp_path / "one.mp4", label="x", fps=0)
    assert list(tmp_path.iterdir()) == []


def test_model_without_top_camera_gets_a_fitted_view(gl, arm, rollout):
    other = load_arm_from_string(without_top_camera(DEFAULT_MODEL.read_text()))
    size = (320, 240)
    image = render.frame_at(other, rollout, 0.0, size=size)
    model, camera = render._view(other, [rollout])
    with mujoco.Renderer(model, size[1], size[0]) as renderer:
        renderer.update_scene(other.make_data(), camera)
        centre = np.array([*other.obstacle_centre, 0.0])
        want = render_helpers.pixel_of(renderer.scene, centre, size)
        edge = render_helpers.pixel_of(renderer.scene, centre + [other.obstacle_radius, 0, 0], size)
    radius_px = edge[0] - want[0]
    got, area = grey_blob(image, want, radius_px)
    np.testing.assert_allclose(got, want, atol=2.0)
    assert area == pytest.approx(np.pi * radius_px**2, rel=0.25)
    # Every joint of the motion is inside the frame.
    pts = kinematics.joint_positions(other, rollout.qpos).reshape(-1, 2)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    with mujoco.Renderer(model, size[1], size[0]) as renderer:
        renderer.update_scene(other.make_data(), camera)
        corners = [render_helpers.pixel_of(renderer.scene, [x, y, 0], size) for x in (lo[0], hi[0])
                   for y in (lo[1], hi[1])]
    assert all(0 <= c[0] < size[0] and 0 <= c[1] < size[1] for c in corners)


def without_top_camera(xml: str) -> str:
    start = xml.index('<camera name="top"')
    return xml[:start] + xml[xml.index("/>", start) + 2:]


def test_fitted_view_frames_the_obstacle_and_arm_on_this_mujoco(gl, arm, rollout):
    # The orthographic extent MuJoCo builds for the fitted camera is the one asked for, whatever the
    # MuJoCo version reads into fovy (an extent up to 4.0, an angle from 4.1).
    other = load_arm_from_string(without_top_camera(DEFAULT_MODEL.read_text()))
    model, camera = render._view(other, [rollout])
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    scene = mujoco.MjvScene(model, maxgeom=100)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), mujoco.MjvPerturb(), camera,
                           mujoco.mjtCatBit.mjCAT_ALL, scene)
    extent = scene.camera[0].frustum_top - scene.camera[0].frustum_bottom
    pts = kinematics.joint_positions(other, rollout.qpos).reshape(-1, 2)
    aspect = model.vis.global_.offwidth / model.vis.global_.offheight
    span = np.ptp(np.vstack([pts, other.obstacle_centre - other.obstacle_radius,
                             other.obstacle_centre + other.obstacle_radius]), axis=0) + 2 * render._FIT_MARGIN
    assert extent == pytest.approx(max(span[1], span[0] / aspect), rel=1e-6)


def test_a_camera_that_shows_nothing_fails_the_render_and_writes_no_video(gl, tmp_path, monkeypatch, capsys):
    from mjredund.cli import main

    monkeypatch.chdir(tmp_path)

    xml = DEFAULT_MODEL.read_text().replace('name="contour_steps" data="120"', 'name="contour_steps" data="4"')
    start = xml.index('<camera name="top"')
    away = xml[:start] + '<camera name="top" pos="5 5 1" xyaxes="1 0 0 0 1 0" projection="orthographic" ' \
        'fovy="0.4"/>' + xml[xml.index("/>", start) + 2:]
    path = tmp_path / "away.xml"
    path.write_text(away)
    out = tmp_path / "videos"
    code = main(["--method", "gpm-rpf", "--model", str(path), "--render", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert err == ["render: FAILED: the first frame of camera 'top' shows neither the obstacle nor the arm; "
                   "no video written (add a camera named 'top' that frames the arm and the obstacle)"]
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["away.xml"]


def test_a_camera_that_misses_only_the_obstacle_is_named(gl, arm, rollout):
    xml = DEFAULT_MODEL.read_text()
    start = xml.index('<camera name="top"')
    # Looking at the base from close by: the links near the base fill the view, the obstacle is outside.
    near = xml[:start] + '<camera name="top" pos="0 0 1" xyaxes="1 0 0 0 1 0" projection="orthographic" ' \
        'fovy="0.05"/>' + xml[xml.index("/>", start) + 2:]
    with pytest.raises(render.BlankVideoError, match="^the first frame of camera 'top' does not show the obstacle$"):
        render.frame_at(load_arm_from_string(near), rollout, 0.0, size=(320, 240))
