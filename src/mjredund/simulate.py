"""Position-actuated rollout of a joint reference path in MuJoCo (placeholder being written)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_STEP_TIME = 0.05  # [s] per reference step: one 120-step circle takes 6 s


@dataclass(frozen=True, eq=False)
class Rollout:
    """The executed motion, sampled at every physics step (T samples, t = 0 first)."""

    q_refs: np.ndarray  # (K + 1, n) the joint references that were tracked
    step_time: float  # [s] per reference step
    time: np.ndarray  # (T,) [s]
    qpos: np.ndarray  # (T, n) executed joint angles [rad]
    ctrl: np.ndarray  # (T, n) actuator targets [rad]
    tool_pose: np.ndarray  # (T, 3) executed (x, y, φ) of site ee, φ wrapped to (−π, π]
    link_distances: np.ndarray  # (T, n) mj_geomDistance of each link geom to the obstacle [m]
    contacts: np.ndarray  # (T, n) number of link–obstacle contacts of each link
    wall_time: float  # [s] spent in the rollout, verification included

    @property
    def realtime_factor(self) -> float:
        return float(self.time[-1] / self.wall_time) if self.wall_time > 0 else float("inf")


def rollout(arm, q_refs: np.ndarray, step_time: float = DEFAULT_STEP_TIME) -> Rollout:
    raise NotImplementedError("simulate.rollout is being written")
