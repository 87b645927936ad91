"""Off-screen videos of rollouts: the arm tracing the contour, markers and an overlay.

A frame at time t [s] shows the rollout's state at t (real time). A planar arm is drawn from above on
the model's camera ``top`` (or, for a model without one, an orthographic view fitted to the motion); a
spatial arm (:class:`~mjredund.spatial_task.SpatialArm`) in perspective on the model's camera ``persp``
(or a free camera fitted to the motion and the obstacles). Shown: the arm, the obstacle, the reference
contour, the tool's executed trail, the CCPs, the closest link–obstacle segment (on a spatial arm the
closest link is also tinted), and text with the method, step k, time, joint displacement and the
current link clearance.
"""

from __future__ import annotations

import contextlib
import copy
import math
import os
import time
import warnings
from collections.abc import Generator, Mapping
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import imageio_ffmpeg
import mediapy
import mujoco
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from mjredund import kinematics, spatial_task, task
from mjredund.clearance import MujocoProbe
from mjredund.cli_support import interrupted_by
from mjredund.errors import MjRedundError
from mjredund.files import write_atomically
from mjredund.model import Arm
from mjredund.simulate import Rollout

DEFAULT_FPS = 30.0
DEFAULT_SIZE = (640, 480)  # (width, height) [px] of a single video
DEFAULT_TILE = (480, 360)  # (width, height) [px] of one method in the comparison grid
THUMBNAIL_SIZE = (200, 150)  # (width, height) [px] of a task's still (the report's), a few kB as PNG
THUMBNAIL_LINE_PX = 3.0  # [px] the contour's width in a thumbnail
CAMERA = "top"
SPATIAL_CAMERA = "persp"  # a spatial arm's perspective view
GL_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri"
VIDEO_QP = 16  # h264 quantiser: no smearing of the thin links in motion; ~0.5 MB for 6 s at 640×480
# Size bounds (docs/limits.md). MuJoCo allocates the off-screen buffer (colour and depth, times the
# MSAA samples) and the shadow map when a renderer starts: at these bounds under 1 GiB together.
MAX_IMAGE_SIDE = 4096  # [px] offwidth and offheight
MAX_OFFSAMPLES = 4
MAX_SHADOWSIZE = 8192  # [px]
MAX_VIDEO_SECONDS = 600.0  # [s] of motion per video: 18000 frames at 30 fps, ~10 min to render

_CONTOUR_RGBA = np.array([0.05, 0.55, 0.25, 1.0], dtype=np.float32)
_TRAIL_RGBA = np.array([0.8, 0.1, 0.6, 1.0], dtype=np.float32)
_TARGET_RGBA = np.array([0.05, 0.55, 0.25, 1.0], dtype=np.float32)
_CCP_RGBA = np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32)
_SEGMENT_RGBA = np.array([0.1, 0.1, 0.1, 1.0], dtype=np.float32)
_BASE_RGBA = np.array([0.25, 0.25, 0.28, 1.0], dtype=np.float32)
_LEGEND = (("contour", _CONTOUR_RGBA), ("tool trail", _TRAIL_RGBA), ("CCP", _CCP_RGBA),
           ("closest link", _SEGMENT_RGBA))
_EYE = np.eye(3).ravel()
_LINE_STEP_PX = 5.0  # [px] between the kept points of a polyline
_FIT_MARGIN = 0.03  # [m] around the motion, for a model without a ``top`` camera
# A spatial arm: its closest link tinted, the segment to the obstacle in the same colour.
_HIGHLIGHT_RGBA = np.array([0.1, 0.3, 0.95, 0.85], dtype=np.float32)
_SPATIAL_LEGEND = (*_LEGEND[:3], ("closest link", _HIGHLIGHT_RGBA))
# The fitted perspective view of a spatial model without a ``persp`` camera: from the front right,
# looking down a little, the motion's bounding sphere filling the height with this margin.
_FIT_AZIMUTH, _FIT_ELEVATION, _FIT_FILL = 135.0, -25.0, 0.8
# The zoom on the contour, top left (the sky above the table, in a view from the front): this fraction
# of the tile's size, looking down at this elevation [°] from the main view's side, the references and
# 0.07 m about them (most of the tool) in view.
_INSET_FRACTION, _INSET_ELEVATION, _INSET_REACH = 0.34, -50.0, 0.07
_SOLID_ALPHA = 0.3  # a spatial arm's solid obstacles, see-through: the contour and the tool behind them show


def check_gl() -> None:
    """Raise MjRedundError (one line) unless MuJoCo can render off-screen here."""
    _check_gl_cached()


@cache
def _check_gl_cached() -> None:
    model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1'/></worldbody></mujoco>")
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    try:
        # glfw warns on stderr before it fails on a headless machine; the error below says it all.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with mujoco.Renderer(model, 16, 16) as renderer:
                renderer.update_scene(data)
                renderer.render()
    except Exception as exc:  # any backend failure (FatalError, RuntimeError, AttributeError) means no GL
        reason = str(exc)
        wanted, loaded = os.environ.get("MUJOCO_GL", "").lower(), _loaded_backend()
        if wanted and loaded and wanted != loaded:
            # MuJoCo reads MUJOCO_GL once, when it is first imported.
            reason = (f"mujoco was imported before MUJOCO_GL was set and loaded {loaded}; "
                      "call mjredund.setup_process() first")
        raise MjRedundError(gl_error_message(reason)) from None


def _loaded_backend() -> str | None:
    """The GL backend that MuJoCo's Python renderer loaded at import ("egl", "glfw", ...), if any."""
    try:
        from mujoco.rendering.classic import gl_context
    except ImportError:
        return None
    context = getattr(gl_context, "GLContext", None)
    return context.__module__.rsplit(".", 1)[-1] if context is not None else None


def camera_name(arm) -> str:
    """The camera a video of ``arm`` is drawn on when the model has it: ``persp`` for a spatial arm,
    ``top`` for a planar one (without it, a view fitted to the motion)."""
    return SPATIAL_CAMERA if isinstance(arm, spatial_task.SpatialArm) else CAMERA


def check_model(arm: Arm, duration: float | None = None) -> None:
    """MjRedundError unless the model's off-screen buffers fit a video of this module's sizes within
    the bounds above, and (given) a motion of ``duration`` [s] is at most MAX_VIDEO_SECONDS."""
    glob, quality = arm.model.vis.global_, arm.model.vis.quality
    gw, gh = int(glob.offwidth), int(glob.offheight)
    if max(gw, gh) > MAX_IMAGE_SIDE:
        raise MjRedundError(f"the model's off-screen buffer {gw}x{gh} exceeds {MAX_IMAGE_SIDE} px a side; lower "
                            f"<visual><global offwidth=... offheight=.../> in {arm.path}")
    if quality.offsamples > MAX_OFFSAMPLES or quality.shadowsize > MAX_SHADOWSIZE:
        raise MjRedundError(f"the model asks for offsamples {quality.offsamples} and shadowsize "
                            f"{quality.shadowsize}; at most {MAX_OFFSAMPLES} and {MAX_SHADOWSIZE} "
                            f"(<visual><quality .../> in {arm.path})")
    for size in (DEFAULT_SIZE, DEFAULT_TILE):
        _check_size(arm, size)
    if duration is not None and duration > MAX_VIDEO_SECONDS:
        raise MjRedundError(f"a video of {duration:.4g} s of motion is longer than {MAX_VIDEO_SECONDS:g} s; "
                            "shorten --step-time or the contour")


def gl_error_message(reason: str) -> str:
    """The one line that says rendering failed, which MUJOCO_GL was tried and what to install."""
    backend = os.environ.get("MUJOCO_GL", "unset")
    first = reason.strip().splitlines()[0] if reason.strip() else "unknown error"
    first = first if len(first) <= 100 else first[:97] + "..."
    return (f"off-screen rendering failed with MUJOCO_GL={backend} ({first}); set MUJOCO_GL=egl "
            f"before starting Python and install EGL (Debian: apt-get install {GL_PACKAGES})")


def render_rollout(arm: Arm, rollout: Rollout, path: str | Path, *, label: str, caption: str = "",
                   fps: float = DEFAULT_FPS, size: tuple[int, int] = DEFAULT_SIZE) -> Path:
    """Write one rollout as an H.264 video at ``path`` (``.mp4``) and return the path.

    ``label`` names the method in the overlay; ``caption`` (optional) is a line at the bottom.
    ``size`` is (width, height) [px], both even; frame i shows the state at t = i / fps [s].
    """
    return render_comparison(arm, {label: rollout}, path, captions={label: caption} if caption else {},
                             fps=fps, tile=size, columns=1)


def render_comparison(arm: Arm, rollouts: Mapping[str, Rollout], path: str | Path, *,
                      captions: Mapping[str, str] | None = None, fps: float = DEFAULT_FPS,
                      tile: tuple[int, int] = DEFAULT_TILE, columns: int | None = None) -> Path:
    """Write every rollout side by side in one synchronised grid video and return the path.

    Each tile (``tile`` = (width, height) [px]) is labelled with its method (the key) and its
    caption (e.g. the final figures); a rollout that ends early holds its last state.
    """
    if not rollouts:
        raise MjRedundError("render_comparison needs at least one rollout")
    path = Path(path)
    width, height = _check_size(arm, tile)
    if not (math.isfinite(fps) and fps > 0):
        raise MjRedundError(f"fps must be a positive number, not {fps}")
    if path.suffix.lower() != ".mp4":
        raise MjRedundError(f"video path must end in .mp4, not '{path.name}'")
    check_gl()
    captions = captions or {}
    duration = max(float(r.time[-1]) for r in rollouts.values())
    n_frames = int(math.floor(duration * fps + 1e-9)) + 1
    cols = columns or math.ceil(math.sqrt(len(rollouts)))
    rows = math.ceil(len(rollouts) / cols)

    def frames() -> Generator[np.ndarray, None, None]:
        model, camera = _view(arm, rollouts.values())
        with mujoco.Renderer(model, height, width) as renderer:
            # One legend is enough: it goes in the first tile.
            tiles = [_make_tile(arm, renderer, camera, r, name, captions.get(name, ""), fps, legend=j == 0)
                     for j, (name, r) in enumerate(rollouts.items())]
            for tile_ in tiles:
                tile_.check_visible()
            canvas = np.full((rows * height, cols * width, 3), 235, dtype=np.uint8)  # empty cells grey
            if captions and len(tiles) < rows * cols:  # the first spare cell lists the final figures
                row, col = divmod(len(tiles), cols)
                canvas[row * height:(row + 1) * height, col * width:(col + 1) * width] = \
                    _summary(captions, height, width)
            # Thin grey rules between the tiles.
            rules_y = [row * height + d for row in range(1, rows) for d in (-1, 0)]
            rules_x = [col * width + d for col in range(1, cols) for d in (-1, 0)]
            for f in range(n_frames):
                for i, tile_ in enumerate(tiles):
                    row, col = divmod(i, cols)
                    canvas[row * height:(row + 1) * height, col * width:(col + 1) * width] = \
                        tile_.frame(f / fps)
                canvas[rules_y, :] = 110
                canvas[:, rules_x] = 110
                yield canvas

    write_atomically(path, lambda tmp: _write_video(tmp, frames(), fps))
    return path


def frame_at(arm: Arm, rollout: Rollout, t: float, *, label: str = "", caption: str = "",
             size: tuple[int, int] = DEFAULT_SIZE, fps: float = DEFAULT_FPS) -> np.ndarray:
    """The video frame of ``rollout`` at time ``t`` [s], ``(height, width, 3)`` uint8 (for stills)."""
    return frames_at(arm, rollout, [t], label=label, caption=caption, size=size, fps=fps)[0]


def frames_at(arm: Arm, rollout: Rollout, times, *, label: str = "", caption: str = "",
              size: tuple[int, int] = DEFAULT_SIZE, fps: float = DEFAULT_FPS) -> list[np.ndarray]:
    """The video frames of ``rollout`` at each of ``times`` [s] on one renderer, as :func:`frame_at`'s."""
    width, height = _check_size(arm, size)
    check_gl()
    model, camera = _view(arm, [rollout])
    with mujoco.Renderer(model, height, width) as renderer:
        tile = _make_tile(arm, renderer, camera, rollout, label, caption, fps)
        tile.check_visible()
        return [tile.frame(float(t)).copy() for t in times]


def frame_rate(arm: Arm, rollout: Rollout, *, frames: int = 120, size: tuple[int, int] = DEFAULT_SIZE) -> float:
    """Complete frames (scene, markers, overlay) rendered per second at ``size``, encoding excluded."""
    width, height = _check_size(arm, size)
    check_gl()
    model, camera = _view(arm, [rollout])
    times = np.linspace(0.0, float(rollout.time[-1]), frames)
    with mujoco.Renderer(model, height, width) as renderer:
        tile = _make_tile(arm, renderer, camera, rollout, "benchmark", "", DEFAULT_FPS)
        tile.frame(0.0)  # first frame pays for GL start-up
        start = time.perf_counter()
        for t in times:
            tile.frame(float(t))
        return frames / (time.perf_counter() - start)


class BlankVideoError(RuntimeError):
    """A video whose camera does not show the arm or the obstacle: rendered, but showing nothing."""


class _Tile:
    """One rollout drawn on a shared renderer: its state at time t, its markers and its text."""

    def __init__(self, arm: Arm, renderer: mujoco.Renderer, camera, rollout: Rollout, label: str,
                 caption: str, fps: float, legend: bool = True):
        self.arm, self.renderer, self.camera, self.rollout = arm, renderer, camera, rollout
        self.label, self.caption, self.legend = label, caption, legend
        self.data = mujoco.MjData(renderer.model)
        self.probe = MujocoProbe(arm)
        self.option = mujoco.MjvOption()
        self.option.sitegroup[:] = 0  # the CCPs are drawn as markers above the links instead
        self.k_end = len(rollout.q_refs) - 1
        steps = np.sum(np.abs(np.diff(rollout.q_refs, axis=0)), axis=1)
        self.displacement = np.concatenate([[0.0], np.cumsum(steps)])  # [rad] up to reference k
        # The guarded links (the planar arm's 1..n-1); the tool, last, touches the contour by design.
        guarded = rollout.link_distances[:, :-1]
        self.clear_link = np.argmin(guarded, axis=1)
        self.clearance = guarded[np.arange(len(guarded)), self.clear_link]
        self.fps = fps
        self.font = _font(max(10, renderer.height // 26))
        self.bold = _font(max(10, renderer.height // 26), bold=True)
        self.small = _font(max(9, renderer.height // 32))
        self._setup()

    def _trail(self, dims: int) -> np.ndarray:
        """The tool's executed position (its first ``dims`` coordinates) at every frame time."""
        n_frames = int(math.floor(float(self.rollout.time[-1]) * self.fps + 1e-9)) + 1
        return self.rollout.tool_pose[self._sample(np.arange(n_frames) / self.fps), :dims]

    def _setup(self) -> None:
        """The marker geometry: the contour and the trail (top view: on a plane above the obstacle)."""
        arm, renderer = self.arm, self.renderer
        self.references = task.references(arm)[:, :2]
        # The trail is the tool's executed position at every frame time up to now.
        self.trail = self._trail(2)
        top = arm.model.geom_pos[arm.obstacle_geom_id, 2] + arm.model.geom_size[arm.obstacle_geom_id, 1]
        self.z = float(top) + 0.005  # markers float above the obstacle so that nothing hides them
        # Marker sizes are set in pixels, so that they read the same in every tile size.
        self._pose(0)
        renderer.update_scene(self.data, self.camera, self.option)
        self.px = _metres_per_pixel(renderer.scene, renderer.height, self.z)  # [m] per pixel
        # Polylines keep a point every few pixels: a line costs the CPU renderer ~10 µs, and the
        # contour's 3° chords or the trail's per-frame points are far shorter than that on screen.
        self.contour = self.references[_decimate(self.references, _LINE_STEP_PX * self.px)]
        self.trail_keep = _decimate(self.trail, _LINE_STEP_PX * self.px)

    legend_items = _LEGEND
    view_name = "the fitted top view"

    def obstacle_ids(self) -> list[int]:
        """The geoms of which a first frame must show one: the obstacle."""
        return [self.arm.obstacle_geom_id]

    def check_visible(self) -> None:
        """BlankVideoError unless the first frame shows the obstacle and at least one link (MuJoCo's
        segmentation render of the same camera: what each pixel shows)."""
        self._pose(0)
        self.renderer.enable_segmentation_rendering()
        try:
            self.renderer.update_scene(self.data, self.camera, self.option)
            seg = self.renderer.render()
        finally:
            self.renderer.disable_segmentation_rendering()
        shown = set(np.unique(seg[..., 0][seg[..., 1] == mujoco.mjtObj.mjOBJ_GEOM]).tolist())
        missing = [what for what, ids in (("the obstacle", self.obstacle_ids()),
                                          ("the arm", self.arm.link_geom_ids.tolist())) if not shown & set(ids)]
        if missing:
            view = f"camera '{self.camera}'" if isinstance(self.camera, str) else self.view_name
            raise BlankVideoError(f"the first frame of {view} shows neither {' nor '.join(missing)}"
                                  if len(missing) > 1 else f"the first frame of {view} does not show {missing[0]}")

    def _sample(self, t: np.ndarray | float) -> np.ndarray:
        idx = np.searchsorted(self.rollout.time, t, side="right") - 1
        return np.clip(idx, 0, len(self.rollout.time) - 1)

    def _pose(self, i: int) -> None:
        self.data.qpos[self.arm.qpos_adr] = self.rollout.qpos[i]
        # Geoms need mj_kinematics, the camera mj_camlight: a fresh MjData renders black without it.
        mujoco.mj_kinematics(self.renderer.model, self.data)
        mujoco.mj_camlight(self.renderer.model, self.data)

    def frame(self, t: float) -> np.ndarray:
        i = int(self._sample(t))
        self._pose(i)
        self.renderer.update_scene(self.data, self.camera, self.option)
        k = self._step(t)
        self._markers(self.renderer.scene, i, k, t)
        image = Image.fromarray(self.renderer.render())
        self._text(image, i, k)
        return np.asarray(image)

    def _step(self, t: float) -> int:
        """The reference step k shown at time ``t`` [s]."""
        return min(self.k_end, int(math.floor(min(t, float(self.rollout.time[-1])) /
                                              self.rollout.step_time + 1e-9)))

    def _markers(self, scene: mujoco.MjvScene, i: int, k: int, t: float) -> None:
        z = self.z
        px = self.px
        _polyline(scene, self.contour, z, 2.0, _CONTOUR_RGBA)
        n_trail = int(math.floor(min(t, float(self.rollout.time[-1])) * self.fps + 1e-9)) + 1
        keep = self.trail_keep[:np.searchsorted(self.trail_keep, n_trail)]
        trail = np.vstack([self.trail[keep], self.rollout.tool_pose[i, :2]])
        _polyline(scene, trail, z + 0.001, 4.0, _TRAIL_RGBA)
        target = self.references[min(k + 1, len(self.references) - 1)]
        _sphere(scene, [*target, z + 0.002], 3.5 * px, _TARGET_RGBA)
        for sid in self.arm.ccp_site_ids:
            _sphere(scene, [*self.data.site_xpos[sid, :2], z + 0.002], 4.5 * px, _CCP_RGBA)
        seg = self.probe.closest_segment(int(self.clear_link[i]), self.data)
        seg[:, 2] = z + 0.003
        _connector(scene, seg[0], seg[1], 2.0, _SEGMENT_RGBA)
        for end in seg:
            _sphere(scene, end, 2.5 * px, _SEGMENT_RGBA)
        base = self.data.xpos[self.arm.body_ids[0]].copy()
        base[2] = z
        _add_geom(scene, mujoco.mjtGeom.mjGEOM_CYLINDER, [9 * px, 0.001, 0], base, _BASE_RGBA)

    def _text(self, image: Image.Image, i: int, k: int) -> None:
        draw = ImageDraw.Draw(image, "RGBA")
        w, h = image.size
        pad = max(3, h // 80)
        lh = self.font.size + pad
        draw.rectangle([0, 0, w, 2 * lh + pad], fill=(255, 255, 255, 200))
        t = float(self.rollout.time[i])
        draw.text((pad, pad), self.label, font=self.bold, fill=(0, 0, 0))
        right = f"k {k:3d}/{self.k_end}   t {t:5.2f} s"
        draw.text((w - pad, pad), right, font=self.font, fill=(0, 0, 0), anchor="ra")
        second = (f"Σ|Δθ| = {self.displacement[k]:.2f} rad   clearance = "
                  f"{self.clearance[i] * 1e3:.1f} mm (link {int(self.clear_link[i]) + 1})")
        draw.text((pad, pad + lh), second, font=self.font, fill=(0, 0, 0))
        sh = self.small.size + 2 * pad
        if self.caption:
            draw.rectangle([0, h - sh, w, h], fill=(255, 255, 255, 200))
            draw.text((pad, h - sh + pad), self.caption, font=self.small, fill=(0, 0, 0))
        if not self.legend:
            return
        # The legend: a box in the bottom right corner, which the arm on its contour rarely reaches.
        row = self.small.size + pad
        items = self.legend_items
        box_w = 2 * pad + row + max(draw.textlength(name, font=self.small) for name, _ in items)
        x0, y1 = w - pad - box_w, h - (sh if self.caption else 0) - pad
        y0 = y1 - len(items) * row - pad
        draw.rectangle([x0, y0, w - pad, y1], fill=(255, 255, 255, 170))
        for j, (name, rgba) in enumerate(items):
            y = y0 + pad + j * row
            colour = tuple(int(255 * c) for c in rgba[:3])
            r = self.small.size * 0.3
            cy = y + self.small.size * 0.55
            draw.ellipse([x0 + pad + row / 2 - r, cy - r, x0 + pad + row / 2 + r, cy + r], fill=colour)
            draw.text((x0 + pad + row, y), name, font=self.small, fill=(0, 0, 0))


class _SpatialTile(_Tile):
    """A spatial arm's tile: markers where they are in space, seen in perspective."""

    legend_items = _SPATIAL_LEGEND
    view_name = "the fitted perspective view"

    def _setup(self) -> None:
        arm, rollout, renderer = self.arm, self.rollout, self.renderer
        # The references' positions: the model's contour, or without one (or for a rollout of part of
        # it) the tool positions of the tracked references, which the solver put within ε_d of them.
        self.references = _reference_positions(arm, rollout.q_refs)
        self.trail = self._trail(3)
        self._pose(0)
        renderer.update_scene(self.data, self.camera, self.option)
        # Marker sizes in pixels at the contour's depth, as the top view's on its plane.
        self.px = _metres_per_pixel_at(renderer.scene, renderer.height, self.references.mean(axis=0))
        self.contour = self.references[_decimate(self.references, _LINE_STEP_PX * self.px)]
        self.trail_keep = _decimate(self.trail, _LINE_STEP_PX * self.px)
        # The zoom: a free camera at the references' centre, rendered at the tile's size and shrunk.
        scene = renderer.scene
        forward = np.mean([c.forward for c in scene.camera], axis=0)
        centre = (np.array([*arm.contour.centre, arm.contour.height]) if arm.contour is not None
                  else self.references.mean(axis=0))
        reach = float(np.max(np.linalg.norm(self.references - centre, axis=1))) + _INSET_REACH
        self.inset = mujoco.MjvCamera()
        self.inset.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.inset.lookat[:] = centre
        self.inset.azimuth = math.degrees(math.atan2(forward[1], forward[0]))
        self.inset.elevation = _INSET_ELEVATION
        self.inset.distance = reach / math.tan(math.radians(0.5 * renderer.model.vis.global_.fovy))
        self.inset_size = tuple(int(v * _INSET_FRACTION) // 2 * 2 for v in (renderer.width, renderer.height))
        self.shrink = self.inset_size[1] / renderer.height
        renderer.update_scene(self.data, self.inset, self.option)
        self.inset_px = _metres_per_pixel_at(renderer.scene, renderer.height, centre) / self.shrink
        self.inset_keep = _decimate(self.trail, _LINE_STEP_PX * self.inset_px)

    def obstacle_ids(self) -> list[int]:
        # A plane (the table) fills any view: the obstacle to be seen is a solid one, the post.
        return _solid_obstacles(self.arm) or list(self.arm.obstacle_geom_ids)

    def frame(self, t: float) -> np.ndarray:
        image = Image.fromarray(super().frame(t))
        i, k = int(self._sample(t)), self._step(t)
        self.renderer.update_scene(self.data, self.inset, self.option)
        self._markers(self.renderer.scene, i, k, t, zoom=True)
        zoom = Image.fromarray(self.renderer.render()).resize(self.inset_size, Image.Resampling.BOX)
        pad = max(3, image.height // 80)
        x0, y0 = pad, 2 * (self.font.size + pad) + 2 * pad
        image.paste(zoom, (x0, y0))
        draw = ImageDraw.Draw(image, "RGBA")
        draw.rectangle([x0 - 1, y0 - 1, x0 + zoom.width, y0 + zoom.height], outline=(60, 60, 60))
        label = "contour, zoomed"
        y1 = y0 + zoom.height  # the label at the bottom: the hand comes in from above
        draw.rectangle([x0, y1 - self.small.size - 2 * pad, x0 + 2 * pad + draw.textlength(label, font=self.small), y1],
                       fill=(255, 255, 255, 200))
        draw.text((x0 + pad, y1 - self.small.size - pad), label, font=self.small, fill=(0, 0, 0))
        return np.asarray(image)

    def _markers(self, scene: mujoco.MjvScene, i: int, k: int, t: float, zoom: bool = False) -> None:
        """The markers of the main view, or (``zoom``) of the zoom, sized in its pixels."""
        px = self.inset_px if zoom else self.px
        line = 1.0 / self.shrink if zoom else 1.0  # a shrunk image's line is thinner
        contour = self.references if zoom else self.contour
        link = int(self.clear_link[i])
        # Tint the closest link's own capsule, drawn by update_scene.
        gid = int(self.arm.guarded_link_geom_ids[link])
        for j in range(scene.ngeom):
            geom = scene.geoms[j]
            if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and geom.objid == gid:
                geom.rgba[:] = _HIGHLIGHT_RGBA
        _polyline3(scene, contour, 4.0 * line, _CONTOUR_RGBA)
        n_trail = int(math.floor(min(t, float(self.rollout.time[-1])) * self.fps + 1e-9)) + 1
        kept = self.inset_keep if zoom else self.trail_keep
        keep = kept[:np.searchsorted(kept, n_trail)]
        _polyline3(scene, np.vstack([self.trail[keep], self.rollout.tool_pose[i, :3]]), 4.0 * line, _TRAIL_RGBA)
        _sphere(scene, self.references[min(k + 1, len(self.references) - 1)], 4.0 * px, _TARGET_RGBA)
        for sid in self.arm.ccp_site_ids:
            _sphere(scene, self.data.site_xpos[sid], 7.0 * px, _CCP_RGBA)
        seg = self.probe.closest_segment(link, self.data)
        _connector(scene, seg[0], seg[1], 3.0 * line, _HIGHLIGHT_RGBA)
        for end in seg:
            _sphere(scene, end, 3.0 * px, _HIGHLIGHT_RGBA)


def _reference_positions(arm, q_refs: np.ndarray) -> np.ndarray:
    """A spatial arm's reference positions ``(K + 1, 3)`` [m]: its contour's, or without one (or for
    references ``q_refs`` of part of it) the tool positions there, which the solver put within ε_d of them."""
    if arm.contour is not None and arm.contour.steps == len(q_refs) - 1:
        return arm.contour.references()[:, :3]
    return spatial_task.SPATIAL_POSE.at(arm, q_refs)[:, :3]


def thumbnail(arm, size: tuple[int, int] = THUMBNAIL_SIZE) -> np.ndarray:
    """A spatial arm's task at a glance, ``(height, width, 3)`` uint8: the arm at its home pose on its
    videos' camera (:func:`_perspective_view`), the contour drawn, without text or zoom (unreadable at a
    thumbnail's size). MjRedundError for a planar arm, a bad size or no off-screen GL."""
    if not isinstance(arm, spatial_task.SpatialArm):
        raise MjRedundError("a thumbnail is drawn of a spatial arm's task only")
    width, height = _check_size(arm, size)
    check_gl()
    home = arm.home[None, :]
    # Without a contour the references are the default task's, along the swing from home.
    q_refs = (np.repeat(home, arm.contour.steps + 1, axis=0) if arm.contour is not None
              else spatial_task.swing_path(arm))
    model, camera = _perspective_view(arm, [_Still(home)])
    data = mujoco.MjData(model)
    data.qpos[arm.qpos_adr] = arm.home
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    option = mujoco.MjvOption()
    option.sitegroup[:] = 0  # as in the videos: no sites
    with mujoco.Renderer(model, height, width) as renderer:
        renderer.update_scene(data, camera, option)
        refs = _reference_positions(arm, q_refs)
        px = _metres_per_pixel_at(renderer.scene, height, refs.mean(axis=0))
        _polyline3(renderer.scene, refs[_decimate(refs, _LINE_STEP_PX * px)], THUMBNAIL_LINE_PX, _CONTOUR_RGBA)
        return renderer.render().copy()


@dataclass(frozen=True)
class _Still:
    """A motion that stays at one configuration: what :func:`_perspective_view` fits a still to."""

    qpos: np.ndarray  # (1, n) [rad]


def _solid_obstacles(arm) -> list[int]:
    """A spatial arm's obstacle geoms that are not planes."""
    return [int(g) for g in arm.obstacle_geom_ids if arm.model.geom_type[g] != mujoco.mjtGeom.mjGEOM_PLANE]


def _make_tile(arm, renderer: mujoco.Renderer, camera, rollout: Rollout, label: str, caption: str, fps: float,
               legend: bool = True) -> _Tile:
    kind = _SpatialTile if isinstance(arm, spatial_task.SpatialArm) else _Tile
    return kind(arm, renderer, camera, rollout, label, caption, fps, legend)


def _check_size(arm: Arm, size: tuple[int, int]) -> tuple[int, int]:
    width, height = (int(v) for v in size)
    if width <= 0 or height <= 0 or width % 2 or height % 2:
        raise MjRedundError(f"frame size must be two positive even numbers (H.264), not {size}")
    gw, gh = arm.model.vis.global_.offwidth, arm.model.vis.global_.offheight
    if width > gw or height > gh:
        raise MjRedundError(f"frame size {width}x{height} exceeds the model's off-screen buffer {gw}x{gh}; "
                            f"raise <visual><global offwidth=... offheight=.../> in {arm.path}")
    return width, height


def _metres_per_pixel(scene: mujoco.MjvScene, height: int, z: float) -> float:
    """Size of one pixel [m] on the plane at height ``z`` (the camera looks down)."""
    cam = scene.camera[0]
    extent = cam.frustum_top - cam.frustum_bottom
    if not cam.orthographic:
        extent *= (float(np.mean([c.pos[2] for c in scene.camera])) - z) / cam.frustum_near
    return float(extent) / height


def _metres_per_pixel_at(scene: mujoco.MjvScene, height: int, point: np.ndarray) -> float:
    """Size of one pixel [m] at world ``point`` in a perspective (or orthographic) view."""
    cam = scene.camera[0]
    extent = cam.frustum_top - cam.frustum_bottom
    if not cam.orthographic:
        pos = np.mean([c.pos for c in scene.camera], axis=0)
        forward = np.mean([c.forward for c in scene.camera], axis=0)
        extent *= max(float((np.asarray(point) - pos) @ forward), cam.frustum_near) / cam.frustum_near
    return float(extent) / height


def _view(arm: Arm, rollouts) -> tuple[mujoco.MjModel, str | mujoco.MjvCamera]:
    """The model to render and its camera: ``top`` if the model has one, else a fitted top view; a
    spatial arm's :func:`_perspective_view`."""
    if isinstance(arm, spatial_task.SpatialArm):
        return _perspective_view(arm, rollouts)
    if mujoco.mj_name2id(arm.model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA) >= 0:
        return arm.model, CAMERA
    pts = np.vstack([kinematics.joint_positions(arm, r.qpos).reshape(-1, 2) for r in rollouts])
    pts = np.vstack([pts, arm.obstacle_centre - arm.obstacle_radius,
                     arm.obstacle_centre + arm.obstacle_radius])
    lo, hi = pts.min(axis=0) - _FIT_MARGIN, pts.max(axis=0) + _FIT_MARGIN
    aspect = arm.model.vis.global_.offwidth / arm.model.vis.global_.offheight
    model = copy.copy(arm.model)  # the fitted fovy goes on a copy
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.orthographic = 1
    cam.lookat[:] = [*(0.5 * (lo + hi)), 0.0]
    cam.distance, cam.elevation, cam.azimuth = 1.0, -90.0, 90.0  # looking down, x right, y up
    _fit_orthographic(model, cam, max(hi[1] - lo[1], (hi[0] - lo[0]) / aspect))
    return model, cam


def _perspective_view(arm, rollouts) -> tuple[mujoco.MjModel, str | mujoco.MjvCamera]:
    """A spatial arm's camera ``persp`` if the model has one, else a free perspective camera from the
    front right whose view holds the bounding sphere of the links' bodies along the motions, the solid
    obstacles and the contour."""
    model = copy.copy(arm.model)  # the see-through obstacles go on a copy
    solid = _solid_obstacles(arm)
    model.geom_rgba[solid, 3] = np.minimum(model.geom_rgba[solid, 3], _SOLID_ALPHA)
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, SPATIAL_CAMERA) >= 0:
        return model, SPATIAL_CAMERA
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    pts = [data.xpos[0].copy()]
    for r in rollouts:
        for q in r.qpos[np.linspace(0, len(r.qpos) - 1, min(len(r.qpos), 40)).astype(int)]:
            data.qpos[arm.qpos_adr] = q
            mujoco.mj_kinematics(model, data)
            pts.extend(data.xpos[arm.body_ids])
            pts.append(data.site_xpos[arm.ee_site_id].copy())
    for g in solid:  # a plane's box would be its whole extent
        half = model.geom_rbound[g]
        pts.extend([data.geom_xpos[g] - half, data.geom_xpos[g] + half])
    if arm.contour is not None:
        pts.extend(arm.contour.references()[:, :3])
    pts = np.asarray(pts)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = 0.5 * (lo + hi)
    cam.azimuth, cam.elevation = _FIT_AZIMUTH, _FIT_ELEVATION
    radius = 0.5 * float(np.linalg.norm(hi - lo)) + _FIT_MARGIN
    cam.distance = _FIT_FILL * radius / math.sin(math.radians(0.5 * model.vis.global_.fovy))
    return model, cam


def _fit_orthographic(model: mujoco.MjModel, cam: mujoco.MjvCamera, extent: float) -> None:
    """Set the model's global fovy so that the free orthographic ``cam`` shows ``extent`` [m] from bottom
    to top.

    MuJoCo has read that fovy two ways: up to 4.0 as the extent itself [m], from 4.1 as an angle [°]
    whose tangent at the camera's distance gives the extent. Each reading is tried and the one whose
    frustum MuJoCo actually builds has the extent is kept, so a third reading fails here, in words,
    rather than as blank frames.
    """
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    scene = mujoco.MjvScene(model, maxgeom=0)  # only its cameras are built
    shown = []
    for fovy in (extent, math.degrees(2.0 * math.atan(0.5 * extent / cam.distance))):
        model.vis.global_.fovy = fovy
        mujoco.mjv_updateCamera(model, data, cam, scene)
        frustum = scene.camera[0]
        shown.append(float(frustum.frustum_top - frustum.frustum_bottom))
        if abs(shown[-1] - extent) <= 1e-6 * extent:
            return
    raise MjRedundError(f"cannot fit a top view to the motion: MuJoCo {mujoco.__version__}'s orthographic camera "
                        f"shows {shown[0]:.4g} m or {shown[1]:.4g} m instead of {extent:.4g} m; add a camera "
                        f"named '{CAMERA}' to the model")


def _add_geom(scene: mujoco.MjvScene, gtype, size, pos, rgba) -> mujoco.MjvGeom | None:
    if scene.ngeom >= scene.maxgeom:
        return None  # a full scene drops markers rather than failing the video
    geom = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(geom, gtype, np.asarray(size, dtype=float), np.asarray(pos, dtype=float),
                        _EYE, rgba)
    scene.ngeom += 1
    return geom


def _sphere(scene: mujoco.MjvScene, pos, radius: float, rgba) -> None:
    _add_geom(scene, mujoco.mjtGeom.mjGEOM_SPHERE, [radius, 0, 0], pos, rgba)


def _connector(scene: mujoco.MjvScene, a, b, width: float, rgba,
               gtype: mujoco.mjtGeom = mujoco.mjtGeom.mjGEOM_LINE) -> None:
    """A segment from ``a`` to ``b``: a line ``width`` px wide, or a capsule of radius ``width`` [m]."""
    geom = _add_geom(scene, gtype, [width, 0, 0], a, rgba)
    if geom is not None:
        mujoco.mjv_connector(geom, gtype, width, np.asarray(a, dtype=float), np.asarray(b, dtype=float))


def _decimate(xy: np.ndarray, step: float) -> np.ndarray:
    """Indices of the points of a polyline ``(m, 2)`` or ``(m, 3)`` kept ``step`` [m] apart (the first and
    the last kept)."""
    keep, last = [0], xy[0]
    for j in range(1, len(xy)):
        if np.hypot(*(xy[j] - last)) >= step if xy.shape[1] == 2 else np.linalg.norm(xy[j] - last) >= step:
            keep.append(j)
            last = xy[j]
    if keep[-1] != len(xy) - 1:
        keep.append(len(xy) - 1)
    return np.array(keep)


def _polyline(scene: mujoco.MjvScene, xy: np.ndarray, z: float, width: float, rgba) -> None:
    """Lines (``width`` px) through the points ``xy`` at height ``z``: a capsule per segment would
    cost 0.15 ms each on a CPU renderer, a line almost nothing."""
    _polyline3(scene, np.column_stack([xy, np.full(len(xy), z)]), width, rgba)


def _polyline3(scene: mujoco.MjvScene, pts: np.ndarray, width: float, rgba) -> None:
    """Lines (``width`` px) through the points ``pts (m, 3)`` [m]."""
    for a, b in zip(pts[:-1], pts[1:], strict=True):
        if np.any(a != b):
            _connector(scene, a, b, width, rgba)


def _summary(captions: Mapping[str, str], height: int, width: int) -> np.ndarray:
    """Every caption, one a line, on a plain panel ``(height, width, 3)``."""
    image = Image.new("RGB", (width, height), (245, 245, 245))
    draw = ImageDraw.Draw(image)
    font, bold = _font(max(9, height // 32)), _font(max(10, height // 26), bold=True)
    pad = max(6, height // 30)
    draw.text((pad, pad), "final figures", font=bold, fill=(0, 0, 0))
    y = 2 * pad + bold.size
    for caption in captions.values():
        draw.text((pad, y), caption, font=font, fill=(20, 20, 20))
        y += font.size + pad // 2
    return np.asarray(image)


@cache
def _font(size: int, bold: bool = False) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    """DejaVu Sans Mono from matplotlib (fixed-width digits do not jitter), else Pillow's default."""
    name = "DejaVuSansMono-Bold.ttf" if bold else "DejaVuSansMono.ttf"
    try:
        import matplotlib

        return ImageFont.truetype(str(Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name), size)
    except (ImportError, OSError):
        return ImageFont.load_default(size)


@cache
def _ffmpeg() -> None:
    mediapy.set_ffmpeg(imageio_ffmpeg.get_ffmpeg_exe())


def _write_video(tmp: Path, frames: Generator[np.ndarray, None, None], fps: float) -> None:
    _ffmpeg()
    try:
        # closing() ends the frame generator, and with it the renderer's GL context, also on failure.
        with contextlib.closing(frames) as it:
            mediapy.write_video(tmp, it, fps=fps, qp=VIDEO_QP)
    except Exception as exc:
        # Ctrl-C also stops ffmpeg, and mediapy reports the dead encoder as a RuntimeError or a broken
        # pipe chained to the KeyboardInterrupt: it is the interruption, not a failure to write.
        if interrupted_by(exc):
            raise KeyboardInterrupt from None
        raise
