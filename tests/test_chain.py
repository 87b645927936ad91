"""The spatial chain: FK and the 6×n Jacobian against MuJoCo, on the planar arm and a seven-joint test
chain; models that are no serial chain of hinges are refused naming the joint or body."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from conftest import SEED_XML

from mjredund import chain as chain_mod
from mjredund.errors import ModelError
from mjredund.model import DEFAULT_MODEL

# Seven hinges with tilted bodies, off-origin anchors, oblique axes, a reference angle (qpos0 ≠ 0) and a
# body without a joint between two with one: the frames MuJoCo composes, none of them the identity.
SEVEN = """
<mujoco>
  <compiler angle="radian"/>
  <worldbody>
    <body name="b1" pos="0.1 -0.05 0.2" quat="0.9 0.1 0.3 -0.2">
      <joint name="j1" axis="0 0 1" pos="0.01 0 0" ref="0.3"/><geom size="0.02"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.3" size="0.04"/>
      <body name="b2" pos="0 0.02 0.3" euler="0.4 -0.2 0.1">
        <joint name="j2" axis="0 1 0"/><geom size="0.02"/>
        <body name="fixed" pos="0.05 0 0.1" euler="0 0.5 0">
          <body name="b3" pos="0 0 0.2">
            <joint name="j3" axis="1 1 0" pos="0 0.03 -0.02"/><geom size="0.02"/>
            <body name="b4" pos="0.08 0 0.3" quat="0.7 0 0.7 0.1">
              <joint name="j4" axis="0 -1 0.2" ref="-0.7"/><geom size="0.02"/>
              <body name="b5" pos="-0.08 0 0.25">
                <joint name="j5" axis="0 0 1"/><geom size="0.02"/>
                <body name="b6" pos="0 0 0.1" euler="-0.3 0 0.2">
                  <joint name="j6" axis="0.3 -1 0.1" pos="0.02 0 0"/><geom size="0.02"/>
                  <body name="b7" pos="0.09 0 0">
                    <joint name="j7" axis="0 0 -1"/><geom size="0.02"/>
                    <site name="ee" pos="0.01 0.02 0.11" euler="0.2 0.1 -0.4"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def mujoco_tool(model: mujoco.MjModel, data: mujoco.MjData, chain, q: np.ndarray):
    data.qpos[chain.qpos_adr] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    jp, jr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, jp, jr, chain.tool_site_id)
    dofs = model.jnt_dofadr[chain.joint_ids]
    sid = chain.tool_site_id
    return data.site_xpos[sid].copy(), data.site_xmat[sid].reshape(3, 3).copy(), np.vstack([jp, jr])[:, dofs]


@pytest.mark.parametrize("xml", [SEVEN, DEFAULT_MODEL.read_text()], ids=["seven", "planar4r"])
def test_tool_frame_and_jacobian_equal_mujocos(xml):
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    chain = chain_mod.read_chain(model)
    rng = np.random.default_rng(7)
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, chain.n)
        pos, rot, jac = mujoco_tool(model, data, chain, q)
        mine_pos, mine_rot = chain_mod.tool_frame(chain, q)
        np.testing.assert_allclose(mine_pos, pos, atol=1e-12)
        np.testing.assert_allclose(mine_rot, rot, atol=1e-12)
        assert chain_mod.rotation_angle(rot, mine_rot) < 1e-9
        np.testing.assert_allclose(chain_mod.jacobian(chain, q), jac, atol=1e-12)


def test_jacobian_is_the_derivative_of_the_tool_frame():
    chain = chain_mod.read_chain(mujoco.MjModel.from_xml_string(SEVEN))
    q = np.random.default_rng(3).uniform(-2, 2, chain.n)
    jac, h = chain_mod.jacobian(chain, q), 1e-6
    for i in range(chain.n):
        dq = np.zeros(chain.n)
        dq[i] = h
        (pa, ra), (pb, rb) = chain_mod.tool_frame(chain, q + dq), chain_mod.tool_frame(chain, q - dq)
        np.testing.assert_allclose((pa - pb) / (2 * h), jac[:3, i], atol=1e-8)
        omega = (ra - rb) / (2 * h) @ chain_mod.tool_frame(chain, q)[1].T  # skew(ω) = dR/dq · Rᵀ
        np.testing.assert_allclose([omega[2, 1], omega[0, 2], omega[1, 0]], jac[3:, i], atol=1e-8)


def test_a_stack_of_configurations_gives_each_ones_frames_bit_for_bit():
    """The verifier takes every physics sample's pose in one call: the same numbers as one at a time."""
    chain = chain_mod.read_chain(mujoco.MjModel.from_xml_string(SEVEN))
    q = np.random.default_rng(11).uniform(-np.pi, np.pi, (4, 5, chain.n))
    stacked = chain_mod.frames(chain, q)
    for i, j in np.ndindex(4, 5):
        for got, want in zip(stacked, chain_mod.frames(chain, q[i, j]), strict=True):
            np.testing.assert_array_equal(got[i, j], want)
    rot = stacked[3]
    angles = chain_mod.rotation_angle(rot[:, :1], rot)
    assert angles.shape == (4, 5) and np.all(angles[:, 0] == 0.0)
    for i, j in np.ndindex(4, 5):
        assert angles[i, j] == chain_mod.rotation_angle(rot[i, 0], rot[i, j])


def test_redundancy_comes_from_the_task_rows():
    planar = chain_mod.read_chain(mujoco.MjModel.from_xml_string(SEED_XML))
    seven = chain_mod.read_chain(mujoco.MjModel.from_xml_string(SEVEN))
    assert chain_mod.redundancy(planar, ("x", "y", "rz")) == 1
    assert chain_mod.redundancy(seven, chain_mod.POSE_ROWS) == 1
    assert chain_mod.redundancy(seven, "x,y,z") == 4
    with pytest.raises(ModelError, match="task rows must be distinct names from x, y, z, rx, ry, rz, not x, x"):
        chain_mod.select_rows("x,x")


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.3, np.pi / 2, np.pi - 1e-9, np.pi])
def test_rotation_angle_is_the_angle_of_the_error_rotation(angle):
    axis = np.array([0.2, -0.5, 0.8]) / np.linalg.norm([0.2, -0.5, 0.8])
    base = chain_mod._rotation(np.array([1.0, 0, 0]), 0.7)
    assert chain_mod.rotation_angle(base, base @ chain_mod._rotation(axis, angle)) == pytest.approx(angle, abs=1e-12)


def swap(old: str, new: str, xml: str = SEVEN) -> str:
    assert old in xml, old
    return xml.replace(old, new)


@pytest.mark.parametrize(("xml", "message"), [
    (swap('<joint name="j3" axis="1 1 0" pos="0 0.03 -0.02"/>', '<joint name="j3" type="ball"/>'),
     "joint 'j3' is a ball joint; a chain has hinge joints only"),
    (swap('<joint name="j5" axis="0 0 1"/>', '<joint name="j5" type="slide"/>'),
     "joint 'j5' is a slide joint; a chain has hinge joints only"),
    (swap('<joint name="j1" axis="0 0 1" pos="0.01 0 0" ref="0.3"/>', '<freejoint name="j1"/>'),
     "joint 'j1' is a free joint; a chain has hinge joints only"),
    (swap('<joint name="j2" axis="0 1 0"/>', '<joint name="j2" axis="0 1 0"/><joint name="j2b"/>'),
     "body 'b2' has 2 joints; a chain has at most one per body"),
    (swap('<body name="fixed"', '<body name="side" pos="0 0.2 0"><joint name="side"/><geom size="0.01"/></body>'
          '<body name="fixed"'),
     "joint 'side' on body 'side' is off the path from the world to the tool (a branch); a chain has its joints "
     "on the bodies between the world and the tool"),
    (swap('<site name="ee"', '<body name="after"><joint name="after"/><geom size="0.01"/></body><site name="ee"'),
     "joint 'after' on body 'after' is beyond the tool site; a chain has its joints on the bodies between the "
     "world and the tool"),
    (swap('<site name="ee"', '<site name="tip"'), "model has no site named 'ee' for the tool"),
])
def test_what_is_no_serial_chain_of_hinges_is_refused_by_name(xml, message):
    with pytest.raises(ModelError) as info:
        chain_mod.read_chain(mujoco.MjModel.from_xml_string(xml))
    assert str(info.value) == message


def test_more_than_the_joint_bound_is_refused():
    inner = '<site name="ee"/>'
    for i in range(chain_mod.MAX_CHAIN_JOINTS + 1, 0, -1):
        inner = f'<body name="b{i}" pos="0.1 0 0"><joint name="j{i}"/><geom size="0.01"/>{inner}</body>'
    with pytest.raises(ModelError, match=f"^the chain has {chain_mod.MAX_CHAIN_JOINTS + 1} joints; at most 32$"):
        chain_mod.read_chain(mujoco.MjModel.from_xml_string(f"<mujoco><worldbody>{inner}</worldbody></mujoco>"))
