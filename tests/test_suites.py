"""Suites: generated models are valid, byte-identical for the same file, and honest about feasibility."""

from __future__ import annotations

import hashlib
import math

import numpy as np
import pytest

from mjredund import clearance, suites
from mjredund.errors import MjRedundError
from mjredund.model import DEFAULT_MODEL, load_arm_from_string
from mjredund.task import DEFAULT_D0, references

MIXED = """
name = "mixed"
seed = 3
count = 6
contour_steps = 6
link_length = {uniform = [0.08, 0.12]}
obstacle_radius = {uniform = [0.02, 0.04]}
contour_start_deg = {uniform = [0, 360]}
tool_angle_deg = {uniform = [-30, 30]}

[[family]]
name = "four"
joints = 4
ccp_position = {uniform = [0.3, 0.7]}

[[family]]
name = "more"
joints = {choice = [5, 6]}
link_length = {uniform = [0.06, 0.09]}
"""


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    path = tmp_path_factory.mktemp("suite") / "mixed.toml"
    path.write_text(MIXED)
    return path


def test_the_same_suite_file_gives_byte_identical_models(mixed, tmp_path):
    first = suites.generate(suites.read_suite(mixed)).tasks
    copy = tmp_path / "copy.toml"
    copy.write_text(mixed.read_text())
    second = suites.generate(suites.read_suite(copy)).tasks
    assert [t.model for t in first] == [t.model for t in second]
    assert len({t.task_id for t in first}) == len(first) == 6
    other = suites.generate(suites.read_suite(_edited(mixed, tmp_path, "seed = 3", "seed = 4"))).tasks
    assert not {t.model for t in other} & {t.model for t in first}


def _edited(path, tmp_path, old, new):
    out = tmp_path / f"edited-{hashlib.sha1(new.encode()).hexdigest()[:6]}.toml"
    text = path.read_text()
    assert old in text
    out.write_text(text.replace(old, new))
    return out


def test_generated_models_follow_the_conventions(mixed):
    tasks = suites.generate(suites.read_suite(mixed)).tasks
    assert [t.n_joints for t in tasks][:3] == [4, 4, 4] and {t.n_joints for t in tasks[3:]} <= {5, 6}
    for t in tasks:
        arm = load_arm_from_string(t.model, t.name)  # the loader's every check
        assert arm.n == t.n_joints >= 4
        assert arm.contour_steps == 6 and math.isclose(arm.contour_step, math.radians(3))
        # One CCP per link that is neither the first nor the tool.
        assert list(arm.ccp_links) == list(range(1, arm.n - 1))
        # The home meets the start pose exactly and keeps both modes' clearance plus the margin.
        ref = references(arm)[0]
        tip = arm.make_data().site_xpos[arm.ee_site_id][:2]
        assert np.allclose(tip, ref[:2], atol=1e-9)
        margin = suites.FAMILY_KEYS["home_margin"]
        assert clearance.ccp_distances(arm, arm.home).min() >= DEFAULT_D0["ccp"] + margin - 1e-9
        assert clearance.link_distances(arm, arm.home)[:-1].min() >= DEFAULT_D0["links"] + margin - 1e-9


def test_ccps_sit_at_the_middle_of_their_links_by_default(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('count = 1\njoints = 5\nlink_length = {uniform = [0.06, 0.08]}\n')
    (task,) = suites.generate(suites.read_suite(path)).tasks
    arm = task.arm()
    assert np.allclose(arm.ccp_offsets, arm.lengths[1:-1] / 2, atol=1e-6)


def test_the_paper_suite_is_the_seed_model():
    tasks, _ = suites.load_tasks(suites.Path(__file__).resolve().parents[1] / "suites" / "paper.toml")
    assert len(tasks) == 1
    assert tasks[0].model == DEFAULT_MODEL.read_text()
    (from_file,), _ = suites.load_tasks(DEFAULT_MODEL)
    assert from_file.task_id == tasks[0].task_id


def test_a_folder_of_models_is_a_suite(mixed, tmp_path):
    tasks = suites.generate(suites.read_suite(mixed)).tasks
    suites.write_models(tasks[:2], tmp_path / "models")
    again, _ = suites.load_tasks(tmp_path / "models")
    assert [t.task_id for t in again] == [t.task_id for t in tasks[:2]]


def test_feasible_only_keeps_drawing_and_counts_what_it_threw_away(tmp_path):
    # A tool 40° off the radial direction sinks into the obstacle at every pose: no path in any mode.
    path = tmp_path / "hard.toml"
    path.write_text('seed = 5\ncount = 2\nfeasible_only = true\ncontour_steps = 6\n'
                    'tool_angle_deg = {choice = [0, 40]}\ncontour_start_deg = {uniform = [0, 360]}\n')
    gen = suites.generate(suites.read_suite(path))
    assert len(gen.tasks) == 2
    for t in gen.tasks:
        assert set(t.feasible) == {"ccp", "links"} and any(t.feasible.values())
        for mode, ok in t.feasible.items():
            assert (t.optimum[mode] is not None) == ok
    assert gen.draws == 2 + sum(gen.rejected.values())
    assert gen.rejected["infeasible in both modes"] >= 1
    assert 0 < gen.rejected_fraction < 1


@pytest.mark.parametrize("text, says", [
    ('count = 2\nlink_lenght = 0.1\n', "unknown key 'link_lenght'"),
    ('count = 2\njoints = 3\n', "'joints' must be a whole number in [4"),
    ('count = 2\njoints = {uniform = [4, 6]}\n', "use choice"),
    ('count = 2\nobstacle_radius = {normal = [0.03, 0.01]}\n', "uniform = [low, high]"),
    ('count = 2\nlink_length = {uniform = [0.2, 0.1]}\n', "low ≤ high"),
    ('count = -1\n', "'count' must be a whole number ≥ 0"),
    ('count = 10001\n', "above the 10000 tasks"),
    ('count = 2\n[[family]]\nweight = 0\n', "'weight' must be > 0"),
    ('name = "x"\n', "no tasks"),
    ('models = ["nowhere.xml"]\n', "model file not found"),
    ('count = 2\nfeasible_only = "yes"\n', "'feasible_only' must be true or false"),
    ('count = [2\n', "not valid TOML"),
])
def test_bad_suite_files_say_what_is_wrong(tmp_path, text, says):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(MjRedundError) as info:
        suites.read_suite(path)
    assert says in str(info.value) and "\n" not in str(info.value)


def test_weights_apportion_the_count_exactly():
    assert suites._apportion(10, [1, 1, 1]) == [4, 3, 3]
    assert suites._apportion(100, [0.6, 0.25, 0.15]) == [60, 25, 15]
    assert sum(suites._apportion(7, [2, 3, 5])) == 7
