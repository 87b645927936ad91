"""A spatial serial arm read from any MJCF, and a six-row pose task on it that the solvers' walk accepts.

:class:`SpatialArm` is what :func:`mjredund.core.core_of`, :mod:`~mjredund.simulate` and
:mod:`~mjredund.verify` read of an arm, with the attribute names of :class:`mjredund.model.Arm`. The
conventions it reads (any model that follows them works; ``tests/models/seven.xml`` is one):

- the chain: the hinges from the world to site ``ee`` (:func:`mjredund.chain.read_chain`), n of them;
- link geoms: capsules ``link1 … linkN``, geom ``link{i}`` on the body of the chain's i-th joint;
- the tool: capsule geom ``tool`` on the last joint's body, if the model has one, and then every link
  is guarded (``guarded_link_geom_ids``); without one the last link's capsule is the tool's, as the
  planar arm's, and links 1 … N−1 are guarded. The requirements keep the tool apart;
- control points: sites ``ccp1``, ``ccp2``, … on bodies the chain moves;
- obstacles: every geom named ``obstacle`` or ``obstacle<digits>``, in the world body (a plane named
  otherwise, say ``table``, is not one), or, if the model has a custom text ``obstacles``, the geoms
  it names (space-separated: ``obstacle table`` makes the table one too);
- actuators: one position actuator (``kp`` > 0) on each chain joint; keyframe ``home`` with qpos = ctrl,
  inside every joint's range.

:class:`SpatialProblem` fixes all six pose rows (x, y, z and the rotation vector, chain.POSE_ROWS) at
each of K + 1 references ``(K + 1, 12)``: the tool position [m], then its rotation by rows. By default
the references are the model's :class:`Contour` if it has one (the paper's task lifted to 3-D: the tool
tip on a circle about the post, horizontal unless its axis is tilted, the tool pointing at the post's
axis), else the tool poses along :func:`swing_path`, a smooth joint path from home, so every one is
reachable. Its :meth:`~mjredund.task.PathCheck.first_violation` is the planar task's check (the same
order and wordings) computed from the numpy references only: chain.py's kinematics and obstacles.py's
distances, never the solver kernels.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from mjredund import chain, clearance, obstacles
from mjredund.clearance import PoseForm
from mjredund.errors import ModelError, ParameterError
from mjredund.failures import FailureKind, Wording
from mjredund.model import (
    MAX_CONTOUR_STEPS,
    Arm,
    _check_data_memory,
    _check_numbers,
    _compile,
    _id,
    _read_text,
    _require,
    _scan,
)
from mjredund.requirements import REQUIREMENTS, Requirement
from mjredund.task import PathCheck, Violation

# ε_d of the six rows: 1 mm per position row, 0.1° per rotation row.
TOLERANCE = np.array([1e-3] * 3 + [math.radians(0.1)] * 3)
# The default task: K references along the swing of every joint by these [rad] from home (swing_path).
DEFAULT_SWING = np.array([0.15, 0.2, 0.0, 0.25, 0.0, -0.3, 0.3])
DEFAULT_STEPS = 30
# How a six-row pose error is worded (kind POSE, as the planar arm's three-row one).
POSE6 = Wording(FailureKind.POSE, "pose error ({x:.3f} mm, {y:.3f} mm, {z:.3f} mm, {rx:.3f}°, {ry:.3f}°, "
                                  "{rz:.3f}°) exceeds ε_d")
_OBSTACLE_NAME = re.compile(r"obstacle\d*")


def rotation_vector(r: np.ndarray) -> np.ndarray:
    """The rotation vector ``(..., 3)`` [rad] of rotations ``r (..., 3, 3)``: axis times angle in [0, π]."""
    r = np.asarray(r, dtype=float)
    flat = r.reshape(-1, 3, 3)
    v = 0.5 * np.stack([flat[:, 2, 1] - flat[:, 1, 2], flat[:, 0, 2] - flat[:, 2, 0], flat[:, 1, 0] - flat[:, 0, 1]],
                       axis=-1)
    sine = np.linalg.norm(v, axis=-1)
    angle = np.arctan2(sine, 0.5 * (np.trace(flat, axis1=1, axis2=2) - 1.0))  # exact near 0 and π, unlike acos
    out = v * np.where(sine > 0.0, angle / np.where(sine > 0.0, sine, 1.0), 1.0)[:, None]
    for i in np.flatnonzero((sine < 1e-9) & (angle > 1.0)):
        # A half turn: sin θ vanishes, and the axis is the largest column of (R + I)/2.
        half = 0.5 * (flat[i] + np.eye(3))
        col = half[:, int(np.argmax(np.linalg.norm(half, axis=0)))]
        out[i] = math.pi * col / np.linalg.norm(col)
    return out.reshape(r.shape[:-1])


class SpatialPose(PoseForm):
    """A spatial arm's tool pose: position (3,) [m] then the rotation matrix by rows (9,); errors are the
    position's norm [m] and the angle of R_dᵀR [rad] (chain.rotation_angle)."""

    size = 12

    def of_site(self, xpos, xmat):
        return np.concatenate([xpos, xmat])

    def at(self, arm, q):
        pos, rot = chain.tool_frame(arm.chain, q)
        return np.concatenate([pos, rot.reshape(rot.shape[:-2] + (9,))], axis=-1)

    def errors(self, pose, ref):
        pose, ref = np.broadcast_arrays(np.asarray(pose, dtype=float), np.asarray(ref, dtype=float))
        position = np.linalg.norm(pose[..., :3] - ref[..., :3], axis=-1)
        return position, np.asarray(chain.rotation_angle(_rotations(ref), _rotations(pose)))


def _rotations(pose: np.ndarray) -> np.ndarray:
    """The rotation matrices ``(..., 3, 3)`` of poses ``(..., 12)``."""
    return pose[..., 3:].reshape(pose.shape[:-1] + (3, 3))


SPATIAL_POSE = SpatialPose()

# The model's numbers of a contour task (custom numerics, one number each; Contour's docstring): the
# first four are required once any is there, the stand-off, the roll and the axis's tilt default to 0.
CONTOUR_NUMBERS = ("contour_height", "contour_alpha0", "contour_step", "contour_steps", "contour_standoff",
                   "contour_roll", "contour_tilt", "contour_tilt_azimuth")
_DOWN = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class Contour:
    """The paper's contour lifted to 3-D: the tool tip on a circle about the post (geom ``obstacle``),
    the tool's z axis the inward surface normal (across the post's axis, at it).

    From the model's custom numerics: ``contour_height`` z [m] of the circle's centre, on the post's
    axis; ``contour_alpha0`` [rad] the polar angle about the post's axis (from world x, for a tilted
    axis from world x turned with it) of reference 0; ``contour_step`` [rad] per step (its sign the
    sense), ``contour_steps`` K; ``contour_standoff`` [m] the tip's distance from the post's surface
    (radius = post radius + stand-off); ``contour_roll`` [rad] the tool's turn about its axis: at 0 its
    x axis is down the post's axis (world −z for the vertical post), at roll ρ it is cos ρ (−a) +
    sin ρ (z_tool × (−a)). ``contour_tilt`` θ [rad] in [0, π/2) and ``contour_tilt_azimuth`` φ [rad]
    tilt the circle's axis (the post's) from vertical to a = (sin θ cos φ, sin θ sin φ, cos θ), by the
    turn about (−sin φ, cos φ, 0) that takes world z to a; at θ = 0 the circle is horizontal.
    """

    centre: np.ndarray  # (2,) x, y of the circle's centre, the post's axis at the height [m]
    radius: float  # [m]
    height: float  # [m]
    alpha0: float  # [rad]
    step: float  # [rad]
    steps: int
    roll: float  # [rad]
    tilt: float = 0.0  # [rad]
    azimuth: float = 0.0  # [rad]

    def angles(self) -> np.ndarray:
        """The polar angle α_k [rad] of every reference, ``(K + 1,)``."""
        return self.alpha0 + self.step * np.arange(self.steps + 1)

    def frame(self) -> np.ndarray:
        """``(3, 3)``: the circle's in-plane axes u, v (α = 0 and π/2) and its axis a, as columns."""
        return tilted_frame(self.tilt, self.azimuth)

    def references(self) -> np.ndarray:
        """``(K + 1, 12)``: the tool position on the circle [m], then R = [x y z] by rows."""
        alpha = self.angles()
        out = np.empty((len(alpha), 12))
        if self.tilt == 0.0:
            # The horizontal circle's own arithmetic, so that its references keep their bits.
            out[:, 0] = self.centre[0] + self.radius * np.cos(alpha)
            out[:, 1] = self.centre[1] + self.radius * np.sin(alpha)
            out[:, 2] = self.height
            radial = np.column_stack([np.cos(alpha), np.sin(alpha), np.zeros(len(alpha))])
            down = _DOWN
        else:
            frame = self.frame()
            radial = np.cos(alpha)[:, None] * frame[:, 0] + np.sin(alpha)[:, None] * frame[:, 1]
            out[:, :3] = np.array([*self.centre, self.height]) + self.radius * radial
            down = -frame[:, 2]
        for k in range(len(alpha)):
            z = -radial[k]
            x = math.cos(self.roll) * down + math.sin(self.roll) * np.cross(z, down)
            out[k, 3:] = np.column_stack([x, np.cross(z, x), z]).ravel()
        return out


def tilted_frame(tilt: float, azimuth: float) -> np.ndarray:
    """World x, y, z turned about (−sin φ, cos φ, 0) by θ (:class:`Contour`'s tilt), as columns ``(3, 3)``."""
    return chain._rotation(np.array([-math.sin(azimuth), math.cos(azimuth), 0.0]), tilt)


def _numbers(model: mujoco.MjModel) -> dict[str, float]:
    """The model's CONTOUR_NUMBERS that it has, each one finite number."""
    out = {}
    for name in CONTOUR_NUMBERS:
        nid = _id(model, mujoco.mjtObj.mjOBJ_NUMERIC, name)
        if nid < 0:
            continue
        value = model.numeric_data[model.numeric_adr[nid]: model.numeric_adr[nid] + model.numeric_size[nid]]
        if len(value) != 1 or not np.isfinite(value).all():
            raise ModelError(f"custom numeric '{name}' must hold one finite number")
        out[name] = float(value[0])
    return out


def read_contour(model: mujoco.MjModel) -> Contour | None:
    """The model's :class:`Contour`, None if it has no ``contour_*`` numeric; ModelError naming the number
    or the post otherwise."""
    numbers = _numbers(model)
    if not numbers:
        return None
    missing = [name for name in CONTOUR_NUMBERS[:4] if name not in numbers]
    if missing:
        raise ModelError(f"a contour needs the custom numeric '{missing[0]}'")
    tilt, azimuth = numbers.get("contour_tilt", 0.0), numbers.get("contour_tilt_azimuth", 0.0)
    if not 0 <= tilt < math.pi / 2:
        raise ModelError(f"custom numeric 'contour_tilt' must be in [0, π/2) [rad], it is {tilt:g}")
    axis = tilted_frame(tilt, azimuth)[:, 2]
    post = _require(model, mujoco.mjtObj.mjOBJ_GEOM, "geom", "obstacle")
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[post])
    if (model.geom_type[post] != mujoco.mjtGeom.mjGEOM_CYLINDER or model.geom_bodyid[post] != 0
            or abs(abs(rot[2::3] @ axis) - 1.0) > 1e-9):
        along = "vertical cylinder" if tilt == 0 else f"cylinder along the contour's axis (tilted {tilt:g} rad)"
        raise ModelError(f"geom 'obstacle' must be a {along} in the world body: the contour goes round it")
    steps = numbers["contour_steps"]
    if not (1 <= steps <= MAX_CONTOUR_STEPS and steps == round(steps)):
        raise ModelError(f"custom numeric 'contour_steps' must be a whole number in [1, {MAX_CONTOUR_STEPS}], "
                         f"it is {steps:g}")
    if not 0 < abs(numbers["contour_step"]) <= math.pi:
        raise ModelError(f"custom numeric 'contour_step' must be a non-zero angle of at most π rad, it is "
                         f"{numbers['contour_step']:g}")
    low, high = (model.geom_pos[post, 2] + s * model.geom_size[post, 1] * axis[2] for s in (-1.0, 1.0))
    height = numbers["contour_height"]
    if not low <= height <= high:
        raise ModelError(f"custom numeric 'contour_height' is {height:g} m; the post spans {low:g} to {high:g} m")
    standoff = numbers.get("contour_standoff", 0.0)
    if standoff < 0:
        raise ModelError(f"custom numeric 'contour_standoff' must be ≥ 0 [m], it is {standoff:g}")
    # The circle's centre is the post's axis at the height.
    centre = model.geom_pos[post]
    if tilt:
        centre = centre + (height - centre[2]) / axis[2] * axis
    return Contour(centre=centre[:2].copy(), radius=float(model.geom_size[post, 0]) + standoff,
                   height=height, alpha0=numbers["contour_alpha0"], step=numbers["contour_step"], steps=int(steps),
                   roll=numbers.get("contour_roll", 0.0), tilt=tilt, azimuth=azimuth)


@dataclass(frozen=True, eq=False)
class SpatialArm:
    """A serial chain of n hinges in space, its link capsules, control points and obstacles (module
    docstring). Lengths [m], angles [rad]; ids are MuJoCo's."""

    path: str
    model: mujoco.MjModel
    chain: chain.Chain
    joint_ids: np.ndarray  # (n,) in chain order
    qpos_adr: np.ndarray  # (n,)
    dof_adr: np.ndarray  # (n,)
    actuator_ids: np.ndarray  # (n,)
    body_ids: np.ndarray  # (n,) the body of each joint
    link_geom_ids: np.ndarray  # (n,) capsules link1 … linkN
    guarded_link_geom_ids: np.ndarray  # (g,) the link capsules the requirements guard and the verifier measures
    tool_geom_id: int  # the tool's capsule: geom tool, or the last link's
    ee_site_id: int
    ccp_site_ids: np.ndarray  # (c,)
    obstacle_geom_ids: tuple[int, ...]
    home: np.ndarray  # (n,)
    joint_ranges: np.ndarray  # (n, 2); (−inf, inf) for a joint without limits
    contour: Contour | None = None  # the model's contour task, if it has one
    pose_form: PoseForm = SPATIAL_POSE

    @property
    def n(self) -> int:
        return len(self.joint_ids)

    # The planar Arm's, which read only what both arms have.
    name = Arm.name
    make_data = Arm.make_data

    # --- the numpy reference of the clearance (clearance.link_distances and ccp_distances call these) ---

    @cached_property
    def obstacles(self) -> tuple[obstacles.Obstacle, ...]:
        """The obstacle geoms where the model puts them (obstacles.read_obstacles)."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = self.model.qpos0
        return obstacles.read_obstacles(self.model, data, self.obstacle_geom_ids)

    @cached_property
    def _local(self) -> tuple[list[tuple[int, np.ndarray, np.ndarray, float]], list[tuple[int, np.ndarray]]]:
        """Each guarded link capsule and then the tool's as (chain body, segment ends in the body's frame,
        radius), each CCP as (chain body, position in the body's frame)."""
        model, where = self.model, {int(b): i for i, b in enumerate(self.chain.body_ids)}
        caps = []
        for g in (*self.guarded_link_geom_ids, self.tool_geom_id):
            rot = np.empty(9)
            mujoco.mju_quat2Mat(rot, model.geom_quat[g])
            half = model.geom_size[g, 1] * rot.reshape(3, 3)[:, 2]
            caps.append((where[int(model.geom_bodyid[g])], model.geom_pos[g] - half, model.geom_pos[g] + half,
                         float(model.geom_size[g, 0])))
        points = [(where[int(model.site_bodyid[s])], np.array(model.site_pos[s], float)) for s in self.ccp_site_ids]
        return caps, points

    def _placed(self, q: np.ndarray) -> tuple[list[tuple[np.ndarray, np.ndarray, float]], list[np.ndarray]]:
        """At configurations ``q`` (T, n): each measured capsule's world segment ends (T, 3) and radius, each
        CCP's world positions (T, 3) (chain.py's kinematics, every body's frame in one pass)."""
        pos, rot = chain.body_frames(self.chain, q)
        caps, points = self._local
        segments = [(pos[:, b] + rot[:, b] @ a, pos[:, b] + rot[:, b] @ e, r) for b, a, e, r in caps]
        return segments, [pos[:, b] + rot[:, b] @ p for b, p in points]

    def _each(self, q: np.ndarray, one) -> np.ndarray:
        """``one(segments, points)`` at every configuration of ``q (..., n)``, as an array ``(..., k)``."""
        q = np.asarray(q, dtype=float)
        flat = q.reshape(-1, self.n)
        segments, points = self._placed(flat)
        out = np.array([one([(a[i], e[i], r) for a, e, r in segments], [p[i] for p in points])
                        for i in range(len(flat))])
        return out.reshape(q.shape[:-1] + out.shape[1:])

    def link_distances(self, q: np.ndarray) -> np.ndarray:
        """Surface-to-surface distance of every guarded link capsule and then the tool's to the nearest
        obstacle, ``(..., g + 1)`` [m] (clearance.py's layout)."""
        return self._each(q, lambda segments, _: [
            min(obstacles.segment_distance(o, a, b, r)[0] for o in self.obstacles) for a, b, r in segments])

    def ccp_distances(self, q: np.ndarray) -> np.ndarray:
        """Each CCP's signed distance to the nearest obstacle surface, ``(..., c)`` [m]."""
        return self._each(q, lambda _, points: [
            min(obstacles.point_distance(o, p)[0] for o in self.obstacles) for p in points])


def load_spatial_arm(path: str | Path) -> SpatialArm:
    """Read a spatial arm from an MJCF file (the module docstring's conventions); ModelError naming the
    element otherwise."""
    return spatial_arm(compile_model(path), str(path))


def compile_model(path: str | Path) -> mujoco.MjModel:
    """The compiled model of an MJCF file, through the planar loader's checks of hostile input (file
    size, includes, <size>, memory, textures, height fields: mjredund.model); ModelError otherwise."""
    path = Path(path)
    if not path.is_file():
        raise ModelError(f"model file not found: {path}")
    arrays = _scan(_read_text(path, str(path)), path.parent, str(path))
    return _compile(mujoco.MjSpec.from_file, str(path), str(path), arrays)


def spatial_arm(model: mujoco.MjModel, path: str = "<model>", check_home: bool = True) -> SpatialArm:
    """The :class:`SpatialArm` of a compiled model; its memory and numbers checked as the planar loader's.
    ``check_home=False`` skips the contour's home check, for a task generator still choosing the home."""
    _check_data_memory(int(model.narena) + 8 * int(model.nuserdata))
    _check_numbers(model)
    obj = mujoco.mjtObj
    c = chain.read_chain(model, "ee")
    body_ids = np.array(model.jnt_bodyid[c.joint_ids])
    geoms, acts = [], []
    for i, (jid, bid) in enumerate(zip(c.joint_ids, body_ids, strict=True), start=1):
        g = _require(model, obj.mjOBJ_GEOM, "geom", f"link{i}")
        if model.geom_bodyid[g] != bid or model.geom_type[g] != mujoco.mjtGeom.mjGEOM_CAPSULE:
            raise ModelError(f"geom 'link{i}' must be a capsule on the body of joint "
                             f"'{mujoco.mj_id2name(model, obj.mjOBJ_JOINT, jid)}'")
        drives = [a for a in range(model.nu) if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT
                  and model.actuator_trnid[a, 0] == jid and model.actuator_biasprm[a, 1] < 0]
        if len(drives) != 1:
            raise ModelError(f"joint '{mujoco.mj_id2name(model, obj.mjOBJ_JOINT, jid)}' needs one position "
                             f"actuator (kp > 0), it has {len(drives)}")
        geoms.append(g)
        acts.append(drives[0])
    ccps = []
    while (sid := _id(model, obj.mjOBJ_SITE, f"ccp{len(ccps) + 1}")) >= 0:
        if int(model.site_bodyid[sid]) not in set(c.body_ids.tolist()):
            raise ModelError(f"site 'ccp{len(ccps) + 1}' must be on a body of the chain")
        ccps.append(sid)
    tool = _id(model, obj.mjOBJ_GEOM, "tool")
    if tool >= 0 and (model.geom_bodyid[tool] != body_ids[-1]
                      or model.geom_type[tool] != mujoco.mjtGeom.mjGEOM_CAPSULE):
        raise ModelError(f"geom 'tool' must be a capsule on the body of joint "
                         f"'{mujoco.mj_id2name(model, obj.mjOBJ_JOINT, c.joint_ids[-1])}'")
    guarded = geoms if tool >= 0 else geoms[:-1]
    obstacle_ids = _obstacle_geoms(model)
    key = _require(model, obj.mjOBJ_KEY, "keyframe", "home")
    home = model.key_qpos[key][c.qpos_adr].copy()
    if not np.allclose(model.key_ctrl[key][acts], home, atol=1e-9):
        raise ModelError("keyframe 'home' must have ctrl equal to qpos")
    ranges = np.where(model.jnt_limited[c.joint_ids, None].astype(bool), model.jnt_range[c.joint_ids],
                      np.array([-np.inf, np.inf]))
    outside = (home < ranges[:, 0]) | (home > ranges[:, 1])
    if outside.any():
        j = int(np.argmax(outside))
        raise ModelError(f"keyframe 'home' puts joint {j + 1} at {home[j]:.4g} rad, outside its range "
                         f"[{ranges[j, 0]:.4g}, {ranges[j, 1]:.4g}]")
    arm = SpatialArm(path=path, model=model, chain=c, joint_ids=c.joint_ids.copy(), qpos_adr=c.qpos_adr.copy(),
                     dof_adr=model.jnt_dofadr[c.joint_ids].copy(), actuator_ids=np.array(acts), body_ids=body_ids,
                     link_geom_ids=np.array(geoms), guarded_link_geom_ids=np.array(guarded),
                     tool_geom_id=int(tool if tool >= 0 else geoms[-1]), ee_site_id=c.tool_site_id,
                     ccp_site_ids=np.array(ccps, int), obstacle_geom_ids=obstacle_ids, home=home,
                     joint_ranges=ranges, contour=read_contour(model))
    if arm.contour is not None and check_home:
        _check_home(arm)
    return arm


def _obstacle_geoms(model: mujoco.MjModel) -> tuple[int, ...]:
    """The obstacle geoms (module docstring): those the custom text ``obstacles`` names, else every geom
    named ``obstacle`` or ``obstacle<digits>``; each in the world body."""
    obj = mujoco.mjtObj
    text = _id(model, obj.mjOBJ_TEXT, "obstacles")
    if text >= 0:
        adr = model.text_adr[text]
        names = bytes(model.text_data[adr: adr + model.text_size[text]]).decode().rstrip("\0").split()
        ids = tuple(_require(model, obj.mjOBJ_GEOM, "geom", name) for name in names)
    else:
        ids = tuple(g for g in range(model.ngeom)
                    if _OBSTACLE_NAME.fullmatch(mujoco.mj_id2name(model, obj.mjOBJ_GEOM, g) or ""))
    if not ids:
        raise ModelError("model has no geom named 'obstacle' or 'obstacle1', 'obstacle2', ...")
    for g in ids:
        if model.geom_bodyid[g] != 0:
            raise ModelError(f"geom '{mujoco.mj_id2name(model, obj.mjOBJ_GEOM, g)}' must be in the world body")
    return ids


def _check_home(arm: SpatialArm) -> None:
    """A contour task starts where it can: every reference in the arm's reach, home on reference 0 within
    ε_d, and home clear (no guarded link touching an obstacle, the tool no deeper than the requirements'
    allowance); ModelError saying which otherwise."""
    refs = arm.contour.references()
    anchors, _, tip, rot = chain.frames(arm.chain, arm.home)
    # The last joint's anchor is fixed in the tool's frame, and no chain of rigid links stretches further
    # than the sum of its consecutive anchors' distances: the reach of that anchor from the first.
    wrist = refs[:, :3] + refs[:, 3:].reshape(-1, 3, 3) @ (rot.T @ (anchors[-1] - tip))
    reach = float(np.linalg.norm(np.diff(anchors, axis=0), axis=1).sum())
    far = np.linalg.norm(wrist - anchors[0], axis=1)
    if (far > reach).any():
        k = int(np.argmax(far > reach))
        raise ModelError(f"the contour leaves the arm's reach at step {k}: its last joint would be "
                         f"{far[k]:.3f} m from the first, the arm reaches {reach:.3f} m")
    err = SpatialProblem(arm, pose_references=refs[:2]).pose_error(arm.home, 0)
    if (np.abs(err) > TOLERANCE).any():
        mm, deg = err[:3] * 1e3, np.degrees(err[3:])
        raise ModelError(f"keyframe 'home' is off the contour's first reference: pose error ({mm[0]:.2f}, "
                         f"{mm[1]:.2f}, {mm[2]:.2f}) mm, ({deg[0]:.3f}, {deg[1]:.3f}, {deg[2]:.3f})°; ε_d is "
                         f"{TOLERANCE[0] * 1e3:g} mm and {math.degrees(TOLERANCE[3]):g}° per row")
    links, tool = clearance.split(arm.link_distances(arm.home))
    name = lambda g: mujoco.mj_id2name(arm.model, mujoco.mjtObj.mjOBJ_GEOM, int(g))  # noqa: E731
    if (links <= 0).any():
        i = int(np.argmax(links <= 0))
        raise ModelError(f"keyframe 'home' puts geom '{name(arm.guarded_link_geom_ids[i])}' in collision, "
                         f"{-links[i] * 1e3:.2f} mm into an obstacle; the task starts clear of them")
    allowance = REQUIREMENTS["ccp"].tool_allowance
    if tool < allowance:
        raise ModelError(f"keyframe 'home' puts the tool in collision, {-tool * 1e3:.2f} mm into an obstacle; "
                         f"at most {-allowance * 1e3:g} mm")


def swing_path(arm: SpatialArm, swing: np.ndarray = DEFAULT_SWING, steps: int = DEFAULT_STEPS) -> np.ndarray:
    """``(steps + 1, n)`` [rad]: every joint from home by ``swing`` (n,) [rad], at rest at both ends:
    q_k = home + swing · (1 − cos(π k / K)) / 2."""
    s = 0.5 * (1.0 - np.cos(np.pi * np.arange(steps + 1) / steps))
    return arm.home + s[:, None] * np.asarray(swing, dtype=float)


@dataclass(frozen=True, eq=False)
class SpatialProblem(PathCheck):
    """A six-row pose task on a :class:`SpatialArm` under one clearance requirement.

    ``clearance`` and ``d0`` as :class:`mjredund.task.Problem`'s. ``pose_references`` ``(K + 1, 12)``:
    the tool position [m] and rotation by rows at k = 0 … K; default the arm's contour's, or without
    one the poses along ``swing_path(arm)``. ``tolerance``: ε_d ``(6,)`` [m, m, m, rad, rad, rad], each
    |error row| at most it (the rotation rows are the rotation vector of R R_dᵀ, in the world frame).
    """

    arm: SpatialArm
    clearance: str | Requirement = "ccp"
    d0: float | None = None
    pose_references: np.ndarray = field(default=None)
    tolerance: np.ndarray = field(default_factory=lambda: TOLERANCE.copy())
    requirement: Requirement = field(init=False)

    rows = chain.POSE_ROWS

    def __post_init__(self):
        self._resolve_requirement()
        if self.pose_references is not None:
            refs = np.asarray(self.pose_references, dtype=float)
        elif self.arm.contour is not None:
            refs = self.arm.contour.references()
        else:
            refs = SPATIAL_POSE.at(self.arm, swing_path(self.arm))
        if refs.ndim != 2 or refs.shape[1] != 12 or len(refs) < 2:
            raise ParameterError(f"pose_references must have shape (K + 1, 12) with K >= 1, it has {refs.shape}")
        object.__setattr__(self, "pose_references", refs)
        tol = np.asarray(self.tolerance, dtype=float)
        if tol.shape != (len(self.rows),):
            raise ParameterError(f"tolerance must have one value per row ({len(self.rows)}), it has {tol.shape}")
        object.__setattr__(self, "tolerance", tol)

    @property
    def steps(self) -> int:
        return len(self.pose_references) - 1

    def pose_error(self, q: np.ndarray, k) -> np.ndarray:
        """The six rows of the tool's pose error at configurations ``q (..., n)`` against references ``k``,
        ``(..., 6)``: position − reference [m], and the rotation vector of R R_dᵀ [rad]."""
        pose = SPATIAL_POSE.at(self.arm, q)
        ref = self.pose_references[k]
        rot = pose[..., 3:].reshape(pose.shape[:-1] + (3, 3))
        ref_rot = ref[..., 3:].reshape(ref.shape[:-1] + (3, 3))
        turn = rotation_vector(rot @ np.swapaxes(ref_rot, -1, -2))
        return np.concatenate([pose[..., :3] - ref[..., :3], turn], axis=-1)

    def _pose_violation(self, q, ks):
        err = self.pose_error(q, ks)
        over = np.any(np.abs(err) > self.tolerance, axis=1)
        if not over.any():
            return []
        i = int(np.argmax(over))
        mm, deg = err[i, :3] * 1e3, np.degrees(err[i, 3:])
        return [Violation.at(int(ks[i]), POSE6(x=mm[0], y=mm[1], z=mm[2], rx=deg[0], ry=deg[1], rz=deg[2]))]
