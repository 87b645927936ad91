"""The whole self-motion set of a seven-joint arm at a fully given tool pose: every branch, sampled.

With all six pose rows fixed, a seven-joint chain has one degree of redundancy, and the configurations
that reach the pose form a union of closed curves. A programme that looks for the globally least motion
needs every one of them, sampled along a curve parameter. Three methods, one result (:class:`SelfMotion`):

- :class:`ArmAngleSolver`, an SRS arm (joints 1–3 and 5–7 each meet in one point, the shoulder S and the
  wrist W, as the KUKA iiwa's): Shimizu et al. 2008's arm angle ψ. The pose fixes W, hence |SW| and the
  elbow joint 4 (two bends, ``elbow`` ±1); the elbow point E then lies on a circle about SW, and ψ is its
  angle about SW from the reference plane, the plane through SW and the base axis (joint 1's): Shimizu
  et al.'s, where the arm lies with joint 3 at zero (ψ is 0 or π there, the test checks it); ψ = 0 with E
  on the side the base axis points to, so on some branches ψ is theirs plus a half turn. ψ fixes the
  shoulder's rotation, which joints 1–3 make in two ways (``shoulder`` ±1), and then the wrist's, made by
  joints 5–7 in two ways (``wrist`` ±1): 8 configurations at each ψ, on 8 closed curves ψ ∈ [−π, π) (the
  elbow's bend does not change along them), before the joint ranges cut them into arcs.
- :class:`Q7Solver`, an arm whose joints 1–3 meet in one point O2 and whose joints 5 and 6 meet in
  another, O6, as the Franka Panda: He & Liu 2021's closed form for a given q7. With q7 the frame of
  joint 6 is known, and so O6; |O2 O6| fixes joint 4 (two bends, ``elbow`` ±1); the shoulder turns O6
  about O2O6 until joints 5 and 6 can make the rest of the orientation (two turns, ``wrist`` ±1, the two
  roots of A cos φ + B sin φ = C: He & Liu's two cases of q6); joints 1–3 make that shoulder in two ways
  (``shoulder`` ±1). So 8 per q7. He & Liu (and frankik) count 4, taking one bend of joint 4: on the
  Panda the other, with −0.47 < q4 ≤ −0.07 rad (the straight angle, where |O2 O6| is longest, is
  −0.467 rad, inside joint 4's range), is in range too: on 12 of 40 random poses some q7 has 5 to 8
  solutions. Two branches meet where the two roots (or the two bends) coincide, so a closed curve
  of the set can be arcs of two labels joined at such a fold.
- :func:`continuation`, any other chain with one degree of redundancy: damped least squares from random
  configurations onto the pose, then predictor–corrector steps along the Jacobian's null space with
  Newton corrections back onto the pose, until a curve closes on the torus of joint angles; then kept
  where it is inside the joint ranges. Its curves are found, not proven complete: ``certified`` is False.

Every number is read from the model (:func:`mjredund.chain.read_chain` at the joints' reference angles
``qpos0``), written as Paden–Kahan subproblems on the product of exponentials, so no table of DH
parameters is assumed: the geometry checks say which joint breaks the solver's assumption. The elbow and
shoulder labels (and the arm angle's wrist label) are signs of sines of joints 4, 2 (and 6) measured from
their straight or singular angle (where |SW| is longest, or where two axes of a group line up: where two
branches meet), so a label is constant along a branch; on the iiwa, whose zero is straight and singular,
they are the signs of q4, q2 and q6. Angles [rad], lengths [m]. Joints with a range
get values in it (a range wider than 2π gets the lowest one); joints without one values in [−π, π).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from mjredund import chain as chainmod
from mjredund.errors import ModelError
from mjredund.spatial_task import rotation_vector

TWO_PI = 2.0 * math.pi
GEOMETRY_TOLERANCE = 1e-9  # [m] and [rad (as a cosine)]: how closely axes must meet or be perpendicular
SIGNS = (1, -1)  # the two roots of each step, in the order of the labels


@dataclass(frozen=True)
class SelfMotion:
    """Sampled self-motion set at one pose: ``q (N, n)`` [rad] inside the joint ranges, ``branch (N,)`` an
    index into ``labels`` (the closed forms' (elbow, shoulder, wrist) signs, the continuation's curve
    ``(k,)``), ``parameter (N,)`` (ψ or q7 [rad], or the continuation's arc length [rad]); samples ordered
    by branch, then parameter. ``certified``: every branch is there by construction (the closed forms)."""

    q: np.ndarray
    branch: np.ndarray
    parameter: np.ndarray
    labels: tuple[tuple[int, ...], ...]
    certified: bool
    method: str  # "arm angle", "q7" or "continuation"

    def on_branch(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        """The configurations and parameter values of branch ``b``."""
        keep = self.branch == b
        return self.q[keep], self.parameter[keep]


# --- rotations and Paden–Kahan subproblems, vectorised over leading axes ----------------------------------

def rotation(axis: np.ndarray, angle) -> np.ndarray:
    """Rodrigues: rotations ``(..., 3, 3)`` by ``angle (...)`` about unit ``axis (3,)`` or ``(..., 3)``."""
    angle = np.asarray(angle, dtype=float)
    axis = np.broadcast_to(axis, angle.shape + (3,))
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(angle)
    k = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], -2)
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _dot(a, b):
    return np.sum(a * b, axis=-1)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _perp(v, axis):
    """The part of ``v`` perpendicular to unit ``axis``."""
    return v - _dot(v, axis)[..., None] * axis


def turn_angle(axis, p, q):
    """Subproblem 1: the angle of the turn about ``axis`` that takes direction ``p`` to ``q`` (their parts
    perpendicular to the axis)."""
    pp, qp = _perp(p, axis), _perp(q, axis)
    return np.arctan2(_dot(axis, np.cross(pp, qp)), _dot(pp, qp))


def two_turns(w1, w2, p, q):
    """Subproblem 2: angles (a, b), each ``(..., 2)``, with Rot(w1, a) Rot(w2, b) p = q for unit axes w1 ∦ w2
    through one point; ``[..., 0]`` the root whose intermediate c = Rot(w2, b) p has a negative part along
    w1 × w2. |p| = |q| is assumed; a negative discriminant from rounding is taken as zero."""
    k = float(w1 @ w2)
    a2, a1 = _dot(w2, p), _dot(w1, q)
    alpha = (k * a2 - a1) / (k * k - 1.0)
    beta = (k * a1 - a2) / (k * k - 1.0)
    n = np.cross(w1, w2)
    g2 = (_dot(p, p) - alpha ** 2 - beta ** 2 - 2.0 * alpha * beta * k) / float(n @ n)
    g = np.sqrt(np.maximum(g2, 0.0))
    a, b = [], []
    for sign in SIGNS:
        c = alpha[..., None] * w1 + beta[..., None] * w2 - sign * g[..., None] * n
        b.append(turn_angle(w2, p, c))
        a.append(turn_angle(w1, c, q))
    return np.stack(a, -1), np.stack(b, -1)


def spherical_angles(axes: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The two ways ``(..., 2, 3)`` three perpendicular-in-turn axes through one point make rotation ``r
    (..., 3, 3)``: Rot(w1, a) Rot(w2, b) Rot(w3, c) = r. Root ``[..., 0, :]`` has sin(b − b_s) > 0, b_s the
    angle where w3 turns onto w1 (the singularity that joins the two)."""
    w1, w2, w3 = axes
    a, b = two_turns(w1, w2, np.broadcast_to(w3, r.shape[:-1]), r @ w3)
    rest = np.swapaxes(group_rotation(axes[:2], np.stack([a, b], -1)), -1, -2) @ r[..., None, :, :]
    c = turn_angle(w3, w2, rest @ w2)
    return np.stack([a, b, c], -1)


def group_rotation(axes: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rot(w1, a1) Rot(w2, a2) … for axes ``(k, 3)`` and angles ``(..., k)``."""
    out = rotation(axes[0], angles[..., 0])
    for i in range(1, len(axes)):
        out = out @ rotation(axes[i], angles[..., i])
    return out


def _frame(x, hint):
    """The rotation whose columns are unit ``x``, the unit part of ``hint`` perpendicular to it, and their
    cross product."""
    x, hint = np.broadcast_arrays(x, hint)
    y = _unit(_perp(hint, x))
    return np.stack([x, y, np.cross(x, y)], -1)


def _meeting_point(anchors: np.ndarray, axes: np.ndarray) -> tuple[np.ndarray, float]:
    """The point nearest the lines (anchor, axis) in least squares, and its largest distance to one."""
    proj = np.eye(3) - axes[:, :, None] * axes[:, None, :]
    point = np.linalg.lstsq(proj.sum(0), np.einsum("kij,kj->i", proj, anchors), rcond=None)[0]
    return point, float(np.max(np.linalg.norm(_perp(point - anchors, axes), axis=-1)))


def _bend(axis, anchor, moving, fixed, distance):
    """Subproblem 3: the angles ``(..., 2)`` (bend ±1) of the turn about the line (anchor, axis) that puts
    point ``moving`` at ``distance (...)`` from ``fixed``, and their straight angle (the farthest). The
    bend's magnitude is its angle from straight; NaN where the distance cannot be made."""
    u, v = _perp(moving - anchor, axis), _perp(fixed - anchor, axis)
    offset = float(axis @ (moving - fixed))
    lu, lv = float(np.linalg.norm(u)), float(np.linalg.norm(v))
    straight = math.atan2(float(axis @ np.cross(u, v)), float(u @ v)) + math.pi
    cos = (lu * lu + lv * lv - (np.asarray(distance) ** 2 - offset * offset)) / (2.0 * lu * lv)
    bend = math.pi - np.arccos(np.where(np.abs(cos) <= 1.0, cos, np.nan))
    return straight + np.stack([bend, -bend], -1), straight


# --- the model --------------------------------------------------------------------------------------------

def joint_ranges(model: mujoco.MjModel, chain: chainmod.Chain) -> np.ndarray:
    """The chain's joint ranges ``(n, 2)`` [rad], ±inf for a joint without one."""
    out = np.array(model.jnt_range[chain.joint_ids], dtype=float)
    out[~np.asarray(model.jnt_limited[chain.joint_ids], dtype=bool)] = (-np.inf, np.inf)
    return out


def into_range(q: np.ndarray, ranges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each angle's value 2π-equivalent in its joint's range (the lowest), and whether all of a
    configuration's are; joints without a range in [−π, π). NaN entries are not in range."""
    lo = np.where(np.isfinite(ranges[:, 0]), ranges[:, 0], -math.pi)
    out = lo + np.mod(q - lo, TWO_PI)
    ok = np.all(out <= ranges[:, 1], axis=-1) & np.all(np.isfinite(out), axis=-1)
    return out, ok


@dataclass(frozen=True, eq=False)
class _Kinematics:
    """A chain at its reference angles: joint anchors and axes in the world, tool frame M, ranges."""

    chain: chainmod.Chain
    ranges: np.ndarray
    anchors: np.ndarray
    axes: np.ndarray
    tool_pos: np.ndarray
    tool_rot: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel, site: str) -> _Kinematics:
        c = chainmod.read_chain(model, site)
        anchors, axes, pos, rot = chainmod.frames(c, c.qpos0)
        return cls(c, joint_ranges(model, c), anchors, axes, pos, rot)

    def tool_point(self, point0, pos, rot):
        """Where points ``(..., 3)`` fixed to the tool (there at the reference angles) are at tool pose (pos,
        rot), or at poses ``(P, 3)``, ``(P, 3, 3)`` (a point or ``P`` points)."""
        local = (point0 - self.tool_pos) @ self.tool_rot
        if np.ndim(rot) == 2:
            return pos + local @ rot.T
        return pos + np.einsum("...j,...kj->...k", local, rot)


def _check_seven(model, k: _Kinematics, solver: str) -> None:
    if k.chain.n != 7:
        raise ModelError(f"the {solver} solver needs a chain of 7 joints; site "
                         f"'{mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_SITE, k.chain.tool_site_id)}' is "
                         f"carried by {k.chain.n}")


def _common_point(model, k: _Kinematics, joints: tuple[int, ...], role: str) -> np.ndarray:
    point, miss = _meeting_point(k.anchors[list(joints)], k.axes[list(joints)])
    if miss > GEOMETRY_TOLERANCE:
        raise ModelError(f"the axes of {_joint_names(model, k, joints)} do not meet in one point ({role}): "
                         f"{miss:.3g} m apart")
    return point


def _perpendicular(model, k: _Kinematics, i: int, j: int) -> None:
    cos = abs(float(k.axes[i] @ k.axes[j]))
    if cos > GEOMETRY_TOLERANCE:
        raise ModelError(f"the axes of {_joint_names(model, k, (i, j))} are not perpendicular "
                         f"(cosine {cos:.3g})")


def _joint_names(model, k: _Kinematics, joints) -> str:
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, int(k.chain.joint_ids[j])) or f"#{j}"
             for j in joints]
    return ("joints " if len(names) > 1 else "joint ") + ", ".join(f"'{n}'" for n in names)


def _assemble(k: _Kinematics, delta: dict, parameter: np.ndarray, method: str) -> SelfMotion:
    """The result from each label's joint offsets ``(P, 7)`` from qpos0 at the P parameter values: every
    configuration in range, grouped by label."""
    labels, qs, branches, params = [], [], [], []
    for b, (label, d) in enumerate(sorted(delta.items(), reverse=True)):
        q, ok = into_range(k.chain.qpos0 + d, k.ranges)
        labels.append(label)
        qs.append(q[ok])
        params.append(parameter[ok])
        branches.append(np.full(int(ok.sum()), b))
    return SelfMotion(np.concatenate(qs), np.concatenate(branches), np.concatenate(params), tuple(labels),
                      True, method)


class _ClosedForm:
    """What both closed forms share: the sampled set and where a configuration lies on it."""

    kin: _Kinematics
    method: str

    def solve(self, pos, rot, parameter) -> dict[tuple[int, int, int], np.ndarray]:
        raise NotImplementedError

    def parameter_of(self, q: np.ndarray) -> float:
        raise NotImplementedError

    def grid(self, samples: int) -> np.ndarray:
        raise NotImplementedError

    def at(self, pos: np.ndarray, rot: np.ndarray, parameter) -> SelfMotion:
        """The configurations inside the joint ranges at tool pose (pos [m], rot) and the given parameter
        values ``(P,)`` (ψ or q7 [rad]), each with its branch: up to 8 a value."""
        parameter = np.atleast_1d(np.asarray(parameter, dtype=float))
        return _assemble(self.kin, self.solve(pos, rot, parameter), parameter, self.method)

    def self_motion(self, pos: np.ndarray, rot: np.ndarray, samples: int = 360) -> SelfMotion:
        """Every branch at ``samples`` parameter values (:meth:`grid`), inside the joint ranges."""
        return self.at(pos, rot, self.grid(samples))

    def locate(self, qs: np.ndarray, pos: np.ndarray, rot: np.ndarray) -> tuple[list, np.ndarray, np.ndarray]:
        """Where configurations ``qs (N, n)`` [rad] at tool pose (pos, rot) lie: each one's nearest branch
        label, its parameter, and how far [rad, the largest joint's 2π-wrapped difference] that branch's
        configuration at that parameter is from it."""
        qs = np.atleast_2d(np.asarray(qs, dtype=float))
        parameter = np.array([self.parameter_of(q) for q in qs])
        labels, gaps = [], []
        for label, d in self.solve(pos, rot, parameter).items():
            labels.append(label)
            gaps.append(np.max(np.abs(np.mod(self.kin.chain.qpos0 + d - qs + math.pi, TWO_PI) - math.pi), axis=1))
        gaps = np.where(np.isnan(gaps), np.inf, gaps)
        best = np.argmin(gaps, axis=0)
        return [labels[b] for b in best], parameter, gaps[best, np.arange(len(qs))]


# --- SRS arms: the arm angle ------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class SRSGeometry:
    """What the arm-angle solver reads from the model, at the reference angles: shoulder S, elbow point E
    (on joint 4's axis, nearest S), wrist W [m]; d_bs = |S| from the world origin, d_se = |SE|, d_ew = |EW|,
    d_wf = |W tool|; the axes (7, 3) in the world."""

    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    d_bs: float
    d_se: float
    d_ew: float
    d_wf: float
    axes: np.ndarray


class ArmAngleSolver(_ClosedForm):
    """Shimizu et al.'s arm-angle inverse kinematics of an SRS arm; ModelError naming the joints of a chain
    that is not one (seven joints, 1–3 meeting at S, 5–7 at W, each perpendicular to the next in its group,
    joint 4's axis perpendicular to SE and EW at one point E off both)."""

    method = "arm angle"

    def __init__(self, model: mujoco.MjModel, site: str = "flange"):
        k = _Kinematics.of(model, site)
        _check_seven(model, k, "arm-angle")
        s = _common_point(model, k, (0, 1, 2), "the shoulder")
        w = _common_point(model, k, (4, 5, 6), "the wrist")
        for i, j in ((0, 1), (1, 2), (4, 5), (5, 6)):
            _perpendicular(model, k, i, j)
        a4, w4 = k.anchors[3], k.axes[3]
        e = a4 + float(w4 @ (s - a4)) * w4
        e_w = a4 + float(w4 @ (w - a4)) * w4
        if np.linalg.norm(e - e_w) > GEOMETRY_TOLERANCE:
            raise ModelError(f"the axis of {_joint_names(model, k, (3,))} is not perpendicular to the upper arm "
                             f"and the forearm at one elbow point ({np.linalg.norm(e - e_w):.3g} m apart)")
        if min(np.linalg.norm(e - s), np.linalg.norm(w - e)) < GEOMETRY_TOLERANCE:
            raise ModelError(f"the axis of {_joint_names(model, k, (3,))} passes through the shoulder or the wrist")
        self.kin = k
        self.geometry = SRSGeometry(s, e, w, float(np.linalg.norm(s)), float(np.linalg.norm(e - s)),
                                    float(np.linalg.norm(w - e)), float(np.linalg.norm(k.tool_pos - w)), k.axes)

    def _reference(self, b_unit):
        """The reference direction of ψ = 0: the base axis's part perpendicular to SW (the world x's where
        SW lies along the base axis, where the reference plane is not defined)."""
        base = self.kin.axes[0]
        ok = np.linalg.norm(_perp(base, b_unit), axis=-1) > 1e-12
        return _unit(_perp(np.where(ok[..., None], base, np.array([1.0, 0.0, 0.0])), b_unit))

    def solve(self, pos: np.ndarray, rot: np.ndarray, psi) -> dict[tuple[int, int, int], np.ndarray]:
        """Joint offsets from qpos0 ``(P, 7)`` for each label (elbow, shoulder, wrist) at arm angles ``psi (P,)``
        and tool pose (pos [m], rot), or at poses ``(P, 3)``, ``(P, 3, 3)``, one a value; NaN rows where the
        wrist is out of reach."""
        k, g = self.kin, self.geometry
        psi = np.atleast_1d(np.asarray(psi, dtype=float))
        w_target = k.tool_point(g.wrist, pos, rot)
        b = w_target - g.shoulder
        b_unit = _unit(b)
        ref = self._reference(b_unit)
        elbow_y = np.cos(psi)[:, None] * ref + np.sin(psi)[:, None] * np.cross(b_unit, ref)
        bends, _ = _bend(k.axes[3], g.elbow, g.wrist, g.shoulder, np.linalg.norm(b, axis=-1))
        out = {}
        for e_index, elbow in enumerate(SIGNS):
            d4 = bends[..., e_index]
            turn4 = rotation(k.axes[3], d4)
            a = turn4 @ (g.wrist - g.elbow) + g.elbow - g.shoulder
            # The shoulder turns the frame (SW, elbow offset) at the reference angles onto the target's.
            rs = _frame(b_unit, elbow_y) @ np.swapaxes(_frame(_unit(a), g.elbow - g.shoulder), -1, -2)
            shoulder = spherical_angles(k.axes[0:3], rs)  # (P, 2, 3)
            for s_index, s_sign in enumerate(SIGNS):
                d123 = shoulder[:, s_index]
                r123 = group_rotation(k.axes[0:3], d123)
                rw = np.swapaxes(r123 @ turn4, -1, -2) @ rot @ k.tool_rot.T
                wrist = spherical_angles(k.axes[4:7], rw)
                for w_index, w_sign in enumerate(SIGNS):
                    d = np.concatenate([d123, np.broadcast_to(d4, psi.shape)[:, None], wrist[:, w_index]], axis=1)
                    out[(elbow, s_sign, w_sign)] = d
        return out

    def parameter_of(self, q: np.ndarray) -> float:
        """The arm angle ψ [rad] of configuration ``q``: its elbow point's angle about SW."""
        anchors, axes, pos, rot = chainmod.frames(self.kin.chain, q)
        s = self.geometry.shoulder
        elbow = anchors[3] + float(axes[3] @ (s - anchors[3])) * axes[3]
        b_unit = _unit(self.kin.tool_point(self.geometry.wrist, pos, rot) - s)
        ref = self._reference(b_unit)
        y = _perp(elbow - s, b_unit)
        return math.atan2(float(y @ np.cross(b_unit, ref)), float(y @ ref))

    def grid(self, samples: int) -> np.ndarray:
        """``samples`` arm angles evenly over [−π, π)."""
        return -math.pi + TWO_PI * np.arange(samples) / samples


# --- Panda-like arms: q7 as the parameter -----------------------------------------------------------------

class Q7Solver(_ClosedForm):
    """He & Liu's inverse kinematics for a given q7, on any seven-joint chain whose joints 1–3 meet in one
    point O2 and joints 5 and 6 in another, O6 (the Panda); ModelError naming the joints otherwise."""

    method = "q7"

    def __init__(self, model: mujoco.MjModel, site: str = "flange"):
        k = _Kinematics.of(model, site)
        _check_seven(model, k, "q7")
        self.kin = k
        self.shoulder = _common_point(model, k, (0, 1, 2), "the shoulder")
        self.o6 = _common_point(model, k, (4, 5), "the wrist's first two")
        for i, j in ((0, 1), (1, 2)):
            _perpendicular(model, k, i, j)
        for point, what in ((self.shoulder, "shoulder"), (self.o6, "wrist")):
            if np.linalg.norm(_perp(point - k.anchors[3], k.axes[3])) < GEOMETRY_TOLERANCE:
                raise ModelError(f"the axis of {_joint_names(model, k, (3,))} passes through the {what}")
        if np.linalg.norm(np.cross(k.axes[4], k.axes[5])) < GEOMETRY_TOLERANCE:
            raise ModelError(f"the axes of {_joint_names(model, k, (4, 5))} are parallel")

    def solve(self, pos: np.ndarray, rot: np.ndarray, q7) -> dict[tuple[int, int, int], np.ndarray]:
        """Joint offsets from qpos0 ``(P, 7)`` for each label (elbow, shoulder, wrist) at joint 7's angles
        ``q7 (P,)`` and tool pose (pos [m], rot), or at poses ``(P, 3)``, ``(P, 3, 3)``, one a value; NaN rows
        where there is no solution."""
        k = self.kin
        w = k.axes
        q7 = np.atleast_1d(np.asarray(q7, dtype=float))
        d7 = q7 - k.chain.qpos0[6]
        # With joint 7 known, joints 1–6 must make G = g_d M⁻¹ exp(ξ7 d7)⁻¹; O6 is where G puts it.
        back7 = np.swapaxes(rotation(w[6], d7), -1, -2)
        r_g = rot @ k.tool_rot.T @ back7  # (P, 3, 3)
        o6_at_7 = (back7 @ (self.o6 - k.anchors[6])) + k.anchors[6]
        b = k.tool_point(o6_at_7, pos, rot) - self.shoulder
        b_unit = _unit(b)
        bends, _ = _bend(w[3], k.anchors[3], self.o6, self.shoulder, np.linalg.norm(b, axis=-1))
        n6 = (r_g @ w[5])  # joint 6's axis where it must end, (P, 3)
        out = {}
        for e_index, elbow in enumerate(SIGNS):
            d4 = bends[:, e_index]
            turn4 = rotation(w[3], d4)
            a = turn4 @ (self.o6 - k.anchors[3]) + k.anchors[3] - self.shoulder
            r0 = _frame(b_unit, w[0]) @ np.swapaxes(_frame(_unit(a), w[0]), -1, -2)
            # The shoulder is Rot(SO6, φ) r0; joints 5 and 6 can make the rest only if the turned joint-5
            # axis keeps its angle to joint 6's: A cos φ + B sin φ = C (He & Liu's two cases of q6).
            m = (r0 @ turn4 @ w[4])
            m_par = _dot(m, b_unit)[..., None] * b_unit
            big_a = _dot(m - m_par, n6)
            big_b = _dot(np.cross(b_unit, m), n6)
            big_c = float(w[4] @ w[5]) - _dot(m_par, n6)
            radius = np.hypot(big_a, big_b)
            ratio = big_c / radius
            half = np.arccos(np.where(np.abs(ratio) <= 1.0, ratio, np.nan))
            for f_sign in SIGNS:
                phi = np.arctan2(big_b, big_a) + f_sign * half
                rs = rotation(b_unit, phi) @ r0
                shoulder = spherical_angles(w[0:3], rs)  # (P, 2, 3)
                for s_index, s_sign in enumerate(SIGNS):
                    d123 = shoulder[:, s_index]
                    r123 = group_rotation(w[0:3], d123)
                    x = np.swapaxes(r123 @ turn4, -1, -2) @ r_g  # what joints 5 and 6 make
                    d5 = turn_angle(w[4], w[5], x @ w[5])
                    v = _unit(np.cross(w[5], w[4]))
                    d6 = turn_angle(w[5], v, np.swapaxes(rotation(w[4], d5), -1, -2) @ x @ v)
                    out[(elbow, s_sign, f_sign)] = np.stack([*d123.T, d4, d5, d6, d7], axis=1)
        return out

    def parameter_of(self, q: np.ndarray) -> float:
        return float(q[6])

    def grid(self, samples: int) -> np.ndarray:
        """``samples`` values of q7 at the middles of equal cells of joint 7's range (or of [−π, π))."""
        lo, hi = self.kin.ranges[6]
        if not (np.isfinite(lo) and np.isfinite(hi) and hi - lo < TWO_PI):
            lo, hi = -math.pi, math.pi
        return lo + (hi - lo) * (np.arange(samples) + 0.5) / samples


# --- any chain with one degree of redundancy: numerical continuation --------------------------------------

@dataclass(frozen=True)
class ContinuationParams:
    """How :func:`continuation` searches: ``seeds`` random restarts, steps of ``step`` [rad] along a curve
    (halved down to ``step / 2**halvings`` where the corrector fails or the tangent turns by more than
    ``max_turn`` [rad]), at most ``max_points`` samples a curve; a pose is met at ``tolerance``."""

    seeds: int = 150
    step: float = 0.08
    halvings: int = 6
    max_turn: float = 0.3
    max_points: int = 4000
    tolerance: float = 1e-12
    newton_iterations: int = 8
    dls_iterations: int = 60
    damping: float = 0.05


class _Pose:
    """The pose error (position [m], rotation vector [rad], world frame) and the 6 × n Jacobian at q, by the
    product of exponentials from the chain's frames at its reference angles: the same kinematics as
    chain.frames (the tests hold the result to chain.tool_frame), several times faster, as a trace takes
    thousands of them."""

    def __init__(self, kin: _Kinematics, pos: np.ndarray, rot: np.ndarray):
        self.kin, self.pos, self.rot = kin, pos, rot
        w = kin.axes
        zero = np.zeros(len(w))
        self._k = np.stack([np.stack([zero, -w[:, 2], w[:, 1]], -1), np.stack([w[:, 2], zero, -w[:, 0]], -1),
                            np.stack([-w[:, 1], w[:, 0], zero], -1)], -2)  # Rodrigues' cross-product matrices
        self._k2 = self._k @ self._k

    def error(self, q):
        k = self.kin
        d = q - k.chain.qpos0
        turns = np.eye(3) + np.sin(d)[:, None, None] * self._k + (1.0 - np.cos(d))[:, None, None] * self._k2
        r, t = np.eye(3), np.zeros(3)
        anchors, axes = np.empty_like(k.anchors), np.empty_like(k.axes)
        for i in range(len(turns)):
            anchors[i] = r @ k.anchors[i] + t
            axes[i] = r @ k.axes[i]
            t = t + r @ (k.anchors[i] - turns[i] @ k.anchors[i])
            r = r @ turns[i]
        tip, tool = r @ k.tool_pos + t, r @ k.tool_rot
        e = np.concatenate([self.pos - tip, _rotation_vector(self.rot @ tool.T)])
        lever = tip - anchors
        linear = axes[:, [1, 2, 0]] * lever[:, [2, 0, 1]] - axes[:, [2, 0, 1]] * lever[:, [1, 2, 0]]
        return e, np.vstack([linear.T, axes.T])


def _rotation_vector(r):
    """Axis times angle of one rotation; spatial_task's general form only near a half turn."""
    v = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    sine = math.sqrt(float(v @ v))
    angle = math.atan2(sine, 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0))
    if angle > 3.0:
        return rotation_vector(r)
    return v * (angle / sine) if sine > 0.0 else v


def _newton(pose: _Pose, q, params: ContinuationParams, limit: float):
    """Minimum-norm Newton steps onto the pose from ``q`` (they stay off the null space, so the corrector
    returns across the curve); None unless it converges with every step under ``limit``."""
    for _ in range(params.newton_iterations):
        e, jac = pose.error(q)
        if np.max(np.abs(e)) < params.tolerance:
            return q, jac
        dq = np.linalg.lstsq(jac, e, rcond=None)[0]
        if np.linalg.norm(dq) > limit:
            return None
        q = q + dq
    return None


def _seed(pose: _Pose, ranges, rng, params: ContinuationParams):
    """A configuration on the pose from a random start inside the ranges, or None: damped least squares
    without the ranges (kept in them, it stalls at their bounds half the time), then Newton."""
    lo, hi = _finite_ranges(ranges)
    q = rng.uniform(lo, hi)
    for _ in range(params.dls_iterations):
        e, jac = pose.error(q)
        if np.linalg.norm(e) < 1e-6:
            found = _newton(pose, q, params, 1e-3)
            return None if found is None else found[0]
        dq = jac.T @ np.linalg.solve(jac @ jac.T + params.damping ** 2 * np.eye(6), e)
        q = q + dq / max(1.0, np.linalg.norm(dq) / 0.5)  # at most 0.5 rad a step: the linearisation's reach
    return None


def _finite_ranges(ranges):
    return np.where(np.isfinite(ranges[:, 0]), ranges[:, 0], -math.pi), np.where(
        np.isfinite(ranges[:, 1]), ranges[:, 1], math.pi)


def _tangent(jac, previous):
    """The unit null vector of the 6 × 7 Jacobian, on the side of ``previous``."""
    t = np.linalg.svd(jac)[2][-1]
    return -t if t @ previous < 0.0 else t


def _wrapped_distance(a, b):
    d = np.mod(a - b + math.pi, TWO_PI) - math.pi
    return np.linalg.norm(d, axis=-1)


def _trace(pose: _Pose, q0, t0, params: ContinuationParams) -> tuple[list, bool]:
    """Samples from ``q0`` along direction ``t0`` until the curve closes on the torus of joint angles
    (True), or stalls or reaches max_points (False). The joint ranges do not stop it: a curve that leaves
    them may come back, and tracing it whole needs one seed for it, not one for each piece in the ranges."""
    points, q, t = [q0], q0, t0
    while len(points) < params.max_points:
        h = params.step
        for _ in range(params.halvings + 1):
            found = _newton(pose, q + h * t, params, 0.5 * h)
            if found is not None:
                t_new = _tangent(found[1], t)
                if math.acos(min(1.0, float(t_new @ t))) <= params.max_turn:
                    break
            h *= 0.5
        else:
            return points, False
        q, t = found[0], t_new
        if len(points) > 2 and _wrapped_distance(q, q0) < h:
            return points, True
        points.append(q)
    return points, False


def continuation(model: mujoco.MjModel, pos: np.ndarray, rot: np.ndarray, site: str = "flange",
                 params: ContinuationParams | None = None, rng: np.random.Generator | None = None
                 ) -> SelfMotion:
    """The self-motion curves at tool pose (pos [m], rot) that random restarts find, each traced whole
    along the null space and then kept where it is inside the joint ranges; each curve a branch, labelled
    ``(k,)``, its parameter the arc length [rad] from where it was found. Not certified: a curve no seed
    reaches is missing."""
    params = params or ContinuationParams()
    rng = rng if rng is not None else np.random.default_rng(0)
    kin = _Kinematics.of(model, site)
    if kin.chain.n != 7:
        raise ModelError(f"continuation traces one degree of redundancy: 7 joints for the 6 pose rows, "
                         f"not {kin.chain.n}")
    pose = _Pose(kin, np.asarray(pos, dtype=float), np.asarray(rot, dtype=float))
    curves: list[np.ndarray] = []
    for _ in range(params.seeds):
        q0 = _seed(pose, kin.ranges, rng, params)
        if q0 is None or any(np.min(_wrapped_distance(curve, q0)) < params.step for curve in curves):
            continue
        t0 = _tangent(pose.error(q0)[1], np.ones(kin.chain.n))
        ahead, closed = _trace(pose, q0, t0, params)
        if not closed:
            behind, _ = _trace(pose, q0, -t0, params)
            ahead = behind[:0:-1] + ahead
        curves.append(np.array(ahead))
    qs, branch, arc = [np.empty((0, kin.chain.n))], [np.empty(0, int)], [np.empty(0)]
    for curve in curves:
        length = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(curve, axis=0), axis=1))])
        q, ok = into_range(curve, kin.ranges)
        if ok.any():  # a curve wholly outside the ranges is no branch
            qs.append(q[ok])
            branch.append(np.full(int(ok.sum()), len(qs) - 2))
            arc.append(length[ok])
    return SelfMotion(np.concatenate(qs), np.concatenate(branch), np.concatenate(arc),
                      tuple((k,) for k in range(len(qs) - 1)), False, "continuation")


# --- the method for an arm --------------------------------------------------------------------------------

def solver_for(model: mujoco.MjModel, site: str = "flange") -> ArmAngleSolver | Q7Solver | None:
    """The closed form that applies to the chain to ``site``: the arm angle for an SRS arm, q7 for a
    Panda-like one, None for any other (the continuation's)."""
    for kind in (ArmAngleSolver, Q7Solver):
        try:
            return kind(model, site)
        except ModelError:
            continue
    return None


def self_motion(model: mujoco.MjModel, pos: np.ndarray, rot: np.ndarray, site: str = "flange",
                samples: int = 360, params: ContinuationParams | None = None,
                rng: np.random.Generator | None = None) -> SelfMotion:
    """The whole self-motion set at tool pose (pos [m], rot): by the arm's closed form where it has one
    (``samples`` parameter values), else by continuation (uncertified)."""
    solver = solver_for(model, site)
    if solver is None:
        return continuation(model, pos, rot, site, params, rng)
    return solver.self_motion(np.asarray(pos, dtype=float), np.asarray(rot, dtype=float), samples)
