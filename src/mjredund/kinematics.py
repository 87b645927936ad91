"""Batch forward kinematics and Jacobians of a planar chain, in numpy (the solvers' hot path).

Every function takes configurations ``q`` of shape ``(n,)`` or ``(P, n)`` [rad] and keeps the leading
shape. Link i (0-based) has absolute angle ``s_i = base_yaw + q_0 + … + q_i``; joint i sits at
``joints[..., i, :]`` and the tool tip at ``joints[..., n, :]``.
"""

from __future__ import annotations

import numpy as np

from mjredund.model import Arm


def link_angles(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Absolute angle of every link, ``(..., n)`` [rad]."""
    return arm.base_yaw + np.cumsum(q, axis=-1)


def joint_positions(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Positions of joints 1..n and the tool tip, ``(..., n + 1, 2)`` [m]."""
    s = link_angles(arm, q)
    steps = arm.lengths[:, None] * np.stack([np.cos(s), np.sin(s)], axis=-1)
    out = np.empty((*s.shape[:-1], arm.n + 1, 2))
    out[..., 0, :] = arm.base
    np.cumsum(steps, axis=-2, out=out[..., 1:, :])
    out[..., 1:, :] += arm.base
    return out


def tool_pose(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Tool pose ``(x, y, φ)``, ``(..., 3)``; φ is the unwrapped sum of the joint angles."""
    s = link_angles(arm, q)
    x = arm.base[0] + np.sum(arm.lengths * np.cos(s), axis=-1)
    y = arm.base[1] + np.sum(arm.lengths * np.sin(s), axis=-1)
    return np.stack([x, y, s[..., -1]], axis=-1)


def _perp(v: np.ndarray) -> np.ndarray:
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def pose_jacobian(arm: Arm, q: np.ndarray) -> np.ndarray:
    """∂(x, y, φ)/∂q, ``(..., 3, n)``."""
    p = joint_positions(arm, q)
    lever = p[..., -1:, :] - p[..., :-1, :]  # (..., n, 2): tip relative to each joint
    jac = np.empty((*p.shape[:-2], 3, arm.n))
    jac[..., 0, :] = -lever[..., 1]
    jac[..., 1, :] = lever[..., 0]
    jac[..., 2, :] = 1.0
    return jac


def link_points(arm: Arm, q: np.ndarray, links: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Points at ``offsets`` [m] along ``links`` (0-based), ``(..., c, 2)``; offsets may be ``(..., c)``."""
    p = joint_positions(arm, q)
    s = link_angles(arm, q)[..., links]
    offsets = np.asarray(offsets, dtype=float)
    return p[..., links, :] + offsets[..., None] * np.stack([np.cos(s), np.sin(s)], axis=-1)


def link_point_jacobian(arm: Arm, q: np.ndarray, links: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """∂point/∂q of the points of :func:`link_points`, ``(..., c, 2, n)``.

    A joint moves a point on link b only if it is joint b or closer to the base: then the point
    turns about that joint, velocity ⊥ to the lever arm.
    """
    p = joint_positions(arm, q)
    pts = link_points(arm, q, links, offsets)
    lever = pts[..., :, None, :] - p[..., None, :-1, :]  # (..., c, n, 2)
    jac = np.swapaxes(_perp(lever), -1, -2)  # (..., c, 2, n)
    mask = np.arange(arm.n)[None, :] <= np.asarray(links)[:, None]  # (c, n)
    return jac * mask[:, None, :]


def ccp_positions(arm: Arm, q: np.ndarray) -> np.ndarray:
    """Configuration control points, ``(..., c, 2)`` [m]."""
    return link_points(arm, q, arm.ccp_links, arm.ccp_offsets)


def ccp_jacobian(arm: Arm, q: np.ndarray) -> np.ndarray:
    """∂CCP/∂q, ``(..., c, 2, n)``."""
    return link_point_jacobian(arm, q, arm.ccp_links, arm.ccp_offsets)
