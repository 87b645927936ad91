"""Chain: a serial chain of hinge joints as MuJoCo defines it, its forward kinematics and 6×n Jacobian.

Read from a compiled MjModel: every body from the world to the tool site's body, with its position and
orientation relative to its parent (``body_pos``, ``body_quat``), and on it at most one hinge (its anchor
``jnt_pos`` and unit axis ``jnt_axis`` in the body's frame, turned by ``qpos − qpos0`` as MuJoCo turns
it). This is the numpy reference of the spatial kinematics, tested against MuJoCo's ``site_xpos``,
``site_xmat`` and ``mj_jacSite``; the planar arm is the case whose axes are all z.

A task selects m of the six pose rows (x, y, z, and rotation about x, y, z); the redundancy r = n − m
follows from the rows chosen (:func:`redundancy`), never from the arm alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from mjredund.errors import ModelError

MAX_CHAIN_JOINTS = 32
POSE_ROWS = ("x", "y", "z", "rx", "ry", "rz")  # rows of the geometric Jacobian: linear, then angular
_JOINT_KIND = {int(mujoco.mjtJoint.mjJNT_FREE): "free", int(mujoco.mjtJoint.mjJNT_BALL): "ball",
               int(mujoco.mjtJoint.mjJNT_SLIDE): "slide", int(mujoco.mjtJoint.mjJNT_HINGE): "hinge"}


@dataclass(frozen=True, eq=False)
class Chain:
    """The bodies from the world to the tool, and the hinge on each (if any), in MuJoCo's terms.

    Each of the ``nb`` bodies of the path holds its offset from its parent (``pos`` (nb, 3) [m], ``rot``
    (nb, 3, 3)) and ``joint[b]``: the index of its hinge in chain order, or −1. ``anchor`` (n, 3) [m] and
    ``axis`` (n, 3) are each hinge's in its body's frame, ``qpos0`` (n,) [rad] its reference angle.
    The tool site sits at ``tool_pos`` [m], ``tool_rot`` in the last body's frame.
    """

    body_ids: np.ndarray  # (nb,) MuJoCo body ids, world's child first
    pos: np.ndarray  # (nb, 3)
    rot: np.ndarray  # (nb, 3, 3)
    joint: np.ndarray  # (nb,) index into the chain's joints, or -1
    joint_ids: np.ndarray  # (n,) MuJoCo joint ids in chain order
    qpos_adr: np.ndarray  # (n,)
    anchor: np.ndarray  # (n, 3)
    axis: np.ndarray  # (n, 3) unit
    qpos0: np.ndarray  # (n,)
    tool_site_id: int
    tool_pos: np.ndarray  # (3,)
    tool_rot: np.ndarray  # (3, 3)

    @property
    def n(self) -> int:
        return len(self.joint_ids)


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, idx: int) -> str:
    return mujoco.mj_id2name(model, obj, idx) or f"#{idx}"


def _quat_matrix(quat: np.ndarray) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(quat, dtype=float))
    return out.reshape(3, 3)


def read_chain(model: mujoco.MjModel, tool_site: str = "ee") -> Chain:
    """The serial chain of hinges that carries site ``tool_site``; ModelError (one line, naming the joint
    or body) for a model that is not one: a ball, free or slide joint on the path, two joints on one
    body, a joint off the path (a branch, or a joint beyond the tool), or more than MAX_CHAIN_JOINTS."""
    sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, tool_site)
    if sid < 0:
        raise ModelError(f"model has no site named '{tool_site}' for the tool")
    path = []
    body = int(model.site_bodyid[sid])
    while body != 0:
        path.append(body)
        body = int(model.body_parentid[body])
    path.reverse()
    on_path = set(path)
    for j in range(model.njnt):
        if int(model.jnt_bodyid[j]) not in on_path:
            jb = int(model.jnt_bodyid[j])
            beyond = any(int(a) == path[-1] for a in _ancestors(model, jb)) if path else False
            where = "beyond the tool site" if beyond else "off the path from the world to the tool (a branch)"
            raise ModelError(f"joint '{_name(model, mujoco.mjtObj.mjOBJ_JOINT, j)}' on body "
                             f"'{_name(model, mujoco.mjtObj.mjOBJ_BODY, jb)}' is {where}; a chain has its joints "
                             "on the bodies between the world and the tool")
    joint_of_body = np.full(len(path), -1)
    joint_ids = []
    for b, body in enumerate(path):
        ids = [j for j in range(model.njnt) if int(model.jnt_bodyid[j]) == body]
        for j in ids:
            kind = _JOINT_KIND.get(int(model.jnt_type[j]), "unknown")
            if kind != "hinge":
                raise ModelError(f"joint '{_name(model, mujoco.mjtObj.mjOBJ_JOINT, j)}' is a {kind} joint; a chain "
                                 "has hinge joints only")
        if len(ids) > 1:
            raise ModelError(f"body '{_name(model, mujoco.mjtObj.mjOBJ_BODY, body)}' has {len(ids)} joints; a chain "
                             "has at most one per body")
        if ids:
            joint_of_body[b] = len(joint_ids)
            joint_ids.append(ids[0])
    if not joint_ids:
        raise ModelError(f"no hinge joint moves site '{tool_site}'")
    if len(joint_ids) > MAX_CHAIN_JOINTS:
        raise ModelError(f"the chain has {len(joint_ids)} joints; at most {MAX_CHAIN_JOINTS}")
    jids = np.array(joint_ids)
    axis = np.array(model.jnt_axis[jids], dtype=float)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)  # MuJoCo normalises at compile time; keep it exact
    return Chain(
        body_ids=np.array(path), pos=np.array(model.body_pos[path], dtype=float),
        rot=np.array([_quat_matrix(model.body_quat[b]) for b in path]), joint=joint_of_body,
        joint_ids=jids, qpos_adr=np.array(model.jnt_qposadr[jids]), anchor=np.array(model.jnt_pos[jids], dtype=float),
        axis=axis, qpos0=np.array(model.qpos0[model.jnt_qposadr[jids]], dtype=float), tool_site_id=sid,
        tool_pos=np.array(model.site_pos[sid], dtype=float), tool_rot=_quat_matrix(model.site_quat[sid]))


def _ancestors(model: mujoco.MjModel, body: int):
    while body != 0:
        body = int(model.body_parentid[body])
        yield body


def _rotation(axis: np.ndarray, angle) -> np.ndarray:
    """Rodrigues: the rotations ``(..., 3, 3)`` by ``angle`` ``(...)`` [rad] about unit ``axis``."""
    x, y, z = axis
    angle = np.asarray(angle, dtype=float)
    c, s = np.cos(angle), np.sin(angle)
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + s[..., None, None] * k + (1.0 - c)[..., None, None] * (k @ k)


def _pass(chain: Chain, q: np.ndarray, bodies: bool):
    """The one pass down the chain at ``q`` (..., n): anchors, axes, the last body's frame (p, r) and, if
    ``bodies``, every body's world frame after its joint turned (positions (..., B, 3), rotations
    (..., B, 3, 3)). A batch of configurations is one pass of stacked products, with the same rounding as
    one configuration at a time."""
    q = np.asarray(q, dtype=float)
    lead = q.shape[:-1]
    p, r = np.zeros(lead + (3,)), np.broadcast_to(np.eye(3), lead + (3, 3))
    anchors, axes = np.empty(lead + (chain.n, 3)), np.empty(lead + (chain.n, 3))
    count = len(chain.body_ids)
    body_pos = np.empty(lead + (count, 3)) if bodies else None
    body_rot = np.empty(lead + (count, 3, 3)) if bodies else None
    for b in range(count):
        p = p + r @ chain.pos[b]
        r = r @ chain.rot[b]
        i = chain.joint[b]
        if i >= 0:
            a = p + r @ chain.anchor[i]
            r = r @ _rotation(chain.axis[i], q[..., i] - chain.qpos0[i])
            p = a - r @ chain.anchor[i]  # the anchor stays where it is while the body turns about it
            anchors[..., i, :], axes[..., i, :] = a, r @ chain.axis[i]
        if bodies:
            body_pos[..., b, :], body_rot[..., b, :, :] = p, r
    return anchors, axes, p, r, body_pos, body_rot


def frames(chain: Chain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """At joint angles ``q`` (..., n) [rad]: each joint's world anchor (..., n, 3) [m] and axis (..., n, 3),
    and the tool's world position (..., 3) [m] and rotation (..., 3, 3). Stacks of configurations are
    taken in one pass (the verifier takes the pose of every physics sample)."""
    anchors, axes, p, r, _, _ = _pass(chain, q, False)
    return anchors, axes, p + r @ chain.tool_pos, r @ chain.tool_rot


def body_frames(chain: Chain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every body of the chain's world frame at ``q`` (..., n) [rad]: positions (..., B, 3) [m] and
    rotations (..., B, 3, 3), B = len(chain.body_ids), in chain order."""
    _, _, _, _, pos, rot = _pass(chain, q, True)
    return pos, rot


def tool_frame(chain: Chain, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The tool's world position (..., 3) [m] and rotation (..., 3, 3) at ``q`` (..., n) [rad]."""
    _, _, pos, rot = frames(chain, q)
    return pos, rot


def jacobian(chain: Chain, q: np.ndarray) -> np.ndarray:
    """The tool's 6×n geometric Jacobian at ``q``: rows x, y, z [m/rad], then rotation about x, y, z."""
    anchors, axes, tip, _ = frames(chain, q)
    return np.vstack([np.cross(axes, tip - anchors).T, axes.T])


def rotation_angle(r_desired: np.ndarray, r: np.ndarray):
    """The angle [rad, in [0, π]] of the rotation R_dᵀR: the orientation error of ``r`` against ``r_desired``;
    a float for one pair of (3, 3), an array ``(...)`` for stacks of them."""
    e = np.swapaxes(np.asarray(r_desired, dtype=float), -1, -2) @ np.asarray(r, dtype=float)
    sine = 0.5 * np.sqrt((e[..., 2, 1] - e[..., 1, 2]) ** 2 + (e[..., 0, 2] - e[..., 2, 0]) ** 2
                         + (e[..., 1, 0] - e[..., 0, 1]) ** 2)
    angle = np.arctan2(sine, 0.5 * (np.trace(e, axis1=-2, axis2=-1) - 1.0))  # exact near 0 and π, unlike arccos
    return float(angle) if angle.ndim == 0 else angle


def select_rows(rows: str | tuple[str, ...]) -> np.ndarray:
    """Indices into the six pose rows of a task's ``rows`` (e.g. ``("x", "y", "rz")`` for the planar arm)."""
    names = tuple(rows.split(",")) if isinstance(rows, str) else tuple(rows)
    unknown = [r for r in names if r not in POSE_ROWS]
    if unknown or not names or len(set(names)) != len(names):
        raise ModelError(f"task rows must be distinct names from {', '.join(POSE_ROWS)}, not {', '.join(names)}")
    return np.array([POSE_ROWS.index(r) for r in names])


def redundancy(chain: Chain, rows: str | tuple[str, ...]) -> int:
    """r = n − m: the joints beyond the m task rows (negative for a task the chain cannot hold)."""
    return chain.n - len(select_rows(rows))
