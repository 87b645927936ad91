"""Spatial suites: generated seven-joint tasks load, start at a valid home, respect their families, and are
byte-identical for the same file; a bad suite file gets one line; the tilted contour keeps the tool on the
inward normal."""

from __future__ import annotations

import dataclasses
import hashlib
import math
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from mjredund import spatial_suites as ss
from mjredund.arms import load_any
from mjredund.errors import MjRedundError, ModelError
from mjredund.spatial_task import SpatialArm, SpatialProblem, load_spatial_arm, spatial_arm
from mjredund.suites import Task

MODELS = Path(__file__).parents[1] / "models"
SMALL = """
name = "small"
seed = 5
count = 10
steps = 12

[[family]]
name = "panda"
post_distance = {uniform = [0.4, 0.5]}
post_bearing_deg = {uniform = [-20, 30]}
tilt_deg = {uniform = [0, 20]}
tilt_azimuth_deg = {uniform = [-180, 180]}
roll_deg = {uniform = [-45, 45]}
distractors = {choice = [0, 1, 2]}
distractor_kind = {choice = ["sphere", "box", "post"]}
home = "widest"

[[family]]
name = "iiwa"
arm = "iiwa"
post_distance = {uniform = [0.65, 0.75]}
post_bearing_deg = 0.0
contour_height = 0.45
start_deg = {uniform = [-30, 30]}
step_deg = {choice = [-3.0, 3.0]}
distractors = 1
distractor_kind = "sphere"
"""


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "small.toml"
    path.write_text(SMALL)
    return path, ss.run(path)


def test_the_same_file_gives_the_same_texts(small):
    path, gen = small
    again = ss.generate(path)
    assert [t.model for t in again] == [t.model for t in gen.tasks]
    assert len({t.task_id for t in gen.tasks}) == len(gen.tasks)


def test_the_first_texts_hash_does_not_depend_on_the_process(small):
    path, gen = small
    code = ("import hashlib, sys; from mjredund import spatial_suites as ss; "
            "print(hashlib.sha256(ss.generate(sys.argv[1])[0].model.encode()).hexdigest())")
    out = subprocess.run([sys.executable, "-c", code, str(path)], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == hashlib.sha256(gen.tasks[0].model.encode()).hexdigest()


def test_task_id_is_the_planar_tasks(small):
    task = small[1].tasks[0]
    assert task.task_id == Task(task.name, task.model, 7).task_id


def test_every_task_loads_and_starts_at_a_valid_home(small, tmp_path):
    _, gen = small
    assert len(gen.tasks) == 10 and gen.draws >= 10
    for task, path in zip(gen.tasks, ss.write_models(gen.tasks, tmp_path), strict=True):
        arm = load_any(path)
        assert isinstance(arm, SpatialArm) and arm.n == 7
        assert task.model.count(f'<mujoco model="{task.arm_name}">') == 1
        assert ss.home_violation(arm, arm.home) is None
        for mode in ("ccp", "links"):
            start = np.stack([arm.home, arm.home])
            assert SpatialProblem(arm, mode).first_violation(start, first_step=0, partial=True) is None
        assert ss._spare(arm, arm.home[None])[0] >= task.params["home_margin"] - 1e-12


def test_a_home_far_off_reference_0_is_caught(small):
    arm = small[1].tasks[0].arm()
    assert ss.home_violation(arm, arm.home + 0.05) is not None


def test_families_are_respected(small):
    _, gen = small
    by = {t.family: [] for t in gen.tasks}
    for t in gen.tasks:
        by[t.family].append(t)
    assert len(by["panda"]) == 5 and len(by["iiwa"]) == 5
    for t in by["panda"]:
        p, arm = t.params, t.arm()
        assert t.arm_name == "panda" and 0.4 <= p["post_distance"] <= 0.5 and -20 <= p["post_bearing_deg"] <= 30
        assert 0 <= p["tilt_deg"] <= 20 and -45 <= p["roll_deg"] <= 45 and p["distractors"] in (0, 1, 2)
        c = arm.contour
        assert c.steps == 12 and math.isclose(c.tilt, math.radians(p["tilt_deg"]), abs_tol=1e-12)
        assert math.isclose(c.roll, math.radians(p["roll_deg"]), abs_tol=1e-12)
        assert len(arm.obstacles) == 2 + p["distractors"]  # the post, the table and the distractors
        kind = {"sphere": "sphere", "box": "box", "post": "cylinder"}[p["distractor_kind"]]
        assert [o.kind for o in arm.obstacles[1:-1]] == [kind] * p["distractors"]
    for t in by["iiwa"]:
        p, arm = t.params, t.arm()
        assert t.arm_name == "iiwa" and 0.65 <= p["post_distance"] <= 0.75 and p["step_deg"] in (-3.0, 3.0)
        assert arm.contour.tilt == 0 and len(arm.obstacles) == 3
        post = arm.obstacles[0]
        np.testing.assert_allclose(np.hypot(*post.pos[:2]), p["post_distance"], atol=1e-12)


def test_widest_is_the_clearest_by_the_guards_the_self_motion_moves(small):
    task = next(t for t in small[1].tasks if t.params["home"] == "widest")
    arm = task.arm()
    ref = arm.contour.references()[0]
    q = ss._solver("panda").self_motion(ref[:3], ref[3:].reshape(3, 3), ss.SAMPLES).q
    dist = ss._guard_distances(arm, q)
    moving = {noun: np.ptp(v, axis=0) > 1e-9 for noun, v in dist.items()}
    # The hand's capsule (the last guard) keeps its distances along the whole set, the tool's pose fixes
    # them: ranking by them would tie every configuration. Links 2 … 6 move. Columns: guard-major pairs.
    pairs = moving["link"].reshape(len(arm.guarded_link_geom_ids), len(arm.obstacles))
    assert not pairs[-1].any() and pairs[1:-1].any(axis=1).all()
    clear = ss._margins(dist) >= task.params["home_margin"]
    home = ss._margins(ss._guard_distances(arm, arm.home[None]), moving)[0]
    assert clear.sum() > 1 and home == pytest.approx(ss._margins(dist, moving)[clear].max(), abs=1e-12)


def test_the_start_faces_the_base_at_start_0(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('count = 1\nsteps = 5\narm = "iiwa"\npost_distance = 0.71\ncontour_height = 0.45\n'
                    'post_bearing_deg = 30.0\nstart_deg = 0.0\n')
    arm = ss.generate(path)[0].arm()
    tip = arm.contour.references()[0, :3]
    post = arm.obstacles[0].pos
    towards_base = -post[:2] / np.linalg.norm(post[:2])
    np.testing.assert_allclose((tip[:2] - post[:2]) / np.linalg.norm(tip[:2] - post[:2]), towards_base, atol=1e-9)


@pytest.mark.parametrize("text, message", [
    ("count = 2\nbogus = 1\n", r"unknown key 'bogus'"),
    ("count = 2\n[[family]]\nname = 'f'\nstandof = 0.01\n", r"family 'f': unknown key 'standof'"),
    ("count = 2\npost_radius = {uniform = [0.05, 0.02]}\n", r"'post_radius': uniform takes \[low, high\]"),
    ("count = 2\nstandoff = 0.5\n", r"'standoff' must be a number in \[0, 0.1\], it is 0.5"),
    ("count = 2\narm = 'ur5'\n", r"'arm' must be one of panda, iiwa, it is 'ur5'"),
    ("count = 2\n[[family]]\narm = {choice = ['panda', 'kuka']}\n", r"'arm' must be one of panda, iiwa"),
    ("count = 2\ndistractors = 3\n", r"'distractors' must be a whole number in \[0, 2\]"),
    ("count = 2\nstep_deg = {uniform = [-3, 3]}\n", r"'step_deg': uniform \[low, high\] must not contain 0"),
    ("count = 0\n", r"'count' must be a whole number in \[1, 10000\]"),
    ("count = [\n", r"not valid TOML"),
])
def test_a_bad_suite_file_gets_one_line(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(MjRedundError, match=message) as err:
        ss.read_suite(path)
    assert "\n" not in str(err.value) and str(err.value).startswith(str(path))


def test_a_family_that_yields_nothing_is_refused(tmp_path):
    path = tmp_path / "far.toml"
    path.write_text('name = "far"\ncount = 1\npost_distance = 1.5\n')
    with pytest.raises(MjRedundError, match=r"^suite 'far': family 'family1' yields almost no usable task"):
        ss.generate(path)


# --- the tilted contour ----------------------------------------------------------------------------------

def test_the_flagship_references_keep_their_bits():
    # sha256 of each flagship contour's references before the contour could tilt.
    want = {"panda": "a3f07aeefd1880eadf45e33655946d87eed5c42556397def001b86c5a986c9f4",
            "iiwa": "7a8a8ed818ac89709addc6d631c6f02d5ef6bd7cb1006519c2b80d431d8821c0"}
    for name, digest in want.items():
        refs = load_spatial_arm(MODELS / f"{name}.xml").contour.references()
        assert hashlib.sha256(refs.tobytes()).hexdigest() == digest


def _tilted(tmp_path, tilt_deg=20.0, roll_deg=30.0):
    path = tmp_path / "t.toml"
    path.write_text(f'count = 1\nsteps = 20\ntilt_deg = {tilt_deg}\ntilt_azimuth_deg = 70.0\n'
                    f'roll_deg = {roll_deg}\n')
    return ss.generate(path)[0].arm()


def test_the_tilted_contour_keeps_the_tool_on_the_inward_normal(tmp_path):
    arm = _tilted(tmp_path)
    c = arm.contour
    post = arm.obstacles[0]
    axis = post.rot[:, 2]
    assert math.isclose(math.degrees(math.acos(axis[2])), 20.0, abs_tol=1e-9)
    refs = SpatialProblem(arm).pose_references
    pos, rot = refs[:, :3], refs[:, 3:].reshape(-1, 3, 3)
    centre = np.array([*c.centre, c.height])
    # The centre on the post's axis; the tips on the circle about it, in the plane square to the axis.
    off_axis = (centre - post.pos) - ((centre - post.pos) @ axis) * axis
    np.testing.assert_allclose(off_axis, 0.0, atol=1e-12)
    rel = pos - centre
    np.testing.assert_allclose(rel @ axis, 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), post.size[0] + 0.005, atol=1e-12)
    # The tool's z along the inward normal, its x turned by the roll from down the axis.
    z = rot[:, :, 2]
    np.testing.assert_allclose(z, -rel / np.linalg.norm(rel, axis=1, keepdims=True), atol=1e-12)
    down = -axis
    want_x = math.cos(c.roll) * down + math.sin(c.roll) * np.cross(z, down)
    np.testing.assert_allclose(rot[:, :, 0], want_x, atol=1e-12)
    np.testing.assert_allclose(rot @ np.swapaxes(rot, 1, 2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12)
    # Each step turns the polar angle about the axis by contour_step.
    turn = np.einsum("ki,ki->k", np.cross(rel[:-1], rel[1:]), np.broadcast_to(axis, rel[1:].shape))
    np.testing.assert_allclose(np.arcsin(turn / np.linalg.norm(rel[0]) ** 2), c.step, atol=1e-12)


@pytest.mark.parametrize("numbers, message", [
    ('<numeric name="contour_tilt" data="2"/>',
     r"^custom numeric 'contour_tilt' must be in \[0, π/2\) \[rad\], it is 2$"),
    ('<numeric name="contour_tilt" data="0.2"/>',
     r"^geom 'obstacle' must be a cylinder along the contour's axis \(tilted 0.2 rad\) in the world body"),
    ('<numeric name="contour_tilt_azimuth" data="0.1 0.2"/>', r"^custom numeric 'contour_tilt_azimuth' must hold one"),
])
def test_a_bad_tilt_gets_one_line(numbers, message):
    flagship = (MODELS / "panda.xml").read_text()
    text = flagship.replace('<text name="obstacles"', numbers + '\n    <text name="obstacles"')
    with pytest.raises(ModelError, match=message) as err:
        spatial_arm(mujoco.MjModel.from_xml_string(text))
    assert "\n" not in str(err.value)


def test_a_sweep_reads_a_spatial_suite_as_tasks_of_its_arms(small, tmp_path):
    from mjredund import suites

    path, generation = small
    tasks, gen = suites.load_tasks(path)
    assert suites.is_spatial_suite(path) and not suites.is_spatial_suite(MODELS.parent / "suites" / "standard.toml")
    assert [(t.task_id, t.name, t.spatial_arm, t.n_joints) for t in tasks] == [
        (t.task_id, t.name, t.arm_name, 7) for t in generation.tasks]
    assert gen.draws >= len(tasks)
    far = tmp_path / "far.toml"
    far.write_text('name = "far"\ncount = 1\npost_distance = 1.5\n')  # no arm key: the Panda, spatial still
    assert suites.is_spatial_suite(far)


LOOKAHEAD = """
name = "ahead"
seed = 3
count = 2
home = "lookahead"

[[family]]
name = "iiwa"
arm = "iiwa"
post_distance = 0.71
contour_height = 0.45
steps = 20
"""


def test_lookahead_homes_follow_the_whole_contour_and_others_stop_where_the_ranges_end(tmp_path):
    path = tmp_path / "ahead.toml"
    path.write_text(LOOKAHEAD)
    gen = ss.run(path)
    assert [t.task_id for t in gen.tasks] == [t.task_id for t in ss.run(path).tasks]
    arm = gen.tasks[0].arm()
    refs = arm.contour.references()
    solver = ss._solver("iiwa")
    motion = solver.self_motion(refs[0, :3], refs[0, 3:].reshape(3, 3), ss.SAMPLES)
    home = int(np.argmin(np.abs(motion.q - arm.home).max(axis=1)))
    reached = ss.followed(solver, refs, motion, np.arange(len(motion.q)))
    assert np.abs(motion.q[home] - arm.home).max() < 1e-9 and reached[home] == len(refs) - 1
    # A contour cut short is followed as far as it goes: the count is where each path ends, not a score.
    short = ss.followed(solver, refs[:8], motion, np.arange(len(motion.q)))
    np.testing.assert_array_equal(short, np.minimum(reached, 7))
    # A start off the set (every joint turned by 2 JUMP) finds no configuration of step 1 near it.
    off = dataclasses.replace(motion, q=motion.q + 2 * ss.JUMP)
    assert not ss.followed(solver, refs, off, np.arange(len(motion.q))).any()


def test_a_spatial_suite_says_how_far_its_generation_is(small, monkeypatch):
    from mjredund import suites

    monkeypatch.setattr(suites, "_PROGRESS_FIRST", 0.0)
    monkeypatch.setattr(suites, "_PROGRESS_EVERY", 0.0)
    path, generation = small
    lines = []
    tasks, _ = suites.load_tasks(path, progress=lines.append)
    assert len(tasks) == 10 and lines[0] == "suite small: 0 of 10 tasks from 0 draws, 0 s"
    assert len(lines) == generation.draws and lines[-1].startswith(f"suite small: 9 of 10 tasks from "
                                                                  f"{generation.draws - 1} draws, ")
