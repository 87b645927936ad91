"""spatial_kernels against the numpy reference (chain.py): the seven-joint test chain, the planar arm and a
chain of 32 joints, at seeded random configurations."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from numba import njit
from test_chain import SEVEN

from mjredund import chain as chain_mod
from mjredund import spatial_kernels as sk
from mjredund.model import DEFAULT_MODEL

# The first joints' axes: along and against each coordinate axis, then oblique ones either side of where the
# builder's frame for an axis changes its construction (|a_y| = 0.9).
FIRST_AXES = ["1 0 0", "-1 0 0", "0 1 0", "0 -1 0", "0 0 1", "0 0 -1", "0.45 0.89 0", "0 -0.92 0.3"]


def long_chain_xml(joints: int = chain_mod.MAX_CHAIN_JOINTS, seed: int = 11) -> str:
    """A chain of ``joints`` hinges on tilted bodies with off-origin anchors and reference angles, and after
    every fifth hinge a body without one; by default the longest chain read_chain accepts."""
    rng = np.random.default_rng(seed)
    inner = '<site name="ee" pos="0.03 -0.01 0.05" quat="0.8 0.2 -0.1 0.5"/>'
    bodies = []
    for i in range(joints):
        axis = FIRST_AXES[i] if i < len(FIRST_AXES) else " ".join(f"{v:.6f}" for v in rng.normal(size=3))
        bodies.append(f'<joint name="j{i}" axis="{axis}" pos="{_vec(rng, 0.02)}" ref="{rng.uniform(-1, 1):.6f}"/>'
                      '<geom size="0.01"/>')
        if i % 5 == 4:
            bodies.append("")
    for k, body in reversed(list(enumerate(bodies))):
        quat = " ".join(f"{v:.6f}" for v in rng.normal(size=4))
        inner = f'<body name="b{k}" pos="{_vec(rng, 0.1)}" quat="{quat}">{body}{inner}</body>'
    return f'<mujoco><compiler angle="radian"/><worldbody>{inner}</worldbody></mujoco>'


def _vec(rng, scale: float) -> str:
    return " ".join(f"{v:.6f}" for v in rng.uniform(-scale, scale, 3))


CHAINS = {"seven": SEVEN, "planar4r": DEFAULT_MODEL.read_text(), "thirty-two": long_chain_xml()}


@pytest.fixture(scope="module", params=list(CHAINS))
def chain(request):
    return chain_mod.read_chain(mujoco.MjModel.from_xml_string(CHAINS[request.param]))


def configurations(chain, seed: int, count: int = 200) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-np.pi, np.pi, (count, chain.n))


def test_the_long_chain_is_what_it_says():
    chain = chain_mod.read_chain(mujoco.MjModel.from_xml_string(CHAINS["thirty-two"]))
    assert chain.n == 32
    assert len(chain.body_ids) > chain.n
    assert np.all(chain.qpos0 != 0)


def test_work_is_sized_for_the_chain(chain):
    work = sk.spatial_work(sk.spatial_chain(chain))
    assert work.pos.shape == (3,)
    assert work.rot.shape == (3, 3)
    assert work.anchor.shape == work.axis.shape == (chain.n, 3)
    assert work.jac.shape == (6, chain.n)


@pytest.mark.parametrize("kernel", [sk.tool_frame_into, sk.jacobian_into], ids=["tool_frame", "jacobian"])
def test_kernels_equal_the_reference(chain, kernel):
    spatial = sk.spatial_chain(chain)
    work = sk.spatial_work(spatial)
    for q in configurations(chain, 1):
        kernel(spatial, q, work)
        anchors, axes, pos, rot = chain_mod.frames(chain, q)
        for got, want in [(work.pos, pos), (work.rot, rot), (work.anchor, anchors), (work.axis, axes)]:
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        if kernel is sk.jacobian_into:
            np.testing.assert_allclose(work.jac, chain_mod.jacobian(chain, q), rtol=0, atol=1e-12)


@njit(cache=True)
def _jacobians(spatial, qs):
    """Each configuration's Jacobian, with a Work made in compiled code as a solver's loop makes it."""
    work = sk.spatial_work(spatial)
    out = np.empty((qs.shape[0], 6, qs.shape[1]))
    for k in range(qs.shape[0]):
        sk.jacobian_into(spatial, qs[k], work)
        out[k] = work.jac
    return out


def test_kernels_run_inside_compiled_code(chain):
    qs = configurations(chain, 3)
    got = _jacobians(sk.spatial_chain(chain), qs)
    for q, jac in zip(qs, got, strict=True):
        np.testing.assert_allclose(jac, chain_mod.jacobian(chain, q), rtol=0, atol=1e-12)
