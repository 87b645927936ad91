"""verify.py through its command line: anyone's path is graded exactly as run.py grades a method, broken
paths get the right exit status and message, and a recorded executed motion re-verifies to the same verdict."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from conftest import SEED_XML

from mjredund import cli, commands, selfmotion, task, verify_cli
from mjredund.model import load_arm
from mjredund.trajectory import write_path_csv

# Keys of the record that describe a solver rather than its path: not compared.
SOLVER_KEYS = {"method", "params", "solve_time", "step_times", "step_time_median", "step_time_p95", "iterations",
               "iterations_median", "source"}


def _verify(capsys, *argv):
    code = verify_cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _same_grading(a: dict, b: dict) -> None:
    assert {k: v for k, v in a.items() if k not in SOLVER_KEYS | {"sim"}} == \
           {k: v for k, v in b.items() if k not in SOLVER_KEYS | {"sim"}}
    assert {k: v for k, v in a["sim"].items() if k != "realtime_factor"} == \
           {k: v for k, v in b["sim"].items() if k != "realtime_factor"}


@pytest.fixture(scope="module")
def graded(tmp_path_factory):
    """gpm-rpf in ccp mode as run.py grades it: the record, the executed motion, and its path as CSV."""
    folder = tmp_path_factory.mktemp("graded")
    code = cli.main(["--method", "gpm-rpf", "--json", str(folder / "run.json"),
                     "--trajectory", str(folder / "run.npz"), "--quiet"])
    record = json.loads((folder / "run.json").read_text())
    write_path_csv(folder / "path.csv", load_arm(), record["joint_references"])
    return code, record, folder


def _edited_csv(tmp_path, arm, q, name="edited.csv"):
    return write_path_csv(tmp_path / name, arm, q)


def test_a_csv_of_our_solver_verifies_exactly_as_run_graded_it(capsys, graded, tmp_path):
    run_code, record, folder = graded
    code, out, _ = _verify(capsys, folder / "path.csv", "--json", tmp_path / "v.json", "--trajectory",
                           tmp_path / "v.npz")
    assert code == run_code
    mine = json.loads((tmp_path / "v.json").read_text())
    _same_grading(mine, record)
    assert mine["method"] == "path.csv" and mine["solve_time"] is None
    assert "path.csv" in out and "sim link mm" in out  # the summary table
    # The motion it wrote is the motion run.py wrote.
    with np.load(tmp_path / "v.npz") as a, np.load(folder / "run.npz") as b:
        assert all(np.array_equal(a[k], b[k]) for k in ("time", "qpos", "qvel", "ctrl", "link_distances"))


def test_the_json_record_itself_verifies_as_graded(capsys, graded, tmp_path):
    run_code, record, folder = graded
    code, _, _ = _verify(capsys, folder / "run.json", "--json", tmp_path / "v.json", "--quiet")
    assert code == run_code
    _same_grading(json.loads((tmp_path / "v.json").read_text()), record)


def test_executed_agrees_with_the_run_that_wrote_it(capsys, graded, tmp_path):
    run_code, record, folder = graded
    code, _, _ = _verify(capsys, "--executed", folder / "run.npz", "--json", tmp_path / "e.json", "--quiet")
    assert code == run_code
    _same_grading(json.loads((tmp_path / "e.json").read_text()), record)


def test_executed_from_another_model_is_refused(capsys, graded, tmp_path):
    _, _, folder = graded
    other = tmp_path / "other.xml"
    other.write_text(SEED_XML.replace('damping="0.01"', 'damping="0.02"'))
    code, out, err = _verify(capsys, "--executed", folder / "run.npz", "--model", other)
    assert code == 2 and out == ""
    assert re.fullmatch(r"verify\.py: error: .*run\.npz was recorded with another model \(sha256 [0-9a-f]{12}…, "
                        r".*other\.xml has [0-9a-f]{12}…\)\n", err)


def test_executed_whose_figures_do_not_follow_from_its_motion_is_refused(capsys, graded, tmp_path):
    _, _, folder = graded
    with np.load(folder / "run.npz") as f:
        arrays = {k: f[k] for k in f.files}
    arrays["link_distances"] = arrays["link_distances"].copy()
    arrays["link_distances"][100, 1] += 1e-3  # a link claimed 1 mm clearer at t = 0.2 s
    np.savez(tmp_path / "edited.npz", **arrays)
    code, _, err = _verify(capsys, "--executed", tmp_path / "edited.npz")
    assert code == 2
    assert err.startswith("verify.py: error: ") and len(err.splitlines()) == 1
    assert "recorded 'link_distances' at t = 0.200 s is not what MuJoCo computes from its qpos" in err


def folded_model_and_path(tmp_path):
    """A model and a path whose three references are all clear while the motion between the last two
    sweeps link 3 straight through the obstacle.

    Link 3 (0.16 m) is folded back along the tool (0.08 m) so that it reaches past a 0.5 mm obstacle the
    tool points at; the contour steps are tiny, so all references are one pose. A and B put link 3 4.9°
    either side of the tool: 1.4 mm clear, a 9.8° move of joint 4 apart; between them link 3 crosses the
    obstacle's centre. ccp2 sits near joint 3, far from the obstacle.
    """
    l1 = l2 = 0.12
    l3, l4, radius, delta = 0.16, 0.08, 0.0005, math.radians(4.9)
    wrist = np.array([0.06, 0.0])

    def configuration(side):
        j3 = wrist + l3 * np.array([math.cos(side * delta), math.sin(side * delta)])
        c2 = (j3 @ j3 - l1 * l1 - l2 * l2) / (2 * l1 * l2)
        t2 = -math.acos(c2)
        t1 = math.atan2(j3[1], j3[0]) - math.atan2(l2 * math.sin(t2), l1 + l2 * math.cos(t2))
        return np.array([t1, t2, math.pi + side * delta - t1 - t2, -math.pi - side * delta])

    a, b = configuration(1), configuration(-1)
    home = " ".join(repr(float(v)) for v in a)
    xml = (SEED_XML
           .replace('pos="0.2 0 0" size="0.03 0.1"', f'pos="{wrist[0] + l4 + radius} 0 0" size="{radius} 0.1"')
           .replace('<body name="link4" pos="0.10 0 0">', f'<body name="link4" pos="{l3} 0 0">')
           .replace('fromto="0 0 0 0.10 0 0"', f'fromto="0 0 0 {l3} 0 0"')
           .replace('<site name="ccp2" class="ccp" pos="0.05 0 0"/>', '<site name="ccp2" class="ccp" pos="0.01 0 0"/>')
           .replace('fromto="0 0 0 0.045 0 0"', f'fromto="0 0 0 {l4 - 0.005} 0 0"')
           .replace('<site name="ee" pos="0.05 0 0"/>', f'<site name="ee" pos="{l4} 0 0"/>')
           .replace('<numeric name="contour_alpha0" data="0"/>', "")
           .replace('<numeric name="contour_phi0" data="15.707963267948966"/>', "")
           .replace('data="0.05235987755982989"', 'data="1e-6"')
           .replace('<numeric name="contour_steps" data="120"/>', '<numeric name="contour_steps" data="2"/>')
           .replace('qpos="0.72 5.49 5.55 3.93" ctrl="0.72 5.49 5.55 3.93"', f'qpos="{home}" ctrl="{home}"'))
    model = tmp_path / "folded.xml"
    model.write_text(xml)
    return model, np.array([a, a, b])


def test_a_path_that_cuts_through_the_obstacle_between_two_clear_references_exits_1(capsys, tmp_path):
    model, q = folded_model_and_path(tmp_path)
    arm = load_arm(model)
    problem = task.Problem(arm, "ccp")
    assert problem.first_violation(q) is None  # every reference meets the task
    code, _, err = _verify(capsys, _edited_csv(tmp_path, arm, q), "--model", model, "--json", tmp_path / "r.json",
                           "--quiet")
    assert code == 1
    assert re.search(r"^edited\.csv: FAILED: simulation: link 3 touches the obstacle at t = 0\.\d+ s \(step 2\)",
                     err, re.M)
    record = json.loads((tmp_path / "r.json").read_text())
    assert record["min_link_clearance"] > 1e-3  # at the references
    # Between them link 3 passes the obstacle's centre: 5 mm deep (its radius and the capsule's).
    assert record["sim"]["min_link_clearance"] < -5e-3
    assert record["sim"]["min_link_clearance_step"] == 2


def _self_motion_shift(arm, q, k, degrees):
    """``q`` with reference k moved along its self-motion (pose kept exactly) until its largest joint
    change from reference k − 1 is ``degrees``."""
    ref = task.references(arm)[k]
    elbow = np.sign(math.remainder(q[k, 2], 2 * math.pi))

    def at(shift):
        c, ok = selfmotion.configurations(arm, ref, q[k, 0] + shift, elbow)
        assert ok
        c = c + 2 * np.pi * np.round((q[k] - c) / (2 * np.pi))
        return c, math.degrees(np.abs(c - q[k - 1]).max())

    low, high = 0.0, math.radians(15)
    for _ in range(60):  # bisection on the joint-1 shift
        mid = 0.5 * (low + high)
        low, high = (mid, high) if at(mid)[1] < degrees else (low, mid)
    out = q.copy()
    out[k] = at(high)[0]
    return out


def test_a_path_with_an_11_degree_jump_exits_1(capsys, graded, tmp_path):
    _, record, _ = graded
    arm = load_arm()
    q = _self_motion_shift(arm, np.array(record["joint_references"]), 40, 11.0)
    code, _, err = _verify(capsys, _edited_csv(tmp_path, arm, q), "--quiet")
    assert code == 1
    assert "edited.csv: FAILED: step 40: a joint jumps 11.0° (at most 10° between references)" in err


def test_a_path_off_the_contour_by_2_mm_exits_1(capsys, graded, tmp_path):
    _, record, _ = graded
    arm = load_arm()
    q = np.array(record["joint_references"])
    k = 60
    pose = task.references(arm)[k] + [0.0, 0.002, 0.0]
    moved, ok = selfmotion.configurations(arm, pose, q[k, 0], np.sign(math.remainder(q[k, 2], 2 * math.pi)))
    assert ok
    q[k] = moved + 2 * np.pi * np.round((q[k] - moved) / (2 * np.pi))
    code, _, err = _verify(capsys, _edited_csv(tmp_path, arm, q), "--quiet")
    assert code == 1
    assert re.search(r"^edited\.csv: FAILED: step 60: pose error \(-?0\.000 mm, 2\.000 mm, -?0\.000°\) exceeds ε_d$",
                     err, re.M)


@pytest.mark.parametrize(("rows", "message"), [
    (slice(0, -1), "edited.csv: 120 rows, the model's contour needs 121 (k = 0 … 120): 1 missing"),
    (np.r_[0:121, 120], "edited.csv: more than 121 rows, the model's contour needs 121 (k = 0 … 120)"),
])
def test_a_path_with_a_wrong_row_count_exits_2(capsys, graded, tmp_path, rows, message):
    _, record, _ = graded
    q = np.array(record["joint_references"])[rows]
    code, out, err = _verify(capsys, _edited_csv(tmp_path, load_arm(), q), "--json", tmp_path / "r.json")
    assert (code, out) == (2, "")
    assert err.startswith("verify.py: error: ") and err.rstrip("\n").endswith(message)
    assert len(err.splitlines()) == 1 and not (tmp_path / "r.json").exists()


@pytest.mark.parametrize(("edit", "message"), [
    (lambda lines: lines.__setitem__(4, lines[4] + ",0.1"), "line 5 (row 3): 5 columns, the header has 4"),
    (lambda lines: lines.__setitem__(4, lines[4].rsplit(",", 1)[0]), "line 5 (row 3): 3 columns, the header has 4"),
    (lambda lines: lines.__setitem__(7, "0.1,abc,0.2,0.3"), "line 8 (row 6), column joint2: 'abc' is not a number"),
    (lambda lines: lines.__setitem__(7, "0.1,0.2,nan,0.3"), "line 8 (row 6), column joint3: nan is not a finite angle"),
    (lambda lines: lines.__setitem__(9, ""), "line 10 (row 8): empty row"),
    (lambda lines: lines.__setitem__(0, "j1,j2,j3,j4"),
     "line 1 must be the header joint1,joint2,joint3,joint4, it is j1,j2,j3,j4"),
    (lambda lines: lines.__setitem__(1, "0.72,5.49,5.55,3.94"),
     "row 0, column joint4: 3.94 rad is not the model's home pose (3.93 rad)"),
])
def test_a_malformed_csv_exits_2_naming_row_and_column(capsys, graded, tmp_path, edit, message):
    _, _, folder = graded
    lines = (folder / "path.csv").read_text().splitlines()
    edit(lines)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    code, out, err = _verify(capsys, path)
    assert (code, out) == (2, "")
    assert err == f"verify.py: error: {path}: {message}\n"


def test_a_path_for_another_model_exits_2(capsys, graded, tmp_path):
    _, record, folder = graded
    other = tmp_path / "other.xml"
    other.write_text(SEED_XML.replace('damping="0.01"', 'damping="0.02"'))
    code, _, err = _verify(capsys, folder / "run.json", "--model", other)
    assert code == 2 and "run.json: the record was made with another model (sha256 " in err
    five = np.hstack([np.array(record["joint_references"]), np.zeros((121, 1))])
    np.save(tmp_path / "five.npy", five)
    code, _, err = _verify(capsys, tmp_path / "five.npy")
    assert code == 2
    assert err == f"verify.py: error: {tmp_path / 'five.npy'}: a path must have shape (K + 1, 4) for this model, " \
                  "it has (121, 5)\n"


@pytest.mark.parametrize(("argv", "message"), [
    ([], "verify.py: error: give a trajectory file TRAJ or --executed PATH.npz (one of them)"),
    (["--executed", "x.npz", "--step-time", "0.1"],
     "verify.py: error: --executed re-verifies a recorded motion: --step-time and --trajectory do not apply"),
    (["missing.csv"], "verify.py: error: trajectory file not found: missing.csv"),
    (["--executed", "missing.npz"], "verify.py: error: executed-motion file not found: missing.npz"),
])
def test_bad_invocations_exit_2_with_one_line(capsys, argv, message):
    code, out, err = _verify(capsys, *argv)
    assert (code, out, err) == (2, "", message + "\n")


def test_step_time_is_checked_against_the_model(capsys, graded):
    _, _, folder = graded
    code, _, err = _verify(capsys, folder / "path.csv", "--step-time", "0.001")
    assert code == 2 and err == "verify.py: error: step_time must be at least the model timestep 0.002 s, got 0.001\n"


def test_a_recording_is_re_verified_in_the_mode_it_was_made_in(capsys, tmp_path):
    code = cli.main(["--method", "gpm-rpf", "--clearance", "links", "--json", str(tmp_path / "run.json"),
                     "--trajectory", str(tmp_path / "run.npz"), "--quiet"])
    record = json.loads((tmp_path / "run.json").read_text())
    for source in (["--executed", tmp_path / "run.npz"], [tmp_path / "run.json"]):
        assert _verify(capsys, *source, "--json", tmp_path / "v.json", "--quiet")[0] == code
        mine = json.loads((tmp_path / "v.json").read_text())
        assert mine["clearance_mode"] == "links" and mine["d0"] == record["d0"]
        _same_grading(mine, record)
    # Asked for the other mode, it grades the same motion against that mode's requirement.
    _verify(capsys, "--executed", tmp_path / "run.npz", "--clearance", "ccp", "--json", tmp_path / "c.json")
    assert json.loads((tmp_path / "c.json").read_text())["clearance_mode"] == "ccp"


def test_mjredund_verify_is_verify_py(capsys, graded):
    _, _, folder = graded
    assert commands.main(["verify", str(folder / "path.csv"), "--quiet"]) == graded[0]
    assert commands.main(["verify", "missing.csv"]) == 2
    assert capsys.readouterr().err.endswith("mjredund verify: error: trajectory file not found: missing.csv\n")
