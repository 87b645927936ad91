"""Path and executed-motion files: every format reads the same path bit for bit, bad files are refused
with one line, and a written motion reads back with MuJoCo's own figures."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mjredund import trajectory
from mjredund.errors import MjRedundError
from mjredund.simulate import rollout
from mjredund.solvers import get_method
from mjredund.task import Problem
from mjredund.verify import verify_rollout


@pytest.fixture(scope="module")
def path(arm):
    """A complete path k = 0 … K: gpm-rpf's in ccp mode."""
    result = get_method("gpm-rpf").solve(Problem(arm))
    assert result.success
    return result.q


def test_every_format_reads_the_same_path_bit_for_bit(arm, path, tmp_path):
    trajectory.write_path_csv(tmp_path / "p.csv", arm, path)
    np.save(tmp_path / "p.npy", path)
    np.savez(tmp_path / "p.npz", joint_references=path)
    (tmp_path / "p.json").write_text(json.dumps({"joint_references": path.tolist()}))
    for suffix in trajectory.SUFFIXES:
        assert np.array_equal(trajectory.read_path(tmp_path / f"p{suffix}", arm), path), suffix


@pytest.mark.parametrize(("write", "message"), [
    (lambda p: np.savez(p, q=np.zeros(3)), "no array 'joint_references' (it holds q)"),
    (lambda p: np.savez(p, joint_references=np.array([["a", "b"]])), "the path must be an array of numbers"),
    (lambda p: np.savez(p, joint_references=np.array([[None]], dtype=object)), "not a numpy file"),
    (lambda p: p.write_bytes(b"not a zip"), "not a numpy file"),
])
def test_bad_numpy_files_are_refused_in_one_line(arm, tmp_path, write, message):
    target = tmp_path / "bad.npz"
    write(target)
    with pytest.raises(MjRedundError) as exc:
        trajectory.read_path(target, arm)
    assert message in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize(("record", "message"), [
    ([{"joint_references": []}], "holds 1 records; verify one record at a time"),
    ({"method": "x"}, "not a result record (no 'joint_references')"),
    ({"joint_references": [[0.72, 5.49, 5.55, True]]}, "row 0, column joint4: True is not a number"),
    ({"joint_references": [[0.72, 5.49, 5.55]]}, "row 0 has 3 columns, the model has 4 joints"),
])
def test_bad_records_are_refused_in_one_line(arm, tmp_path, record, message):
    target = tmp_path / "r.json"
    target.write_text(json.dumps(record))
    with pytest.raises(MjRedundError) as exc:
        trajectory.read_path(target, arm)
    assert str(exc.value) == f"{target}: {message}"


def test_an_infinite_angle_names_its_row_and_column(arm, path, tmp_path):
    q = path.copy()
    q[17, 2] = np.inf
    np.save(tmp_path / "p.npy", q)
    with pytest.raises(MjRedundError) as exc:
        trajectory.read_path(tmp_path / "p.npy", arm)
    assert str(exc.value) == f"{tmp_path / 'p.npy'}: row 17, column joint3: inf is not a finite angle"


def test_an_executed_motion_reads_back_with_mujocos_figures(arm, path, tmp_path):
    ro = rollout(arm, path[:30])
    written = trajectory.write_executed(tmp_path / "run.npz", arm, ro, "links")
    back = trajectory.read_executed(written, arm)
    for key in ("q_refs", "time", "qpos", "qvel", "ctrl", "tool_pose", "link_distances", "contacts"):
        assert np.array_equal(getattr(back, key), getattr(ro, key)), key
    assert back.step_time == ro.step_time
    with np.load(written) as f:
        assert np.array_equal(f["min_link_distance"], ro.link_distances[:, :-1].min(axis=1))
        assert np.array_equal(f["contact_count"], ro.contacts[:, :-1].sum(axis=1))
        assert str(f["clearance_mode"]) == "links" and len(str(f["model_sha256"])) == 64
    # It is graded like the rollout itself.
    problem = Problem(arm, "links")
    a = verify_rollout(arm, back, "links", problem.references[:30])
    b = verify_rollout(arm, ro, "links", problem.references[:30])
    assert (a.ok, a.message, a.min_link_clearance) == (b.ok, b.message, b.min_link_clearance)


@pytest.mark.parametrize(("key", "edit", "message"), [
    ("qpos", lambda a: a.__setitem__(5, a[5] + 1e-3), "recorded 'tool_pose' at t = 0.010 s"),
    ("contacts", lambda a: a.__setitem__((40, 2), 1), "recorded 'contacts' at t = 0.080 s"),
    ("interpolation", None, "interpolation 'linear', this verifier grades"),
    ("time", None, "'time' must be the "),
])
def test_an_edited_executed_motion_is_refused(arm, path, tmp_path, key, edit, message):
    written = trajectory.write_executed(tmp_path / "run.npz", arm, rollout(arm, path[:5]), "ccp")
    with np.load(written) as f:
        arrays = {k: f[k].copy() for k in f.files}
    if key == "interpolation":
        arrays[key] = np.array("linear")
    elif key == "time":
        arrays[key] = arrays[key][:-1]
    else:
        edit(arrays[key])
    np.savez(tmp_path / "edited.npz", **arrays)
    with pytest.raises(MjRedundError) as exc:
        trajectory.read_executed(tmp_path / "edited.npz", arm)
    assert message in str(exc.value)
