"""Obstacles: point and capsule distances of every shape against MuJoCo's ``mj_geomDistance``, against
an independent characterisation of a signed distance, against brute-force minima and finite differences;
the conventions where a direction is undefined; geoms read at their world pose, other types refused."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from mjredund import obstacles as ob
from mjredund.errors import ModelError

KINDS = ob.KINDS
_MJ_TYPE = {"sphere": "sphere", "capsule": "capsule", "cylinder": "cylinder", "box": "box", "halfspace": "plane"}
_POINT_RADIUS = 1e-4  # the sphere geom that stands for a point in mj_geomDistance
_DISTMAX = 10.0  # mj_geomDistance returns distmax for pairs farther apart; farther than any placement here
# MuJoCo's convex collider (used for the cylinder) stops at ccd_tolerance, 1e-6 by default; tightened
# here so that its witness points (fromto) are good to ~1e-7 m rather than ~5e-7. Its distances are within
# ~5e-11 m of the closed forms either way, and its dedicated colliders (the other shapes) exact to rounding.
_PAIR_XML = """
<mujoco>
  <option ccd_tolerance="1e-12" ccd_iterations="1000"/>
  <worldbody>
    <geom name="obstacle" type="{type}" size="{size}" pos="{pos}" quat="{quat}"/>
    <body name="probe" mocap="true">
      <geom name="link" type="capsule" fromto="0 0 {lo} 0 0 {hi}" size="{radius}"/>
      <geom name="point" type="sphere" size="{point}"/>
    </body>
  </worldbody>
</mujoco>
"""
_MJ_TOL = 1e-9  # [m] what MuJoCo and the closed forms are required to agree to (measured: ≤ 5e-11)


def _fmt(v) -> str:
    return " ".join(repr(float(x)) for x in v)


def _unit_quat(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def _sizes(kind: str, rng) -> np.ndarray:
    if kind == "box":
        return rng.uniform(0.02, 0.15, 3)
    if kind == "halfspace":
        return np.array([0.2, 0.2, 0.01])  # rendered extent only: the half-space is infinite
    return np.array([rng.uniform(0.02, 0.12), rng.uniform(0.02, 0.15), 0.0])


class Pair:
    """A model with one obstacle geom at a random world pose and a mocap probe: a capsule about its local
    z axis and a tiny sphere at its centre, moved by ``place``."""

    def __init__(self, kind: str, rng):
        self.kind = kind
        size = _sizes(kind, rng)
        self.half, self.radius = rng.uniform(0.0, 0.15), rng.uniform(0.005, 0.03)
        xml = _PAIR_XML.format(type=_MJ_TYPE[kind], size=_fmt(size[:1] if kind == "sphere" else size),
                               pos=_fmt(rng.uniform(-0.3, 0.3, 3)), quat=_fmt(_unit_quat(rng)),
                               lo=-self.half, hi=self.half, radius=self.radius, point=_POINT_RADIUS)
        self.model = mujoco.MjModel.from_xml_string(xml)
        self.data = mujoco.MjData(self.model)
        self.obstacle, = ob.read_obstacles(self.model, self.data, "obstacle")
        s = self.obstacle.size
        # The box about the obstacle (its extents, 1.6 times) that placements are drawn from: about a
        # third of them inside, most of the rest near.
        self.extent = 1.6 * {"sphere": s[[0, 0, 0]], "capsule": s[[0, 0, 1]] + [0, 0, s[0]],
                             "cylinder": s[[0, 0, 1]], "box": s, "halfspace": np.array([0.3, 0.3, 0.1])}[kind]

    def place(self, centre: np.ndarray, quat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Move the probe; the link's segment ends (3,), (3,) [m]."""
        self.data.mocap_pos[0], self.data.mocap_quat[0] = centre, quat
        mujoco.mj_forward(self.model, self.data)
        axis = self.data.xmat[1].reshape(3, 3)[:, 2]
        return centre - self.half * axis, centre + self.half * axis

    def mujoco_distance(self, geom: str) -> tuple[float, np.ndarray]:
        """mj_geomDistance from the obstacle to the probe's ``geom`` [m] and its fromto (6,)."""
        fromto = np.zeros(6)
        gid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, geom)
        return mujoco.mj_geomDistance(self.model, self.data, self.obstacle.geom_id, gid, _DISTMAX, fromto), fromto

    def random_centre(self, rng, k: int | None = None) -> np.ndarray:
        """Points (3,), or (k, 3), drawn uniformly about the obstacle."""
        x = rng.uniform(-1.0, 1.0, (1 if k is None else k, 3)) * self.extent
        p = self.obstacle.pos + x @ self.obstacle.rot.T
        return p[0] if k is None else p


def _pairs(kind: str, models: int = 4, seed: int = 0):
    rng = np.random.default_rng([seed, KINDS.index(kind)])
    return rng, [Pair(kind, rng) for _ in range(models)]


def _inside(kind: str, size: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Membership of local points x (k, 3) in the obstacle: the test's own predicate, no distances."""
    if kind == "sphere":
        return np.einsum("ij,ij->i", x, x) <= size[0] ** 2
    if kind == "capsule":
        z = np.clip(x[:, 2], -size[1], size[1])
        return x[:, 0] ** 2 + x[:, 1] ** 2 + (x[:, 2] - z) ** 2 <= size[0] ** 2
    if kind == "cylinder":
        return (x[:, 0] ** 2 + x[:, 1] ** 2 <= size[0] ** 2) & (np.abs(x[:, 2]) <= size[1])
    if kind == "box":
        return np.all(np.abs(x) <= size, axis=1)
    return x[:, 2] <= 0.0


def _local(obstacle: ob.Obstacle, p: np.ndarray) -> np.ndarray:
    return (np.atleast_2d(p) - obstacle.pos) @ obstacle.rot


def _kink_clearance(obstacle: ob.Obstacle, p: np.ndarray) -> np.ndarray:
    """How far (roughly) each point (k, 3) is from where the distance's Hessian jumps, so that finite
    differences do not straddle one."""
    x, s = _local(obstacle, p), obstacle.size
    rho, z = np.hypot(x[:, 0], x[:, 1]), np.abs(x[:, 2])
    if obstacle.kind == "sphere":
        return np.linalg.norm(x, axis=1)
    if obstacle.kind == "capsule":
        return np.minimum(rho, np.abs(z - s[1]))
    if obstacle.kind == "cylinder":
        a, b = rho - s[0], z - s[1]
        return np.min([rho, np.abs(a), np.abs(b), np.abs(a - b)], axis=0)
    if obstacle.kind == "box":
        q = np.abs(x) - s
        top = np.sort(q, axis=1)
        return np.min([np.min(np.abs(q), axis=1), np.min(np.abs(x), axis=1), top[:, 2] - top[:, 1]], axis=0)
    return np.full(len(x), np.inf)


# --- reading geoms ------------------------------------------------------------------------------------

_READ_XML = """
<mujoco>
  <worldbody>
    <geom name="table" type="plane" size="1 1 0.01" pos="0 0 -0.1" euler="0.1 0 0"/>
    <body name="arm" pos="0.1 0.2 0.3" euler="0.2 -0.4 0.7">
      <joint name="hinge" axis="0.3 1 0.2"/>
      <geom name="ball" type="sphere" size="0.05" pos="0.1 0 0"/>
      <geom name="pill" type="capsule" size="0.02 0.1" pos="0 0.1 0" euler="0.5 0.2 0"/>
      <geom name="can" type="cylinder" size="0.03 0.08" pos="0 0 0.1" euler="-0.3 0 0.9"/>
      <geom name="crate" type="box" size="0.04 0.05 0.06" pos="0.1 0.1 0" euler="0.1 0.2 0.3"/>
      <geom name="egg" type="ellipsoid" size="0.03 0.04 0.05"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_read_obstacles_at_the_world_pose_of_qpos():
    model = mujoco.MjModel.from_xml_string(_READ_XML)
    data = mujoco.MjData(model)
    data.qpos[0] = 0.8  # read_obstacles runs the kinematics itself: no mj_forward here
    names = ("table", "ball", "pill", "can", "crate")
    obstacles = ob.read_obstacles(model, data, names)
    by_id = ob.read_obstacles(model, data, [o.geom_id for o in obstacles])
    fresh = mujoco.MjData(model)
    fresh.qpos[0] = 0.8
    mujoco.mj_forward(model, fresh)
    assert [o.kind for o in obstacles] == ["halfspace", "sphere", "capsule", "cylinder", "box"]
    for name, o, o2 in zip(names, obstacles, by_id, strict=True):
        gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
        assert o.geom_id == o2.geom_id == gid
        np.testing.assert_allclose(o.pos, fresh.geom_xpos[gid], atol=1e-15)
        np.testing.assert_allclose(o.rot, fresh.geom_xmat[gid].reshape(3, 3), atol=1e-15)
        np.testing.assert_array_equal(o.size, model.geom_size[gid])
        np.testing.assert_array_equal(o2.pos, o.pos)
    assert ob.read_obstacles(model, data, "ball")[0].kind == "sphere"
    with pytest.raises(ValueError):
        obstacles[0].pos[0] = 1.0  # an obstacle is a value: its arrays are read-only copies


@pytest.mark.parametrize("key, message", [
    ("egg", "geom 'egg' is of type ellipsoid; an obstacle is a sphere, capsule, cylinder, box or plane geom"),
    ("nothing", "model has no geom named 'nothing' for an obstacle"),
    (99, "model has no geom #99 for an obstacle (it has 6)"),
])
def test_read_obstacles_refuses_by_name(key, message):
    model = mujoco.MjModel.from_xml_string(_READ_XML)
    with pytest.raises(ModelError) as err:
        ob.read_obstacles(model, mujoco.MjData(model), ["ball", key])
    assert str(err.value) == message


def test_obstacle_kind_and_shapes_are_checked():
    with pytest.raises(ValueError, match="kind 'ellipsoid'"):
        ob.Obstacle("ellipsoid", np.zeros(3), np.eye(3), np.ones(3))
    with pytest.raises(ValueError, match=r"rot has shape \(3,\)"):
        ob.Obstacle("box", np.zeros(3), np.ones(3), np.ones(3))


# --- point distances ----------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_point_distance_matches_mujoco_inside_and_out(kind):
    rng, pairs = _pairs(kind)
    ours, theirs = [], []
    for pair in pairs:
        for _ in range(40):
            c = pair.random_centre(rng)
            pair.place(c, _unit_quat(rng))
            theirs.append(pair.mujoco_distance("point")[0] + _POINT_RADIUS)
            ours.append(ob.point_distance(pair.obstacle, c)[0])
    ours, theirs = np.array(ours), np.array(theirs)
    # A point's penetration depth (the least translation that frees it) is minus its signed distance for
    # any convex set, so inside points compare too.
    assert (ours < -2 * _POINT_RADIUS).sum() >= 5 and (ours > 0).sum() >= 5
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=_MJ_TOL)


@pytest.mark.parametrize("kind", KINDS)
def test_point_distance_is_a_signed_distance(kind):
    """Independent of MuJoCo and of the closed forms: d is the signed distance iff the point p − d·g lies
    on the surface and the ball of radius |d| about p lies on p's side of it (membership tests only)."""
    rng, pairs = _pairs(kind, models=3, seed=1)
    directions = rng.normal(size=(400, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    for pair in pairs:
        o = pair.obstacle
        p = pair.random_centre(rng, 60)
        d, g, _ = ob.point_distance(o, p)
        assert (d < 0).any() and (d > 0).any()
        np.testing.assert_allclose(np.linalg.norm(g, axis=1), 1.0, atol=1e-12)
        foot = p - d[:, None] * g
        eps = 1e-9
        assert _inside(kind, o.size, _local(o, foot - eps * g)).all()
        assert not _inside(kind, o.size, _local(o, foot + eps * g)).any()
        for pi, di in zip(p, d, strict=True):
            ball = pi + (abs(di) * (1 - 1e-9)) * directions
            assert (_inside(kind, o.size, _local(o, ball)) == (di < 0)).all()


@pytest.mark.parametrize("kind", KINDS)
def test_point_gradient_and_hessian_are_the_derivatives(kind):
    rng, pairs = _pairs(kind, models=3, seed=2)
    h = 1e-6
    eye = np.eye(3)
    checked = 0
    for pair in pairs:
        o = pair.obstacle
        p = pair.random_centre(rng, 40)
        p = p[_kink_clearance(o, p) > 1e-3]
        d, g, hess = ob.point_distance(o, p)
        for pi, gi, hi in zip(p, g, hess, strict=True):
            fd_g = np.array([(ob.point_distance(o, pi + h * e)[0] - ob.point_distance(o, pi - h * e)[0]) / (2 * h)
                             for e in eye])
            fd_h = np.array([(ob.point_distance(o, pi + h * e)[1] - ob.point_distance(o, pi - h * e)[1]) / (2 * h)
                             for e in eye])
            np.testing.assert_allclose(gi, fd_g, rtol=0, atol=1e-6)
            np.testing.assert_allclose(hi, fd_h, rtol=1e-6, atol=1e-6 * max(1.0, np.abs(hi).max()))
            np.testing.assert_allclose(hi, hi.T, atol=1e-12)
            checked += 1
    assert checked >= 60


def test_point_distance_shapes():
    o = ob.Obstacle("box", [0.1, 0, 0], np.eye(3), [0.1, 0.2, 0.3])
    d, g, h = ob.point_distance(o, [0.5, 0.0, 0.0])
    assert isinstance(d, float) and g.shape == (3,) and h.shape == (3, 3)
    assert d == pytest.approx(0.3)
    pts = np.random.default_rng(3).normal(size=(2, 5, 3))
    d2, g2, h2 = ob.point_distance(o, pts)
    assert d2.shape == (2, 5) and g2.shape == (2, 5, 3) and h2.shape == (2, 5, 3, 3)
    assert d2[1, 3] == ob.point_distance(o, pts[1, 3])[0]
    np.testing.assert_array_equal(h2[1, 3], ob.point_distance(o, pts[1, 3])[2])


def test_undefined_directions_follow_the_conventions():
    # A turned frame whose axes are exact in floating point (a signed permutation), so that a point put on
    # an axis is on it to the last bit; within rounding of it, the direction is the rounding's.
    rot = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    c = np.array([0.1, -0.2, 0.3])
    x_axis, z_axis = rot[:, 0], rot[:, 2]
    sphere = ob.Obstacle("sphere", c, rot, [0.05, 0, 0])
    capsule = ob.Obstacle("capsule", c, rot, [0.05, 0.1, 0])
    tall = ob.Obstacle("cylinder", c, rot, [0.05, 0.2, 0])  # the side nearer than a cap along the axis
    flat = ob.Obstacle("cylinder", c, rot, [0.05, 0.01, 0])  # a disc: a cap nearer
    for o, p, d_expect, g_expect in [
        (sphere, c, -0.05, x_axis),
        (capsule, c + 0.07 * z_axis, -0.05, x_axis),
        (tall, c - 0.1 * z_axis, -0.05, x_axis),
        (flat, c + 0.004 * z_axis, -0.006, z_axis),
        (flat, c - 0.004 * z_axis, -0.006, -z_axis),
        (flat, c, -0.01, z_axis),  # on the mid-plane: z = 0 counts as positive
    ]:
        d, g, h = ob.point_distance(o, p)
        assert d == pytest.approx(d_expect, abs=1e-15)
        np.testing.assert_allclose(g, g_expect, atol=1e-15)
        np.testing.assert_array_equal(h, np.zeros((3, 3)))
    # A point as near a cylinder's side as its cap takes the side; inside a box, the first nearest face.
    d, g, _ = ob.point_distance(ob.Obstacle("cylinder", np.zeros(3), np.eye(3), [0.05, 0.05, 0]), [0.02, 0, 0.02])
    assert d == pytest.approx(-0.03) and np.allclose(g, [1, 0, 0])
    d, g, _ = ob.point_distance(ob.Obstacle("box", np.zeros(3), np.eye(3), [0.1, 0.1, 0.1]), [-0.05, 0.05, 0])
    assert d == pytest.approx(-0.05) and np.allclose(g, [-1, 0, 0])


def test_halfspace_is_infinite_like_mujocos_plane():
    pair = Pair("halfspace", np.random.default_rng(5))
    o = pair.obstacle
    far = o.pos + 5.0 * o.rot[:, 0] - 3.0 * o.rot[:, 1] - 0.02 * o.rot[:, 2]  # far beyond its size 0.2
    pair.place(far, np.array([1.0, 0, 0, 0]))
    assert ob.point_distance(o, far)[0] == pytest.approx(-0.02, abs=1e-15)
    assert pair.mujoco_distance("point")[0] + _POINT_RADIUS == pytest.approx(-0.02, abs=1e-12)


# --- segment distances --------------------------------------------------------------------------------

# Where MuJoCo's penetration depth (the least translation that separates) is the depth of the segment's
# deepest point: against a sphere, a capsule (both are distances between cores) and a plane (the deeper
# end). For a box or a cylinder it can be larger (see the bound below), so only separated pairs compare.
_PENETRATION_AGREES = {"sphere", "capsule", "halfspace"}
_MUJOCO_41 = tuple(int(v) for v in mujoco.__version__.split(".")[:2]) >= (4, 1)


@pytest.mark.parametrize("kind", KINDS)
def test_segment_distance_matches_mujoco(kind):
    rng, pairs = _pairs(kind, models=5, seed=6)
    separated = overlapping = 0
    for pair in pairs:
        for _ in range(40):
            a, b = pair.place(pair.random_centre(rng), _unit_quat(rng))
            d, t, normal = ob.segment_distance(pair.obstacle, a, b, pair.radius)
            theirs, fromto = pair.mujoco_distance("link")
            assert 0.0 <= t <= 1.0
            np.testing.assert_allclose(np.linalg.norm(normal), 1.0, atol=1e-12)
            if d > 0:
                separated += 1
                assert theirs == pytest.approx(d, abs=_MJ_TOL)
                # The separating direction is unique even where the closest points are not. MuJoCo's
                # witness points (fromto) from its convex collider are off by up to ~1e-7 m (its distance,
                # stationary in them, is not): they turn the direction by that over d.
                assert np.linalg.norm((fromto[3:] - fromto[:3]) / theirs - normal) * d <= 1e-6
            else:
                overlapping += 1
                if kind in _PENETRATION_AGREES:
                    assert theirs == pytest.approx(d, abs=_MJ_TOL)
                elif _MUJOCO_41:
                    # The distance is 1-Lipschitz, so freeing the deepest point takes a translation of at
                    # least −d: MuJoCo's depth is at least ours. (MuJoCo 4.0's capsule–box collider is
                    # no reference here: it calls some capsules deep inside a box separated.)
                    assert theirs <= d + _MJ_TOL
    assert separated >= 40 and overlapping >= 10


def _brute_force(obstacle: ob.Obstacle, a, b, r, samples: int = 20001) -> tuple[float, float]:
    t = np.linspace(0.0, 1.0, samples)
    d = ob.point_distance(obstacle, a + t[:, None] * (b - a))[0] - r
    k = int(np.argmin(d))
    return float(d[k]), float(t[k])


@pytest.mark.parametrize("kind", KINDS)
def test_segment_t_is_the_minimiser(kind):
    """Against the least of a fine sampling of the segment: never above it (t is at least as good as every
    sample) and below it by no more than the sampling step allows (the distance is 1-Lipschitz)."""
    rng, pairs = _pairs(kind, models=4, seed=7)
    for pair in pairs:
        for _ in range(25):
            a, b = pair.place(pair.random_centre(rng), _unit_quat(rng))
            d, t, _ = ob.segment_distance(pair.obstacle, a, b, pair.radius)
            brute, _ = _brute_force(pair.obstacle, a, b, pair.radius)
            assert d <= brute + 1e-15
            assert d >= brute - np.linalg.norm(b - a) / 20000
            assert d == ob.point_distance(pair.obstacle, a + t * (b - a))[0] - pair.radius


@pytest.mark.parametrize("kind", KINDS)
def test_segment_normal_gives_the_derivative(kind):
    """The envelope theorem: ∂d/∂a = (1 − t)·normal and ∂d/∂b = t·normal, by central differences.
    Separated pairs for every shape; overlapping ones too where the distance inside is smooth."""
    rng, pairs = _pairs(kind, models=4, seed=8)
    h = 1e-7
    checked = 0
    for pair in pairs:
        o = pair.obstacle
        for _ in range(40):
            a, b = pair.place(pair.random_centre(rng), _unit_quat(rng))
            d, t, normal = ob.segment_distance(o, a, b, pair.radius)
            p = a + t * (b - a)
            if d <= 0 and kind not in _PENETRATION_AGREES or _kink_clearance(o, p)[0] < 1e-3:
                continue
            for end, weight in ((0, 1 - t), (1, t)):
                fd = np.empty(3)
                for i in range(3):
                    step = np.zeros((2, 3))
                    step[end, i] = h
                    plus = ob.segment_distance(o, a + step[0], b + step[1], pair.radius)[0]
                    minus = ob.segment_distance(o, a - step[0], b - step[1], pair.radius)[0]
                    fd[i] = (plus - minus) / (2 * h)
                np.testing.assert_allclose(fd, weight * normal, atol=1e-8)
            checked += 1
    assert checked >= 40


# --- degenerate segments ------------------------------------------------------------------------------


def test_segment_parallel_to_a_capsule_axis():
    o = ob.Obstacle("capsule", np.zeros(3), np.eye(3), [0.05, 0.1, 0])
    # Overlapping along the axis: the gap is the perpendicular distance; t any point of the overlap.
    d, t, n = ob.segment_distance(o, [0.2, 0, -0.05], [0.2, 0, 0.3], 0.01)
    assert d == pytest.approx(0.2 - 0.05 - 0.01, abs=1e-15)
    np.testing.assert_allclose(n, [1, 0, 0], atol=1e-15)
    assert -0.05 + t * 0.35 <= 0.1 + 1e-15
    # Beyond the end, reversed direction: the two near ends.
    d, t, n = ob.segment_distance(o, [0.03, 0.04, 0.5], [0.03, 0.04, 0.2], 0.01)
    assert (d, t) == (pytest.approx(np.hypot(0.05, 0.1) - 0.06, abs=1e-15), 1.0)
    # A hair off parallel agrees with parallel: no division by the vanishing determinant leaks through.
    for tilt in (1e-6, 1e-9, 1e-13):
        d2, _, _ = ob.segment_distance(o, [0.2, 0, -0.05], [0.2 + tilt, 0, 0.3], 0.01)
        assert d2 == pytest.approx(0.14, abs=2 * tilt)


def test_segment_parallel_to_capsule_axis_agrees_with_mujoco():
    pair = Pair("capsule", np.random.default_rng(9))
    o = pair.obstacle
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, o.rot.flatten())  # the probe's axis along the obstacle's
    for offset in ([0.1, 0.0, 0.0], [0.07, 0.05, 0.3], [0.0, 0.12, -0.02]):
        a, b = pair.place(o.pos + o.rot @ np.array(offset), quat)
        d, _, _ = ob.segment_distance(o, a, b, pair.radius)
        assert d == pytest.approx(pair.mujoco_distance("link")[0], abs=_MJ_TOL)


def test_segment_parallel_to_a_box_face():
    o = ob.Obstacle("box", [0.1, 0.2, 0.3], np.eye(3), [0.1, 0.2, 0.3])
    d, t, n = ob.segment_distance(o, [0.05, 0.5, 0.1], [0.15, 0.5, 0.2], 0.02)  # above the +y face
    assert d == pytest.approx(0.1 - 0.02, abs=1e-15)
    np.testing.assert_allclose(n, [0, 1, 0])
    d, t, n = ob.segment_distance(o, [-0.05, 0.35, 0.1], [0.2, 0.35, 0.1], 0.0)  # inside, along x
    assert d == pytest.approx(-0.05, abs=1e-15)
    np.testing.assert_allclose(n, [0, 1, 0])
    d, t, n = ob.segment_distance(o, [0.3, 0.45, -0.1], [0.3, 0.45, 0.7], 0.0)  # beside an edge, along z
    assert d == pytest.approx(np.hypot(0.1, 0.05), abs=1e-15)


@pytest.mark.parametrize("kind", KINDS)
def test_segment_of_zero_length_is_a_point(kind):
    rng, pairs = _pairs(kind, models=1, seed=10)
    o = pairs[0].obstacle
    for p in pairs[0].random_centre(rng, 10):
        d, t, n = ob.segment_distance(o, p, p, 0.01)
        dp, gp, _ = ob.point_distance(o, p)
        assert (d, t) == (dp - 0.01, 0.0)
        np.testing.assert_array_equal(n, gp)


def test_segment_through_a_core_takes_the_convention():
    o = ob.Obstacle("capsule", np.zeros(3), np.eye(3), [0.05, 0.1, 0])
    d, t, n = ob.segment_distance(o, [-0.2, 0, 0.0], [0.2, 0, 0.0], 0.01)  # crosses the core segment
    assert (d, t) == (pytest.approx(-0.06), 0.5)
    np.testing.assert_array_equal(n, [1.0, 0, 0])
    d, t, n = ob.segment_distance(ob.Obstacle("cylinder", np.zeros(3), np.eye(3), [0.05, 0.2, 0]),
                                  [0, 0, -0.05], [0, 0, 0.1], 0.0)  # along the axis, the side nearest
    assert d == pytest.approx(-0.05, abs=1e-15)
    np.testing.assert_array_equal(n, [1.0, 0, 0])


def test_segment_against_a_halfspace_takes_the_nearer_end():
    o = ob.Obstacle("halfspace", [0, 0, 0.1], np.eye(3), [0, 0, 0])
    assert ob.segment_distance(o, [0, 0, 0.5], [3, 1, 0.2], 0.05)[:2] == (pytest.approx(0.05), 1.0)
    assert ob.segment_distance(o, [0, 0, 0.3], [3, 1, 0.3], 0.05)[:2] == (pytest.approx(0.15), 0.0)
    assert ob.segment_distance(o, [0, 0, 0.0], [3, 1, 0.4], 0.0)[:2] == (pytest.approx(-0.1), 0.0)
