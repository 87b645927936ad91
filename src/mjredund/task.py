"""The contour task: the references of eq. 25 (SPEC §1), the tolerance ε_d and the pose error."""

from __future__ import annotations

import math

import numpy as np

from mjredund.model import Arm

# ε_d: |x − x_d|, |y − y_d| [m] and |φ − φ_d| [rad] at every step k ≥ 1 (paper §5).
TOLERANCE = np.array([1e-3, 1e-3, math.radians(0.1)])
# ccp: avoidance acts on the configuration control points (the paper); links: on the whole link
# geometry (SPEC §3).
CLEARANCE_MODES = ("ccp", "links")
# Largest joint move between consecutive references: a reference path is a motion (SPEC §1).
MAX_JOINT_STEP = math.radians(10.0)


def references(arm: Arm) -> np.ndarray:
    """Reference poses ``(x_d, y_d, φ_d)`` for k = 0 … n_g, ``(n_g + 1, 3)``."""
    k = np.arange(arm.contour_steps + 1)
    alpha = arm.contour_alpha0 + k * arm.contour_step
    return np.stack(
        [
            arm.obstacle_centre[0] + arm.obstacle_radius * np.cos(alpha),
            arm.obstacle_centre[1] + arm.obstacle_radius * np.sin(alpha),
            arm.contour_phi0 + k * arm.contour_step,
        ],
        axis=1,
    )


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles folded into [−π, π)."""
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def pose_error(pose: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """``pose − ref`` with the angle wrapped, ``(..., 3)``; a full turn of φ is no error."""
    err = np.asarray(pose, dtype=float) - ref
    err[..., 2] = wrap_angle(err[..., 2])
    return err


def within_tolerance(err: np.ndarray, tol: np.ndarray = TOLERANCE) -> np.ndarray:
    """Whether each pose error ``(..., 3)`` is inside ε_d on all three components."""
    return np.all(np.abs(err) <= tol, axis=-1)
