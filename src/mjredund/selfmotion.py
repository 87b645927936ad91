"""The self-motion manifold of a planar 4R arm at a tool pose, in closed form: θ1 and the elbow branch.

With n − m = 1 (four joints, pose (x, y, φ)) the configurations that meet a pose exactly form a curve.
The tool angle φ fixes the wrist (joint 4) at ``tip − l4 (cos φ, sin φ)``; θ1 places joint 2 on a circle
about the base; the 2R chain of links 2 and 3 then reaches the wrist in one of two elbow branches
(``elbow = ±1``: the sign of θ3); θ4 closes φ. Angles in [rad], lengths in [m].
"""

from __future__ import annotations

import numpy as np

from mjredund.errors import MjRedundError
from mjredund.model import Arm
from mjredund.task import wrap_angle

POSE_DOF = 3  # (x, y, φ) in the plane
BRANCHES = (1.0, -1.0)  # elbow sign of θ3


def redundancy(n_joints: int) -> int:
    """r = n − m of the planar pose task on an arm of ``n_joints`` hinge joints."""
    return n_joints - POSE_DOF


def check_one_redundancy(arm: Arm) -> None:
    """Raise MjRedundError unless the arm has exactly one degree of redundancy for the planar pose."""
    if redundancy(arm.n) != 1:
        raise MjRedundError(
            f"the self-motion manifold is parameterised for one degree of redundancy (n − m = 1: "
            f"{POSE_DOF + 1} joints for the planar pose task); model '{arm.name}' has {arm.n} joints "
            f"(n − m = {redundancy(arm.n)})")


def wrist_points(arm: Arm, pose: np.ndarray) -> np.ndarray:
    """Position of the last joint for tool poses ``(..., 3)``, ``(..., 2)`` [m]."""
    pose = np.asarray(pose, dtype=float)
    phi = pose[..., 2]
    return pose[..., :2] - arm.lengths[-1] * np.stack([np.cos(phi), np.sin(phi)], axis=-1)


def configurations(arm: Arm, pose: np.ndarray, theta1: np.ndarray, elbow: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Joint angles ``(..., 4)`` meeting ``pose`` exactly at ``theta1`` on the ``elbow`` branch.

    ``pose`` ``(..., 3)``, ``theta1`` and ``elbow`` (±1) broadcast against ``pose[..., 0]``. Returns the
    configurations (θ1 as given, θ2…θ4 in (−π, π] plus whatever θ1 and φ carry) and a mask of the
    reachable ones; unreachable entries hold NaN.
    """
    check_one_redundancy(arm)
    pose = np.asarray(pose, dtype=float)
    theta1 = np.asarray(theta1, dtype=float)
    elbow = np.asarray(elbow, dtype=float)
    l1, l2, l3, _ = arm.lengths
    wrist = wrist_points(arm, pose)
    s1 = arm.base_yaw + theta1
    rel = wrist - arm.base  # (..., 2), broadcast below
    dx = rel[..., 0] - l1 * np.cos(s1)
    dy = rel[..., 1] - l1 * np.sin(s1)
    cos3 = (dx * dx + dy * dy - l2 * l2 - l3 * l3) / (2.0 * l2 * l3)
    reachable = np.abs(cos3) <= 1.0
    q3 = elbow * np.arccos(np.where(reachable, cos3, np.nan))
    s2 = np.arctan2(dy, dx) - np.arctan2(l3 * np.sin(q3), l2 + l3 * np.cos(q3))
    s3 = s2 + q3
    q = np.stack(np.broadcast_arrays(theta1, s2 - s1, q3, pose[..., 2] - s3), axis=-1)
    return q, np.broadcast_to(reachable, q.shape[:-1]).copy()


def _circle_angles(centre_to: np.ndarray, radius_a: np.ndarray, radius_b: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Directions (from circle A's centre) of the two intersections of circle A (radius ``radius_a``)
    with circle B (radius ``radius_b``, centred ``centre_to`` from A's centre), ``(..., 2)``; NaN where
    the circles do not meet."""
    dist = np.linalg.norm(centre_to, axis=-1)
    cos_a = (radius_a ** 2 + dist ** 2 - radius_b ** 2) / (2.0 * radius_a * dist)
    half = np.arccos(np.where(np.abs(cos_a) <= 1.0, cos_a, np.nan))
    base = np.arctan2(centre_to[..., 1], centre_to[..., 0])
    return np.stack([base + half, base - half], axis=-1), np.abs(cos_a) <= 1.0


def holding(arm: Arm, pose: np.ndarray, joint: int, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The points of the curve at ``pose`` whose joint ``joint`` (0-based) equals ``value`` [rad].

    ``pose`` ``(3,)``, ``value`` ``(S,)``. Returns θ1 and elbow ``(S, 2)`` of the (up to) two
    solutions; NaN θ1 where there is none. Joint 0 gives θ1 itself on both branches.
    """
    check_one_redundancy(arm)
    value = np.asarray(value, dtype=float)
    l1, l2, l3, _ = arm.lengths
    wrist = wrist_points(arm, pose) - arm.base
    phi = float(pose[2])
    if joint == 0:
        theta1 = np.stack([value, value], axis=-1)
        return theta1, np.broadcast_to(np.array(BRANCHES), theta1.shape).copy()
    if joint == 2:  # the elbow fixes the distance from joint 2 to the wrist
        reach = np.sqrt(l2 * l2 + l3 * l3 + 2.0 * l2 * l3 * np.cos(value))
        s1, _ = _circle_angles(wrist, l1, reach)
        elbow = np.where(np.sin(value) >= 0.0, 1.0, -1.0)[:, None]
        return s1 - arm.base_yaw, np.broadcast_to(elbow, s1.shape).copy()
    if joint == 1:  # θ2 fixes the triangle base - joint 2 - joint 3
        u = np.stack([l1 + l2 * np.cos(value), l2 * np.sin(value)], axis=-1)
        radius = np.linalg.norm(u, axis=-1)
        gamma, _ = _circle_angles(wrist, radius, l3)
        s1 = gamma - np.arctan2(u[:, 1], u[:, 0])[:, None]
        p3 = radius[:, None, None] * np.stack([np.cos(gamma), np.sin(gamma)], axis=-1)
        s3 = np.arctan2(wrist[1] - p3[..., 1], wrist[0] - p3[..., 0])
        q3 = wrap_angle(s3 - (s1 + value[:, None]))
    elif joint == 3:  # θ4 fixes link 3's direction, hence joint 3
        s3 = phi - value
        p3 = wrist - l3 * np.stack([np.cos(s3), np.sin(s3)], axis=-1)  # (S, 2), from the base
        s1, _ = _circle_angles(p3[:, None, :], l1, l2)  # joint 2 on both circles
        s1 = s1[:, 0, :]
        p2 = l1 * np.stack([np.cos(s1), np.sin(s1)], axis=-1)
        s2 = np.arctan2(p3[:, None, 1] - p2[..., 1], p3[:, None, 0] - p2[..., 0])
        q3 = wrap_angle(s3[:, None] - s2)
    else:
        raise ValueError(f"joint must be 0 … 3, not {joint}")
    elbow = np.where(q3 >= 0.0, 1.0, -1.0)
    return s1 - arm.base_yaw, elbow
