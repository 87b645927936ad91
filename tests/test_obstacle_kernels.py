"""obstacle_kernels against the numpy reference (obstacles.py): point distances with gradient and Hessian,
capsule distances with parameter and normal, for every kind at seeded random placements inside and out,
in sets of several obstacles, and in the degenerate cases the reference's tests pin down."""

from __future__ import annotations

import numpy as np
import pytest
from numba import njit
from test_obstacles import KINDS, _local, _pairs, _unit_quat

from mjredund import obstacle_kernels as okern
from mjredund import obstacles as ob

TOL = 1e-9  # kernels = reference, in every output's own unit
_TIE = 1e-12  # [m] two pieces of a distance this close are a tie that a rounding decides


def _segments(pair, rng, k: int) -> tuple[np.ndarray, np.ndarray]:
    """k segments (k, 2, 3) [m] about the pair's obstacle, each of the pair's link half-length along a
    random direction, and their radii (k,) [m]."""
    centres = pair.random_centre(rng, k)
    axes = np.array([_rotation(_unit_quat(rng))[:, 2] for _ in range(k)])
    half = pair.half * rng.uniform(0.0, 1.5, (k, 1))
    return np.stack([centres - half * axes, centres + half * axes], axis=1), rng.uniform(0.0, 2 * pair.radius, k)


def _rotation(quat: np.ndarray) -> np.ndarray:
    w, x, y, z = quat
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _tied_normals(o: ob.Obstacle, p: np.ndarray) -> list[np.ndarray]:
    """The world normals of the pieces of the distance nearest at p (3,) [m] within a rounding, where p is
    inside a box or cylinder: there the normal is whichever face a rounding makes nearer. Empty elsewhere."""
    x, s = _local(o, p)[0], o.size
    if o.kind == "box":
        q = np.abs(x) - s
        if q.max() > 0:
            return []
        return [np.sign(x[i]) * o.rot[:, i] for i in range(3) if q[i] >= q.max() - _TIE]
    if o.kind == "cylinder":
        rho = np.hypot(x[0], x[1])
        a, b = rho - s[0], abs(x[2]) - s[1]
        if max(a, b) > 0 or abs(a - b) > _TIE or rho == 0:
            return []
        return [o.rot @ np.array([x[0] / rho, x[1] / rho, 0.0]), np.sign(x[2]) * o.rot[:, 2]]
    return []


def assert_capsule_equal(obstacles, segments, radii, out) -> int:
    """The kernel's outputs ``out`` equal segment_distance for every capsule and obstacle; returns how many
    normals were a tie that the two broke differently (then the kernel's is one of the tied ones)."""
    ties = 0
    for j, o in enumerate(obstacles):
        for i, ((a, b), r) in enumerate(zip(segments, radii, strict=True)):
            d, t, normal = ob.segment_distance(o, a, b, r)
            assert out.d[i, j] == pytest.approx(d, abs=TOL)
            assert out.t[i, j] == pytest.approx(t, abs=TOL)
            if np.abs(out.normal[i, j] - normal).max() > TOL:
                tied = _tied_normals(o, a + t * (b - a))
                assert any(np.abs(out.normal[i, j] - n).max() <= TOL for n in tied), (o.kind, i, j)
                ties += 1
    return ties


def assert_points_equal(obstacles, points, out):
    for j, o in enumerate(obstacles):
        d, g, h = ob.point_distance(o, points)
        np.testing.assert_allclose(out.d[:, j], d, rtol=0, atol=TOL)
        np.testing.assert_allclose(out.grad[:, j], g, rtol=0, atol=TOL)
        np.testing.assert_allclose(out.hess[:, j], h, rtol=0, atol=TOL)


def _run_points(obstacles, points):
    s = okern.obstacle_set(obstacles)
    out = okern.point_distances(s, len(points))
    okern.point_distances_into(s, np.ascontiguousarray(points, dtype=float), out)
    return out


def _run_capsules(obstacles, segments, radii):
    s = okern.obstacle_set(obstacles)
    out = okern.capsule_distances(s, len(segments))
    okern.capsule_distances_into(s, np.ascontiguousarray(segments, dtype=float),
                                 np.ascontiguousarray(radii, dtype=float), out)
    return out


# --- the structures -----------------------------------------------------------------------------------


def test_set_packs_the_obstacles_in_their_order():
    obstacles = [pair.obstacle for kind in reversed(KINDS) for pair in _pairs(kind, models=1)[1]]
    s = okern.obstacle_set(obstacles)
    assert s.m == 5
    assert list(s.kind) == [KINDS.index(o.kind) for o in obstacles] == [4, 3, 2, 1, 0]
    assert (okern.SPHERE, okern.CAPSULE, okern.CYLINDER, okern.BOX, okern.HALFSPACE) == (0, 1, 2, 3, 4)
    for j, o in enumerate(obstacles):
        np.testing.assert_array_equal(s.pos[j], o.pos)
        np.testing.assert_array_equal(s.rot[j], o.rot)
        np.testing.assert_array_equal(s.size[j], o.size)
    points = okern.point_distances(s, 7)
    assert points.d.shape == (7, 5) and points.grad.shape == (7, 5, 3) and points.hess.shape == (7, 5, 3, 3)
    capsules = okern.capsule_distances(s, 6)
    assert capsules.d.shape == capsules.t.shape == (6, 5) and capsules.normal.shape == (6, 5, 3)


# --- random placements ----------------------------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_point_kernel_equals_the_reference(kind):
    rng, pairs = _pairs(kind, models=4, seed=20)
    obstacles = [pair.obstacle for pair in pairs]
    # Points about each obstacle in turn, all measured against all four.
    points = np.concatenate([pair.random_centre(rng, 60) for pair in pairs])
    out = _run_points(obstacles, points)
    assert_points_equal(obstacles, points, out)
    own = np.concatenate([out.d[60 * j:60 * (j + 1), j] for j in range(4)])
    assert (own < 0).sum() >= 20 and (own > 0).sum() >= 20


@pytest.mark.parametrize("kind", KINDS)
def test_capsule_kernel_equals_the_reference(kind):
    rng, pairs = _pairs(kind, models=4, seed=21)
    obstacles = [pair.obstacle for pair in pairs]
    segments, radii = zip(*(_segments(pair, rng, 50) for pair in pairs), strict=True)
    segments, radii = np.concatenate(segments), np.concatenate(radii)
    out = _run_capsules(obstacles, segments, radii)
    ties = assert_capsule_equal(obstacles, segments, radii, out)
    own = np.concatenate([out.d[50 * j:50 * (j + 1), j] for j in range(4)])
    assert (own < 0).sum() >= 20 and (own > 0).sum() >= 20
    assert ties <= 10  # a tie is a kink inside a box or cylinder, not what most pairs are
    np.testing.assert_allclose(np.linalg.norm(out.normal, axis=2), 1.0, atol=1e-12)
    assert ((out.t >= 0) & (out.t <= 1)).all()


def test_a_set_of_every_kind():
    """One set holding all five kinds, six capsules and twelve points against it: each column is its own
    obstacle's."""
    rng = np.random.default_rng(22)
    pairs = [_pairs(kind, models=1, seed=22)[1][0] for kind in KINDS]
    obstacles = [pair.obstacle for pair in pairs]
    segments, radii = _segments(pairs[2], rng, 6)
    segments[::2] = _segments(pairs[3], rng, 3)[0]
    assert_capsule_equal(obstacles, segments, radii, _run_capsules(obstacles, segments, radii))
    points = np.concatenate([pair.random_centre(rng, 3) for pair in pairs[:4]])
    assert_points_equal(obstacles, points, _run_points(obstacles, points))


# --- the degenerate cases -------------------------------------------------------------------------------

# A turned frame whose axes are exact in floating point, as the reference's tests use, so that a point on
# an axis is on it in the kernels too.
_ROT = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
_C = np.array([0.1, -0.2, 0.3])
_X, _Z = _ROT[:, 0], _ROT[:, 2]
_SPHERE = ob.Obstacle("sphere", _C, _ROT, [0.05, 0, 0])
_CAPSULE = ob.Obstacle("capsule", _C, _ROT, [0.05, 0.1, 0])
_TALL = ob.Obstacle("cylinder", _C, _ROT, [0.05, 0.2, 0])
_FLAT = ob.Obstacle("cylinder", _C, _ROT, [0.05, 0.01, 0])

_POINT_CASES = {
    "sphere centre": (_SPHERE, _C),
    "capsule core": (_CAPSULE, _C + 0.07 * _Z),
    "tall cylinder axis": (_TALL, _C - 0.1 * _Z),
    "flat cylinder axis above": (_FLAT, _C + 0.004 * _Z),
    "flat cylinder axis below": (_FLAT, _C - 0.004 * _Z),
    "cylinder mid-plane": (_FLAT, _C),
    "cylinder side as near as cap": (ob.Obstacle("cylinder", np.zeros(3), np.eye(3), [0.05, 0.05, 0]),
                                     np.array([0.02, 0, 0.02])),
    "box faces as near": (ob.Obstacle("box", np.zeros(3), np.eye(3), [0.1, 0.1, 0.1]), np.array([-0.05, 0.05, 0])),
    "box mid-planes": (ob.Obstacle("box", _C, _ROT, [0.1, 0.2, 0.3]), _C),
    "halfspace far beyond its size": (ob.Obstacle("halfspace", _C, _ROT, [0.2, 0.2, 0.01]),
                                      _C + 5.0 * _X - 0.02 * _Z),
}


@pytest.mark.parametrize("case", list(_POINT_CASES))
def test_point_conventions_equal_the_reference(case):
    o, p = _POINT_CASES[case]
    out = _run_points([o], p[None])
    d, g, h = ob.point_distance(o, p)
    # Exactly: these are the conventions, not roundings.
    assert out.d[0, 0] == pytest.approx(d, abs=1e-15)
    np.testing.assert_array_equal(out.grad[0, 0], g)
    np.testing.assert_array_equal(out.hess[0, 0], h)


_BOX = ob.Obstacle("box", [0.1, 0.2, 0.3], np.eye(3), [0.1, 0.2, 0.3])
_AXIS_CAPSULE = ob.Obstacle("capsule", np.zeros(3), np.eye(3), [0.05, 0.1, 0])
_SEGMENT_CASES = {
    "along a capsule's axis, overlapping it": (_AXIS_CAPSULE, [0.2, 0, -0.05], [0.2, 0, 0.3], 0.01),
    "along a capsule's axis beyond its end": (_AXIS_CAPSULE, [0.03, 0.04, 0.5], [0.03, 0.04, 0.2], 0.01),
    **{f"{tilt:g} off a capsule's axis": (_AXIS_CAPSULE, [0.2, 0, -0.05], [0.2 + tilt, 0, 0.3], 0.01)
       for tilt in (1e-6, 1e-9, 1e-13)},
    "across a capsule's core": (_AXIS_CAPSULE, [-0.2, 0, 0.0], [0.2, 0, 0.0], 0.01),
    "parallel above a box face": (_BOX, [0.05, 0.5, 0.1], [0.15, 0.5, 0.2], 0.02),
    "inside a box along x": (_BOX, [-0.05, 0.35, 0.1], [0.2, 0.35, 0.1], 0.0),
    "beside a box edge along z": (_BOX, [0.3, 0.45, -0.1], [0.3, 0.45, 0.7], 0.0),
    "along a cylinder's axis": (ob.Obstacle("cylinder", np.zeros(3), np.eye(3), [0.05, 0.2, 0]),
                                [0, 0, -0.05], [0, 0, 0.1], 0.0),
    "beyond a cylinder's cap, parallel to it": (_FLAT, _C + 0.03 * _Z - 0.2 * _X, _C + 0.03 * _Z + 0.2 * _X, 0.0),
    "through a sphere's centre": (_SPHERE, _C - 0.1 * _X, _C + 0.1 * _X, 0.01),
    "halfspace, towards it": (ob.Obstacle("halfspace", [0, 0, 0.1], np.eye(3), [0, 0, 0]), [0, 0, 0.5],
                              [3, 1, 0.2], 0.05),
    "halfspace, parallel": (ob.Obstacle("halfspace", [0, 0, 0.1], np.eye(3), [0, 0, 0]), [0, 0, 0.3],
                            [3, 1, 0.3], 0.05),
    "halfspace, from below it": (ob.Obstacle("halfspace", [0, 0, 0.1], np.eye(3), [0, 0, 0]), [0, 0, 0.0],
                                 [3, 1, 0.4], 0.0),
}


@pytest.mark.parametrize("case", list(_SEGMENT_CASES))
def test_degenerate_segments_equal_the_reference(case):
    o, a, b, r = _SEGMENT_CASES[case]
    segment = np.array([a, b], dtype=float)[None]
    out = _run_capsules([o], segment, [r])
    assert assert_capsule_equal([o], segment, [r], out) == 0


@pytest.mark.parametrize("kind", KINDS)
def test_segment_of_zero_length_is_a_point(kind):
    rng, pairs = _pairs(kind, models=1, seed=23)
    o = pairs[0].obstacle
    p = pairs[0].random_centre(rng, 10)
    out = _run_capsules([o], np.stack([p, p], axis=1), np.full(10, 0.01))
    points = _run_points([o], p)
    np.testing.assert_array_equal(out.t, 0.0)
    np.testing.assert_array_equal(out.d, points.d - 0.01)
    np.testing.assert_array_equal(out.normal, points.grad)
    assert_capsule_equal([o], np.stack([p, p], axis=1), np.full(10, 0.01), out)


# --- inside compiled code -------------------------------------------------------------------------------


@njit(cache=True)
def _in_a_loop(obstacles, segments, radii, points):
    """Both kernels over a batch, with their outputs made in compiled code as a solver's loop makes them."""
    caps = okern.capsule_distances(obstacles, segments.shape[1])
    pts = okern.point_distances(obstacles, points.shape[1])
    d = np.empty((segments.shape[0],) + caps.d.shape)
    hess = np.empty((points.shape[0],) + pts.hess.shape)
    for k in range(segments.shape[0]):
        okern.capsule_distances_into(obstacles, segments[k], radii, caps)
        d[k] = caps.d
        okern.point_distances_into(obstacles, points[k], pts)
        hess[k] = pts.hess
    return d, hess


def test_kernels_run_inside_compiled_code():
    rng = np.random.default_rng(24)
    pairs = [_pairs(kind, models=1, seed=24)[1][0] for kind in KINDS]
    obstacles = [pair.obstacle for pair in pairs]
    segments = np.stack([_segments(pairs[k % 5], rng, 6)[0] for k in range(4)])
    points = np.stack([pairs[k % 5].random_centre(rng, 3) for k in range(4)])
    radii = np.full(6, 0.02)
    d, hess = _in_a_loop(okern.obstacle_set(obstacles), segments, radii, points)
    for k in range(4):
        for j, o in enumerate(obstacles):
            want = [ob.segment_distance(o, a, b, 0.02)[0] for a, b in segments[k]]
            np.testing.assert_allclose(d[k, :, j], want, rtol=0, atol=TOL)
            np.testing.assert_allclose(hess[k, :, j], ob.point_distance(o, points[k])[2], rtol=0, atol=TOL)


@njit(cache=True)
def _many_calls(obstacles, segments, radii, caps, points, pts, calls):
    for k in range(calls):
        okern.capsule_distances_into(obstacles, segments[k % segments.shape[0]], radii, caps)
        okern.point_distances_into(obstacles, points[k % points.shape[0]], pts)


def test_kernels_allocate_nothing():
    """NRT's allocation count over a compiled loop of kernel calls does not depend on how many calls it
    makes: what it counts is the loop's own call from Python (its arguments' wrappers), none per call."""
    from numba.core.runtime import _nrt_python, rtsys

    rng = np.random.default_rng(25)
    pairs = [_pairs(kind, models=1, seed=25)[1][0] for kind in KINDS]
    s = okern.obstacle_set([pair.obstacle for pair in pairs])
    segments = np.stack([_segments(pairs[k % 5], rng, 6)[0] for k in range(8)])
    points = np.ascontiguousarray(segments[:, :, 1])
    caps, pts = okern.capsule_distances(s, 6), okern.point_distances(s, 6)
    radii = np.full(6, 0.02)
    enabled = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    try:
        counts = []
        for calls in (1, 1, 500):
            before = rtsys.get_allocation_stats().alloc
            _many_calls(s, segments, radii, caps, points, pts, calls)
            counts.append(rtsys.get_allocation_stats().alloc - before)
    finally:
        if not enabled:
            _nrt_python.memsys_disable_stats()
    assert counts[1] == counts[2]
