"""The seed model's numbers, and every refusal of a model that breaks the model conventions, message included."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from conftest import SEED_XML

from mjredund.errors import ModelError
from mjredund.model import load_arm, load_arm_from_string


def test_seed_arm_numbers(arm):
    np.testing.assert_allclose(arm.lengths, [0.12, 0.12, 0.10, 0.05])
    np.testing.assert_allclose(arm.home, [0.72, 5.49, 5.55, 3.93])
    np.testing.assert_allclose(arm.obstacle_centre, [0.2, 0.0])
    assert arm.obstacle_radius == pytest.approx(0.03)
    np.testing.assert_allclose(arm.capsule_radius, 0.005)
    # The tool capsule's rounded end reaches the tip exactly.
    assert arm.capsule_end[-1] + arm.capsule_radius[-1] == pytest.approx(arm.lengths[-1])
    assert list(arm.ccp_links) == [1, 2]
    np.testing.assert_allclose(arm.ccp_offsets, [0.06, 0.05])
    assert arm.contour_steps == 120
    assert arm.contour_step == pytest.approx(math.radians(3))
    assert arm.contour_phi0 == pytest.approx(5 * math.pi)


def test_home_tool_tip_is_where_the_paper_puts_it(arm):
    data = arm.make_data()
    np.testing.assert_allclose(data.site_xpos[arm.ee_site_id][:2], [0.2291, -0.0009], atol=1e-4)


def test_holding_home_for_a_tenth_of_a_second_raises_no_warning(arm):
    data = arm.make_data()
    mujoco.mj_resetDataKeyframe(arm.model, data, mujoco.mj_name2id(arm.model, mujoco.mjtObj.mjOBJ_KEY, "home"))
    while data.time < 0.1:
        mujoco.mj_step(arm.model, data)
    assert [int(w.number) for w in data.warning] == [0] * len(data.warning)
    np.testing.assert_allclose(data.qpos[arm.qpos_adr], arm.home, atol=1e-6)


def test_task_defaults_when_the_custom_numbers_are_absent():
    xml = SEED_XML
    for name in ("contour_alpha0", "contour_phi0", "contour_step", "contour_steps"):
        xml = "\n".join(line for line in xml.splitlines() if f'name="{name}"' not in line)
    arm = load_arm_from_string(xml)
    tip = arm.make_data().site_xpos[arm.ee_site_id][:2]
    assert arm.contour_alpha0 == pytest.approx(math.atan2(tip[1], tip[0] - 0.2))
    assert arm.contour_phi0 == pytest.approx(float(np.sum(arm.home)))
    assert (arm.contour_step, arm.contour_steps) == (pytest.approx(math.radians(3)), 120)


CONVENTIONS = "(models/README.md lists the conventions)"
REFUSALS = [
    ('<site name="ee" pos="0.05 0 0"/>', "", "model has no site named 'ee' " + CONVENTIONS),
    ('<geom name="obstacle"', '<geom name="post"', "model has no geom named 'obstacle' " + CONVENTIONS),
    ('<site name="ccp1"', '<site name="cp1"', "model has no site named 'ccp1' (the configuration "
     "control points, models/README.md)"),
    ('<key name="home"', '<key name="start"', "model has no keyframe named 'home' " + CONVENTIONS),
    ('<position name="joint4" joint="joint4"', '<position name="motor4" joint="joint4"',
     "model has no actuator named 'joint4' " + CONVENTIONS),
    ('size="0.03 0.1"', 'size="0.03 0.05"', "geom 'obstacle' has half-height 0.05 m; it must be at least 0.1 m"),
    ('<numeric name="contour_steps" data="120"/>', '<numeric name="contour_steps" data="2.5"/>',
     "custom numeric 'contour_steps' must be a whole number in [1, 3600], it is 2.5"),
    # The obstacle centre as the paper prints it, (0, 0.2): its own θ0 is then far off the contour.
    ('pos="0.2 0 0" size="0.03 0.1"', 'pos="0 0.2 0" size="0.03 0.1"',
     "keyframe 'home' puts the tool tip at (0.2291, -0.0009), 282.9 mm from the contour start "
     "(0.0300, 0.2000); at most 2 mm"),
    ('data="15.707963267948966"', 'data="15.8"',
     "keyframe 'home' puts the tool at 178.97°, 6.30° from contour_phi0; at most 2°"),
    # Every number is finite and every place within 1 km, whatever reads it.
    ('<body name="link2" pos="0.12 0 0">', '<body name="link2" pos="nan 0 0">',
     "body 'link2' has a non-finite pos ([nan, 0.0, 0.0]); every number in the model must be finite"),
    ('<body name="link2" pos="0.12 0 0">', '<body name="link2" pos="2000 0 0">',
     "body 'link2' has pos [2000.0, 0.0, 0.0]; positions and sizes must be within 1000 m"),
    ('damping="0.01"', 'damping="inf"',
     "joint 'joint1' has a non-finite damping (inf); every number in the model must be finite"),
    ('<option timestep="0.002"', '<option timestep="-1"',
     "option timestep must be a positive number of seconds, it is -1"),
    ('integrator="implicitfast"/>', 'integrator="implicitfast" gravity="0 0 nan"/>',
     "option gravity must be finite, it is [0.0, 0.0, nan]"),
    ('<numeric name="contour_phi0" data="15.707963267948966"/>', '<numeric name="contour_phi0" data="-inf"/>',
     "custom numeric 'contour_phi0' must be finite, it is -inf"),
    ('<numeric name="contour_steps" data="120"/>', '<numeric name="contour_steps" data="3601"/>',
     "custom numeric 'contour_steps' must be a whole number in [1, 3600], it is 3601"),
    ('data="0.05235987755982989"', 'data="4"',
     "custom numeric 'contour_step' must be a non-zero angle of at most π rad, it is 4"),
    ('<visual>', '<size memory="100M"/>\n  <visual>',
     "the model asks for 100 MiB per simulation state (<size memory=... nuserdata=...>); at most 64 MiB"),
    # A home pose that already breaks the task: the model is to blame, not the first step of a method.
    ('pos="0.2 0 0" size="0.03 0.1"', 'pos="0.0791 -0.0009 0" size="0.15 0.1"',
     "keyframe 'home' puts link 1 102.17 mm into the obstacle; the task starts clear of it"),
    ('<geom type="capsule" size="0.005" contype="0"', '<geom type="capsule" size="0.01" contype="0"',
     "keyframe 'home' puts the tool 5.87 mm into the obstacle; at most 2 mm"),
]


@pytest.mark.parametrize(("old", "new", "message"), REFUSALS)
def test_refusal_names_the_problem(old, new, message):
    assert old in SEED_XML
    with pytest.raises(ModelError) as info:
        load_arm_from_string(SEED_XML.replace(old, new))
    assert str(info.value) == message


def test_contour_out_of_reach_is_refused():
    # A contour of radius 0.35 m through the home tool tip: its far side is beyond the links' reach.
    centre = (0.22912 - 0.35, -0.00093)
    xml = SEED_XML.replace('pos="0.2 0 0" size="0.03 0.1"', f'pos="{centre[0]} {centre[1]} 0" size="0.35 0.1"')
    with pytest.raises(ModelError, match=r"^contour leaves the arm's reach at step \d+: the wrist point is "
                       r"0\.3\d+ m from the base, links 1-3 reach 0\.0000 to 0\.3400 m$"):
        load_arm_from_string(xml)


def test_missing_file_and_malformed_xml(tmp_path):
    with pytest.raises(ModelError, match="^model file not found: .*nowhere.xml$"):
        load_arm(tmp_path / "nowhere.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><body></mujoco>")
    with pytest.raises(ModelError, match=r"^cannot load model .*bad\.xml: "):
        load_arm(bad)
