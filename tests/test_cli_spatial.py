"""The command line on the seven-joint arms: run.py solves, simulates and records the Panda's and the iiwa's
contour tasks; the record's figures equal an independent recomputation (chain.py's kinematics and
obstacles.py's distances); verify.py grades the path and the executed motion; a failing method exits 1
with its line, bad input exits 2 with one line and writes nothing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from mjredund import chain, cli, verify_cli
from mjredund.arms import load_any, problem_for
from mjredund.model import DEFAULT_MODEL, Arm
from mjredund.spatial_task import SpatialArm, load_spatial_arm

MODELS = Path(__file__).resolve().parents[1] / "models"
PANDA_XML = (MODELS / "panda.xml").read_text()


def _call(capsys, main, *argv):
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module", params=["panda", "iiwa"])
def solved(request, tmp_path_factory):
    """run.py --method ejm --param iteration=newton on one arm, simulated, with --json and --trajectory."""
    folder = tmp_path_factory.mktemp(request.param)
    model = MODELS / f"{request.param}.xml"
    record, motion = folder / "record.json", folder / "motion.npz"
    code = cli.main(["--model", str(model), "--method", "ejm", "--param", "iteration=newton", "--json", str(record),
                     "--trajectory", str(motion), "--quiet"])
    return code, model, record, motion


def test_load_any_reads_each_arm_by_its_conventions():
    assert isinstance(load_any(DEFAULT_MODEL), Arm)
    for name, steps in (("panda", 60), ("iiwa", 30)):
        arm = load_any(MODELS / f"{name}.xml")
        assert isinstance(arm, SpatialArm) and arm.n == 7
        assert problem_for(arm, "links").steps == steps and problem_for(arm, "links").d0 == 0.01


def test_the_record_of_a_spatial_arm_is_its_independent_recomputation(solved, capsys):
    code, model, record_path, _ = solved
    assert code == 0
    record = json.loads(record_path.read_text())
    arm = load_spatial_arm(model)
    q = np.array(record["joint_references"])
    refs = arm.contour.references()
    assert record["success"] and record["message"] == "ok" and record["sim"]["ok"]
    assert q.shape == (arm.contour.steps + 1, 7) and record["steps_completed"] == arm.contour.steps
    assert record["total_joint_displacement"] == pytest.approx(np.abs(np.diff(q, axis=0)).sum(), abs=1e-12)
    # The pose errors: the position's norm and the angle of R_dᵀR, from chain.py's kinematics.
    position, angle = [], []
    for qk, ref in zip(q[1:], refs[1:], strict=True):
        pos, rot = chain.tool_frame(arm.chain, qk)
        position.append(np.linalg.norm(pos - ref[:3]))
        cos = np.clip(0.5 * (np.trace(ref[3:].reshape(3, 3).T @ rot) - 1.0), -1.0, 1.0)
        angle.append(np.arccos(cos))
    assert record["max_position_error"] == pytest.approx(max(position), abs=1e-9)
    assert record["max_orientation_error"] == pytest.approx(max(angle), abs=1e-6)
    assert max(position) <= np.sqrt(3) * 1e-3 and max(angle) <= np.sqrt(3) * np.radians(0.1)
    # The clearances: obstacles.py's closed forms to every obstacle (the post and the table).
    links = arm.link_distances(q)
    assert record["min_ccp_clearance"] == pytest.approx(arm.ccp_distances(q).min(), abs=1e-9)
    assert record["min_link_clearance"] == pytest.approx(links[:, :-1].min(), abs=1e-6)
    assert record["min_link_clearance_step"] == int(np.unravel_index(np.argmin(links[:, :-1]), links[:, :-1].shape)[0])
    assert record["min_tool_clearance"] == pytest.approx(links[1:, -1].min(), abs=1e-6)
    assert len(arm.guarded_link_geom_ids) == 7  # every link guarded, the tool apart


def test_verify_grades_the_path_and_the_executed_motion_of_a_spatial_arm(solved, capsys, tmp_path):
    _, model, record_path, motion = solved
    with np.load(motion) as f:
        assert f["tool_pose"].shape[1] == 12 and f["link_distances"].shape[1] == 8
        assert np.array_equal(f["min_link_distance"], f["link_distances"][:, :7].min(axis=1))
    code, out, err = _call(capsys, verify_cli.main, record_path, "--model", model, "--quiet",
                           "--json", tmp_path / "v.json")
    assert (code, err) == (0, ""), err
    verified = json.loads((tmp_path / "v.json").read_text())
    recorded = json.loads(record_path.read_text())
    for key in ("max_position_error", "max_orientation_error", "min_ccp_clearance", "min_link_clearance"):
        assert verified[key] == recorded[key]
    code, out, err = _call(capsys, verify_cli.main, "--executed", motion, "--model", model, "--quiet")
    assert (code, err) == (0, ""), err
    assert out.splitlines()[-1].split()[-1] == "yes"
    # The motion of one arm on the other is refused in one line.
    other = MODELS / ("iiwa.xml" if model.name == "panda.xml" else "panda.xml")
    code, _, err = _call(capsys, verify_cli.main, "--executed", motion, "--model", other, "--quiet")
    assert code == 2 and err.startswith(f"verify.py: error: {motion}") and err.count("\n") == 1


def test_a_failing_method_on_the_panda_exits_1_with_its_line(capsys, tmp_path):
    code, out, err = _call(capsys, cli.main, "--model", MODELS / "panda.xml", "--method", "gpm-mxdc", "--no-sim",
                           "--quiet", "--json", tmp_path / "r.json")
    assert code == 1
    assert err == "gpm-mxdc: FAILED: step 38: link 4 touches the obstacle (-0.39 mm)\n"
    record = json.loads((tmp_path / "r.json").read_text())
    assert (record["failed_step"], record["failure_kind"]) == (38, "link_contact")


@pytest.mark.parametrize(("edit", "extra", "message"), [
    (('data="0.3"', 'data="0.9"'), [],
     "run.py: error: custom numeric 'contour_height' is 0.9 m; the post spans 0 to 0.8 m"),
    (("<option ", '<size memory="1G"/>\n  <option '), [],
     "run.py: error: the model asks for 1024 MiB per simulation state (<size memory=... nuserdata=...>); at most "
     "64 MiB"),
])
def test_bad_input_on_a_spatial_arm_is_one_line_exit_2_and_writes_nothing(capsys, tmp_path, edit, extra, message):
    model = tmp_path / "panda.xml"
    model.write_text(PANDA_XML.replace(*edit, 1) if edit[0] else PANDA_XML)
    out = tmp_path / "out"
    argv = ["--model", model, "--method", "ejm", *extra, "--json", out / "r.json", "--trajectory", out / "m.npz"]
    code, _, err = _call(capsys, cli.main, *argv, "--quiet")
    assert (code, err) == (2, message + "\n")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["panda.xml"]


def test_render_draws_a_spatial_arm(capsys, tmp_path):
    code, out, err = _call(capsys, cli.main, "--model", MODELS / "iiwa.xml", "--method", "gpm-rpf", "--render",
                           "--out", tmp_path, "--quiet")
    assert (code, err) == (0, "")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["gpm-rpf.mp4", "gpm-rpf.png"]
    assert all(p.stat().st_size > 10_000 for p in tmp_path.iterdir())


def test_all_methods_run_on_a_spatial_arm_and_each_failure_is_named(capsys, tmp_path):
    from mjredund.solvers import METHODS

    code, out, err = _call(capsys, cli.main, "--model", MODELS / "iiwa.xml", "--method", "all", "--no-sim",
                           "--json", tmp_path / "all.json")
    records = json.loads((tmp_path / "all.json").read_text())
    assert [r["method"] for r in records] == list(METHODS)
    assert "skipped" not in err
    failed = [r for r in records if not r["success"]]
    assert code == (1 if failed else 0)
    assert [line for line in err.splitlines() if ": FAILED: " in line] == [
        f"{r['method']}: FAILED: {r['message']}" for r in failed]


def test_verify_refuses_a_short_path_of_a_spatial_arm_in_one_line(capsys, tmp_path):
    from mjredund.trajectory import write_path_csv

    arm = load_spatial_arm(MODELS / "panda.xml")
    short = write_path_csv(tmp_path / "short.csv", arm, np.tile(arm.home, (40, 1)))
    code, _, err = _call(capsys, verify_cli.main, short, "--model", MODELS / "panda.xml", "--quiet")
    assert (code, err) == (2, f"verify.py: error: {short}: 40 rows, the model's contour needs 61 (k = 0 … 60): "
                              "21 missing\n")
