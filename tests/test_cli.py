"""The command line: bad input exits 2 with one line and writes nothing; the JSON record's figures
equal an independent recomputation from its own joint trajectory."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SEED_XML, five_link_xml

from mjredund import clearance, kinematics
from mjredund.cli import main
from mjredund.model import load_arm
from mjredund.task import pose_error, references

ROOT = Path(__file__).resolve().parents[1]
RECORD_KEYS = {"method", "model", "clearance_mode", "params", "seed", "joint_references", "total_joint_displacement",
             "max_position_error", "max_orientation_error", "min_ccp_clearance", "min_link_clearance",
             "solve_time", "step_times", "success", "message"}


def _run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize(("argv", "message"), [
    (["--method", "nope"],
     "run.py: error: unknown method 'nope'; valid: gpm-mxdc, gpm-rpf, ejm, ga, optimal, mink, pink, all"),
    (["--method", "ga", "--model", "missing.xml"], "run.py: error: model file not found: missing.xml"),
    (["--method", "ga", "--render", "--no-sim"], "run.py: error: --render shows the simulated motion; drop --no-sim"),
    (["--method", "ga", "--step-time", "0"],
     "run.py: error: --step-time must be a positive number of seconds, at most 10, it is 0"),
])
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, argv, message):
    out_json = tmp_path / "r.json"
    code, _, err = _run(capsys, *argv, "--json", str(out_json), "--quiet")
    assert code == 2
    assert err.strip() == message
    assert not out_json.exists()
    assert list(tmp_path.iterdir()) == []


def test_unusable_outputs_and_options_are_refused_before_any_work(capsys, tmp_path):
    (tmp_path / "taken").write_text("a file, not a folder")
    cases = [
        (["--no-sim", "--json", str(tmp_path)], f"run.py: error: --json must name a file, '{tmp_path}' is a folder"),
        (["--render", "--out", str(tmp_path / "taken" / "v")],
         f"run.py: error: --out: cannot write '{tmp_path / 'taken' / 'v'}': '{tmp_path / 'taken'}' is a file"),
        (["--no-sim", "--seed", "-1"], "run.py: error: --seed must be a whole number in [0, 2^63 - 1], it is -1"),
        (["--step-time", "0.001"], "run.py: error: step_time must be at least the model timestep 0.002 s, got 0.001"),
    ]
    for argv, message in cases:
        code, out, err = _run(capsys, "--method", "ga", *argv, "--quiet")
        assert code == 2 and err.startswith(message) and err.count("\n") == 1, (argv, err)
        assert out == ""  # refused before solving: no summary table


def test_models_that_break_the_conventions_exit_2(capsys, tmp_path):
    broken = tmp_path / "broken.xml"
    broken.write_text(SEED_XML.replace('pos="0.2 0 0" size="0.03 0.1"', 'pos="0 0.2 0" size="0.03 0.1"'))
    code, _, err = _run(capsys, "--method", "ga", "--model", str(broken), "--quiet")
    assert code == 2
    assert err.startswith("run.py: error: keyframe 'home' puts the tool tip at (0.2291, -0.0009), 282.9 mm")
    assert err.count("\n") == 1
    malformed = tmp_path / "malformed.xml"
    malformed.write_text("<mujoco><worldbody>")
    code, _, err = _run(capsys, "--method", "ga", "--model", str(malformed), "--quiet")
    assert code == 2 and err.startswith("run.py: error: cannot load model") and err.count("\n") == 1


def test_argparse_errors_are_one_line():
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "run.py"), "--method", "ga", "--clearance", "x"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "run.py: error: argument --clearance: invalid choice: 'x' (choose from 'ccp', 'links')"]


@pytest.mark.parametrize("mode", ["ccp", "links"])
def test_json_figures_equal_an_independent_recomputation(capsys, tmp_path, mode):
    path = tmp_path / "ga.json"
    code, out, _ = _run(capsys, "--method", "ga", "--no-sim", "--clearance", mode, "--json", str(path), "--quiet")
    assert code == 0, out
    rec = json.loads(path.read_text())
    assert RECORD_KEYS <= rec.keys()
    assert rec["method"] == "ga" and rec["clearance_mode"] == mode and rec["seed"] == 0 and rec["success"]
    arm = load_arm()
    q = np.array(rec["joint_references"])
    assert q.shape == (arm.contour_steps + 1, arm.n)
    np.testing.assert_array_equal(q[0], arm.home)
    # Recomputed here with the numpy closed forms; the record's figures come from MuJoCo.
    assert rec["total_joint_displacement"] == pytest.approx(np.abs(np.diff(q, axis=0)).sum(), rel=1e-12)
    err = pose_error(kinematics.tool_pose(arm, q), references(arm))[1:]
    assert rec["max_position_error"] == pytest.approx(np.abs(err[:, :2]).max(), abs=1e-12)
    assert rec["max_orientation_error"] == pytest.approx(np.abs(err[:, 2]).max(), abs=1e-12)
    assert rec["min_ccp_clearance"] == pytest.approx(clearance.ccp_distances(arm, q).min(), abs=1e-12)
    assert rec["min_link_clearance"] == pytest.approx(clearance.link_distances(arm, q)[:, :-1].min(), abs=1e-9)
    assert len(rec["step_times"]) == arm.contour_steps
    assert rec["solve_time"] == pytest.approx(sum(rec["step_times"]))
    assert "ga" in out and "yes" in out  # the summary table


def test_a_broken_requirement_exits_1_naming_the_step(capsys, tmp_path):
    # Links 20 mm thick: the 10 mm surface clearance of links mode cannot be kept all the way round.
    thick = tmp_path / "thick.xml"
    thick.write_text(SEED_XML.replace('<geom type="capsule" size="0.005" contype="1"',
                                      '<geom type="capsule" size="0.02" contype="1"'))
    path = tmp_path / "r.json"
    code, _, err = _run(capsys, "--method", "ga", "--model", str(thick), "--clearance", "links",
                        "--json", str(path), "--quiet")
    assert code == 1
    assert re.search(r"^ga: FAILED: step \d+: .*link clearance", err, re.M)
    rec = json.loads(path.read_text())
    assert rec["success"] is False and re.match(r"step \d+: ", rec["message"])
    assert len(rec["joint_references"]) == int(rec["message"].split()[1].rstrip(":"))
    # The steps it reached are still simulated and verified.
    assert len(rec["sim"]["qpos"]) == len(rec["joint_references"]) and rec["sim"]["contacts"] == 0


@pytest.mark.parametrize("tool", ["report", "sweep"])
def test_a_mujoco_gl_that_mujoco_refuses_is_one_line_for_every_tool(tmp_path, tool):
    """MuJoCo refuses an unknown backend when it is imported; a tool that imports it only later (the
    report, for its thumbnails) still says so as bad input, before it writes anything."""
    from report_db import make_db

    db = tmp_path / "db" / "runs.sqlite"
    db.parent.mkdir()
    make_db(db)
    before = sorted(p.name for p in db.parent.iterdir())
    env = {**os.environ, "MUJOCO_GL": "bogus"}
    args = ([str(db), "--out", str(tmp_path / "r")] if tool == "report" else
            ["--tasks", str(ROOT / "suites" / "paper.toml"), "--db", str(tmp_path / "x.sqlite")])
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / f"{tool}.py"), *args], capture_output=True,
                          text=True, env=env, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"{tool}.py: error: MuJoCo cannot start with MUJOCO_GL=bogus (")
    assert proc.stderr.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["db"]
    assert sorted(p.name for p in db.parent.iterdir()) == before


@pytest.mark.parametrize("backend", ["glfw", "osmesa"])
def test_no_usable_gl_backend_is_one_line_naming_mujoco_gl(tmp_path, backend):
    # glfw needs a display and osmesa a library that these machines lack: neither may give a traceback.
    env = {**os.environ, "MUJOCO_GL": backend}
    env.pop("DISPLAY", None)
    proc = subprocess.run([sys.executable, str(ROOT / "scripts" / "run.py"), "--method", "gpm-rpf", "--render",
                           "--quiet", "--out", str(tmp_path / "v")], capture_output=True, text=True, env=env,
                          timeout=300)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and f"MUJOCO_GL={backend}" in lines[0] and "libegl1" in lines[0], proc.stderr
    assert not (tmp_path / "v").exists()


def test_all_on_a_five_link_arm_runs_the_strategies_and_skips_the_optimum(capsys, tmp_path):
    model = tmp_path / "planar5r.xml"
    model.write_text(five_link_xml())
    path = tmp_path / "all.json"
    code, out, err = _run(capsys, "--method", "all", "--model", str(model), "--clearance", "links", "--no-sim",
                          "--json", str(path))
    records = json.loads(path.read_text())
    assert [r["method"] for r in records] == ["gpm-mxdc", "gpm-rpf", "ejm", "ga", "mink", "pink"]
    assert "optimal: skipped: optimal needs redundancy n − m = 1, the task has 2" in err
    assert code == (0 if all(r["success"] for r in records) else 1)
    assert all(np.array(r["joint_references"]).shape[1] == 5 for r in records)


def test_optimal_alone_on_a_five_link_arm_is_bad_input(capsys, tmp_path):
    model = tmp_path / "planar5r.xml"
    model.write_text(five_link_xml())
    code, _, err = _run(capsys, "--method", "optimal", "--model", str(model), "--no-sim", "--quiet")
    assert code == 2
    assert err.startswith("run.py: error: the self-motion manifold is parameterised for one degree of redundancy")


def test_param_overrides_reach_the_solver_and_the_record(capsys, tmp_path):
    path = tmp_path / "r.json"
    code, _, _ = _run(capsys, "--method", "ejm", "--no-sim", "--param", "iteration=newton", "--json", str(path),
                      "--quiet")
    newton = json.loads(path.read_text())
    code2, _, _ = _run(capsys, "--method", "ejm", "--no-sim", "--json", str(path), "--quiet")
    default = json.loads(path.read_text())
    assert (code, code2) == (0, 0)
    assert newton["params"]["iteration"] == "newton" and default["params"]["iteration"] == "transpose"
    assert newton["total_joint_displacement"] != default["total_joint_displacement"]


@pytest.mark.parametrize(("argv", "message"), [
    (["--method", "ga", "--param", "foo=1"], "run.py: error: ga: unknown parameter 'foo'; valid: population, "),
    (["--method", "ga", "--param", "population=-3"],
     "run.py: error: ga: `population` must be an integer in [2, 10000], it is -3"),
    (["--method", "all", "--param", "elite=2"], "run.py: error: --param applies to one method; name it with --method"),
    (["--method", "ga", "--param", "elite"], "run.py: error: --param takes NAME=VALUE, not 'elite'"),
])
def test_bad_params_are_one_line_and_exit_2(capsys, argv, message):
    code, _, err = _run(capsys, *argv, "--no-sim", "--quiet")
    assert code == 2 and err.startswith(message) and err.count("\n") == 1


def _load_script(name: str):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_compare_names_each_failure_on_stderr_and_writes_the_readme_only_when_asked(capsys, tmp_path, monkeypatch):
    compare = _load_script("compare")
    # Links 25 mm thick: no configuration of the first step keeps links mode's 10 mm (the optimum finds
    # none), so every method fails there.
    thick = tmp_path / "thick.xml"
    thick.write_text(SEED_XML.replace('<geom type="capsule" size="0.005" contype="1"',
                                      '<geom type="capsule" size="0.025" contype="1"'))
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- reproduction:start -->\nold table\n<!-- reproduction:end -->\n")
    monkeypatch.setattr(compare, "ROOT", tmp_path)
    monkeypatch.setattr(compare, "METHODS", {"gpm-rpf": None})
    records_path = tmp_path / "records.json"
    code = compare.main(["--model", str(thick), "--json", str(records_path)])
    out, err = capsys.readouterr()
    records = json.loads(records_path.read_text())
    failed = [r for r in records if not r["success"]]
    assert code == 1 and any(r["clearance_mode"] == "links" for r in failed)
    assert re.findall(r"^gpm-rpf: FAILED: step \d+: .+$", err, re.M) == [f"gpm-rpf: FAILED: {r['message']}"
                                                                        for r in failed]
    assert "gpm-rpf" in out  # the table goes to stdout
    assert readme.read_text() == "intro\n<!-- reproduction:start -->\nold table\n<!-- reproduction:end -->\n"

    monkeypatch.setattr(compare, "run", lambda *a, **k: records)
    assert compare.main(["--model", str(thick), "--readme"]) == 1
    text = readme.read_text()
    assert "old table" not in text and "| gpm-rpf | links |" in text and failed[0]["message"] in text


def test_compare_on_a_spatial_arm_writes_its_own_table_without_the_papers_column(capsys, tmp_path, monkeypatch):
    compare = _load_script("compare")
    planar = "<!-- reproduction:start -->\nplanar table\n<!-- reproduction:end -->\n"
    readme = tmp_path / "README.md"
    readme.write_text(planar + "<!-- reproduction-panda:start -->\nold\n<!-- reproduction-panda:end -->\n")
    monkeypatch.setattr(compare, "ROOT", tmp_path)
    monkeypatch.setattr(compare, "METHODS", {"ejm": None})
    assert compare.main(["--model", str(ROOT / "models" / "panda.xml"), "--readme"]) == 0
    text = readme.read_text()
    assert text.startswith(planar) and "old" not in text
    block = text.split("<!-- reproduction-panda:start -->")[1]
    assert "paper" not in block and "| ejm | ccp |" in block and "| ejm | links |" in block
    assert "README.md: reproduction-panda table updated" in capsys.readouterr().out


@pytest.mark.parametrize("tool", ["run", "verify", "sweep", "report"])
def test_each_tool_under_the_mjredund_command_names_itself_so(capsys, tool):
    from mjredund import commands

    assert commands.main([tool, "--no-such-option"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"mjredund {tool}: error: ") and err.count("\n") == 1, err
    assert commands.main([tool, "--help"]) == 0
    assert capsys.readouterr().out.startswith(f"usage: mjredund {tool} ")


def test_mjredund_help_is_plain_text(capsys):
    from mjredund import commands

    assert commands.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "run, verify, sweep and report" in out
    assert not re.search(r"``|:func:|:class:", out), out


def test_video_caption_holds_a_part_way_method_to_the_optimum_over_the_same_steps():
    from mjredund.cli import video_caption

    # The optimum moves 0.1 rad per step over the first 5 steps and 1 rad per step over the last 5.
    q_opt = np.cumsum(np.r_[[[0.0, 0.0]], np.full((5, 2), 0.05), np.full((5, 2), 0.5)], axis=0)
    optimal = {"method": "optimal", "joint_references": q_opt.tolist(), "total_joint_displacement": 5.5,
               "success": True, "sim": {"min_link_clearance": 0.004}}
    # Stopped after 4 steps, moving 0.15 rad per step: ×1.5 the optimum's 0.4 rad over the same steps,
    # though its 0.6 rad is a ninth of the optimum's whole circle.
    q = np.cumsum(np.r_[[[0.0, 0.0]], np.full((4, 2), 0.075)], axis=0)
    part_way = {"method": "mink", "joint_references": q.tolist(), "total_joint_displacement": 0.6,
                "success": False, "sim": {"min_link_clearance": 0.0059}}
    assert video_caption(part_way, optimal) == "mink: Σ|Δθ| 0.60 rad (×1.50 in 4 steps), min link 5.9 mm, FAILED"
    whole = {**part_way, "method": "ga", "joint_references": (2 * q_opt).tolist(), "total_joint_displacement": 11.0,
             "success": True}
    assert video_caption(whole, optimal) == "ga: Σ|Δθ| 11.00 rad (×2.00), min link 5.9 mm, ok"
    assert video_caption(part_way, None) == "mink: Σ|Δθ| 0.60 rad, min link 5.9 mm, FAILED"
