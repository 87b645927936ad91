"""The contract on hostile input files and names, one test per break: every size is refused before it is
allocated (in a subprocess whose address space is capped at 2 GiB, where an allocation past the cap is
"out of memory" instead of the bound's own line), every refusal is one line naming the problem, and a
path is graded, not blamed on the model."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SEED_XML

ROOT = Path(__file__).resolve().parents[1]
CAP = 2 * 2**30  # [bytes] of address space for a capped tool
_CAPPED = f"""
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({CAP}, {CAP}))
from mjredund.commands import run_tool
sys.exit(run_tool(sys.argv[1], sys.argv[2:]))
"""


def capped(tool: str, *argv: str, cwd: Path) -> subprocess.CompletedProcess:
    """``tool`` run in a subprocess that cannot allocate past CAP."""
    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("MJREDUND_TRACEBACK", None)
    return subprocess.run([sys.executable, "-c", _CAPPED, tool, *argv], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def assert_one_line(proc: subprocess.CompletedProcess, prog: str, message: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(f"{prog}: error: "), proc.stderr
    assert message in proc.stderr, proc.stderr
    assert "out of memory" not in proc.stderr and "internal error" not in proc.stderr


# A model's sizes are read from its text and its parsed spec, before MuJoCo compiles or allocates.
@pytest.mark.parametrize(("fragment", "message"), [
    ('<size nuserdata="2000000000"/>', "the model asks for 15259 MiB per simulation state"),
    ('<size memory="10G"/>', "the model asks for 10240 MiB per simulation state"),
    ('<size memory="0"/>', "<size memory=... nstack=...> gives 0 bytes per simulation state; at least 1 MiB"),
    ('<size nstack="2000000000"/>', "the model asks for 15259 MiB per simulation state"),
    ('<size nkey="100000000"/>', '<size nkey="100000000"> is above 1000'),
    ('<size njmax="100000000"/>', '<size njmax="100000000"> is above 1000'),
    ('<size nuser_geom="100000000"/>', "MiB of arrays (<size nuser_geom>: 4578 MiB); at most 256 MiB"),
    ('<asset><hfield name="h" nrow="30000" ncol="30000" size="1 1 1 1"/></asset>',
     "(hfield 'h': 3433 MiB); at most 256 MiB"),
    ('<worldbody><replicate count="10000000" offset="0 0 1"><geom size="0.01" contype="0" conaffinity="0"/>'
     '</replicate></worldbody>', '<replicate count="10000000"> makes more than 10000 copies'),
    ('<worldbody><flexcomp name="f" type="grid" count="21 21 21" spacing="0.1 0.1 0.1" dim="3"/></worldbody>',
     '<flexcomp count="21 21 21"> makes more than 1000 points'),
])
def test_model_sizes_are_refused_before_mujoco_allocates_them(tmp_path, fragment, message):
    model = tmp_path / "m.xml"
    model.write_text(SEED_XML.replace("</mujoco>", f"{fragment}\n</mujoco>"))
    work = tmp_path / "work"
    work.mkdir()
    proc = capped("run", "--method", "gpm-rpf", "--no-sim", "--quiet", "--model", str(model), cwd=work)
    assert_one_line(proc, "run.py", message)
    assert list(work.iterdir()) == []


# An array file's header and a CSV line are bounded before the data is read or split.
def test_a_compressed_array_bomb_is_refused_from_its_header(tmp_path):
    np.savez_compressed(tmp_path / "bomb.npz", joint_references=np.zeros((50_000_000, 4)))
    assert (tmp_path / "bomb.npz").stat().st_size < 2 * 2**20  # 1.6 GB of zeros in ~1.5 MB
    proc = capped("verify", "--quiet", "bomb.npz", cwd=tmp_path)
    assert_one_line(proc, "verify.py", "bomb.npz: joint_references: 50000000 rows, the model's contour needs 121")


def test_a_40_million_column_csv_line_is_refused_before_it_is_split(tmp_path):
    with (tmp_path / "wide.csv").open("w") as f:
        f.write("joint1,joint2,joint3,joint4\n" + "0.1," * 40_000_000 + "0.1\n")
    proc = capped("verify", "--quiet", "wide.csv", cwd=tmp_path)
    assert_one_line(proc, "verify.py", "wide.csv: line 2 is longer than 4096 characters")


# In-process runs of the tools, where the inputs are small.
def tool(capsys, name: str, *argv) -> tuple[int, str, str]:
    from mjredund.commands import run_tool

    code = run_tool(name, [str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def refused(capsys, name: str, *argv, message: str) -> None:
    code, out, err = tool(capsys, name, *argv)
    assert code == 2 and out == "", (out, err)
    assert err.count("\n") == 1 and err.startswith(f"{name}.py: error: "), err
    assert "internal error" not in err and message in err, err


@pytest.fixture(scope="module")
def record(tmp_path_factory):
    """gpm-rpf's record in ccp mode, references only (a path that meets every reference-level check)."""
    from mjredund import cli

    folder = tmp_path_factory.mktemp("record")
    assert cli.main(["--method", "gpm-rpf", "--no-sim", "--quiet", "--json", str(folder / "r.json")]) == 0
    return json.loads((folder / "r.json").read_text())


@pytest.fixture
def work(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    return tmp_path


# Verify grades the path, it does not blame the model for the motion the path asks for.
@pytest.mark.parametrize(("value", "message"), [
    (1000.0, "step 5: pose error"), (1e12, "step 5: pose error"), (-1e6, "step 5: pose error"),
    ("+200π", "step 5: a joint jumps 35999"),
])
def test_a_path_far_off_fails_at_its_first_broken_requirement(capsys, work, record, value, message):
    from mjredund.model import load_arm
    from mjredund.trajectory import write_path_csv

    q = np.array(record["joint_references"])
    q[5, 1] = q[5, 1] + 200 * math.pi if value == "+200π" else value
    write_path_csv(work / "path.csv", load_arm(), q)
    code, _, err = tool(capsys, "verify", "path.csv", "--quiet", "--json", "v.json")
    assert code == 1, err
    assert err.count("\n") == 1 and err.startswith(f"path.csv: FAILED: {message}"), err
    graded = json.loads((work / "v.json").read_text())
    assert graded["success"] is False and graded["failed_step"] == 5


# An empty --out is no folder.
def test_report_refuses_an_empty_out(capsys, work):
    from report_db import make_db

    make_db(work / "db.sqlite")
    before = sorted(p.name for p in work.iterdir())
    refused(capsys, "report", "db.sqlite", "--out", "", "--quiet", message="--out needs a path, it is empty")
    assert sorted(p.name for p in work.iterdir()) == before


# What used to be an internal error is a line naming the problem.
def _suite_of_random_bytes(path: Path) -> str:
    path.write_bytes(bytes(np.random.default_rng(13).integers(128, 256, 2000, dtype=np.uint8)))
    return "s.toml: not a text file (byte "


def _deep_toml(path: Path) -> str:
    path.write_text("count = 1\nlink_length = " + "[" * 100_000 + "]" * 100_000 + "\n")
    return "line 2: nested more than 64 deep"


@pytest.mark.parametrize("write", [_suite_of_random_bytes, _deep_toml])
def test_a_hostile_suite_file_is_one_line(capsys, work, write):
    message = write(work / "s.toml")
    refused(capsys, "sweep", "--tasks", "s.toml", "--methods", "ga", "--seeds", "0", "--db", "x.sqlite",
            "--quiet", message=message)
    assert not (work / "x.sqlite").exists()


@pytest.mark.parametrize(("text", "message"), [
    ('{"joint_references": ' + "[" * 100_000 + "]" * 100_000 + "}", "line 1: nested more than 64 deep"),
    ('{"joint_references": [], "seed": ' + "7" * 5000 + "}", "line 1: a number of more than 4300 digits"),
])
def test_a_hostile_verify_json_is_one_line(capsys, work, text, message):
    (work / "r.json").write_text(text)
    refused(capsys, "verify", "r.json", "--quiet", message=f"r.json: {message}")


@pytest.mark.parametrize(("out", "message"), [
    ("/proc/x", "'/proc' is the kernel's proc, not a place for files"),
    ("r" * 300, "bytes long; the file system allows 255"),
])
def test_report_refuses_an_out_it_cannot_make(capsys, work, out, message):
    from report_db import make_db

    make_db(work / "db.sqlite")
    refused(capsys, "report", "db.sqlite", "--out", out, "--quiet", message=message)
    assert sorted(p.name for p in work.iterdir()) == ["db.sqlite"]


# A suite's fields are checked up front, the message naming the field and its bound.
@pytest.mark.parametrize(("text", "message"), [
    ("count = 2\ncontour_steps = 100000\n", "'contour_steps' must be a whole number in [1, 3600], it is 100000"),
    ('name = "a\\u0000b"\ncount = 1\n', "'name' must be a plain name of 1 to 64 printable characters"),
    ('count = 1\n[[family]]\nname = "x\\ny"\n', "family 1's 'name' must be a plain name"),
    (f"count = 1\nseed = {2**63}\n", "'seed' must be a whole number in [0, 9223372036854775807]"),
])
def test_suite_fields_name_their_bound(capsys, work, text, message):
    (work / "s.toml").write_text(text)
    refused(capsys, "sweep", "--tasks", "s.toml", "--methods", "ga", "--seeds", "0", "--db", "x.sqlite",
            "--quiet", message=message)


# A recorded clearance mode is one of the modes, never a silent fallback to ccp.
@pytest.mark.parametrize("mode", ["bogus", 5])
def test_a_bogus_recorded_clearance_mode_is_refused(capsys, work, record, mode):
    (work / "r.json").write_text(json.dumps({**record, "clearance_mode": mode}))
    refused(capsys, "verify", "r.json", "--quiet", message=f"clearance_mode {mode!r} is not one of ccp, links")


def _executed_with(capsys, work: Path, record: dict, key: str, value: np.ndarray) -> None:
    """bad.npz: the executed motion of ``record``'s path with array ``key`` replaced by ``value``."""
    assert tool(capsys, "verify", "--quiet", "--trajectory", "m.npz", _record_csv(work, record))[0] == 0
    with np.load(work / "m.npz") as f:
        arrays = {k: f[k] for k in f.files}
    np.savez(work / "bad.npz", **{**arrays, key: value})


def test_a_bogus_mode_in_an_executed_motion_is_refused(capsys, work, record):
    _executed_with(capsys, work, record, "clearance_mode", np.array(5))
    refused(capsys, "verify", "--executed", "bad.npz", "--quiet",
            message="bad.npz: clearance_mode 5 is not one of ccp, links")


def _record_csv(work: Path, record: dict) -> str:
    from mjredund.model import load_arm
    from mjredund.trajectory import write_path_csv

    write_path_csv(work / "path.csv", load_arm(), record["joint_references"])
    return "path.csv"


# Names in report.md are text: no HTML runs, no table row splits.
PAYLOAD = "<img src=x onerror=alert(4)>\nsecond | line"


def test_report_escapes_names_in_markdown_and_html(capsys, work):
    import sqlite3

    from report_db import make_db

    make_db(work / "db.sqlite")
    con = sqlite3.connect(work / "db.sqlite")
    with con:
        con.execute("UPDATE tasks SET name = ?, suite = ? WHERE name = 'paper'", (PAYLOAD, PAYLOAD))
        con.execute("UPDATE runs SET method = ? WHERE method = 'ejm'", (PAYLOAD,))
        con.execute("UPDATE runs SET params = ? WHERE method = 'gpm-rpf' AND params LIKE '%0.3%'",
                    (json.dumps({"eta": PAYLOAD, "rho0": 0.02}),))
    con.close()
    code, _, err = tool(capsys, "report", "db.sqlite", "--out", "rep", "--quiet")
    assert code == 0, err
    md = (work / "rep" / "report.md").read_text()
    page = (work / "rep" / "index.html").read_text()
    assert "<img" not in md and "<img src=x" not in page
    assert md.count("&lt;img src=x onerror=alert(4)&gt; second \\| line") >= 2  # a task and a method at least
    for table in md.split("<!-- table ")[1:]:
        rows = [line for line in table.splitlines()[1:] if line.startswith("|")]
        cells = {len(line.replace("\\|", "").split("|")) for line in rows}
        assert len(cells) == 1, table[:200]  # every row as many cells as the header


# An output through a symbolic link writes the link's target; the link stays.
def test_json_through_a_symlink_writes_its_target(capsys, work, record):
    (work / "results").mkdir()
    (work / "results" / "r.json").write_text("old")
    (work / "link.json").symlink_to("results/r.json")
    code, out, err = tool(capsys, "verify", _record_csv(work, record), "--quiet", "--json", "link.json")
    assert code == 0, err
    assert (work / "link.json").is_symlink() and os.readlink(work / "link.json") == "results/r.json"
    assert json.loads((work / "results" / "r.json").read_text())["success"] is True
    assert sorted(p.name for p in (work / "results").iterdir()) == ["r.json"]  # no temporary file left


def test_every_input_bound_is_in_docs_limits():
    from mjredund import files, model, suites, trajectory

    text = (ROOT / "docs" / "limits.md").read_text()
    for value in (model.MAX_MODEL_FILE // 2**20, model.MAX_COPIES, model.MAX_FLEX_POINTS, model.MAX_KEYFRAMES,
                  model.MAX_NJMAX, model.MAX_NCONMAX, model.MAX_MODEL_ARRAYS // 2**20, trajectory.MAX_CSV_LINE,
                  trajectory.MAX_TEXT_ITEM, files.MAX_TEXT_FILE // 2**20, files.MAX_NESTING, files.MAX_INT_DIGITS,
                  suites.MAX_NAME):
        assert f"{value:,}" in text or str(value) in text, value


# Found by the fuzz targets: a damaged file is bad input, not a bug.
def test_an_executed_motion_with_text_for_a_number_is_refused(capsys, work, record):
    _executed_with(capsys, work, record, "step_time", np.array(""))
    refused(capsys, "verify", "--executed", "bad.npz", "--quiet", message="bad.npz: 'step_time' must hold numbers")


def test_a_database_whose_params_are_not_json_is_refused(capsys, work):
    import sqlite3

    from report_db import make_db

    make_db(work / "db.sqlite")
    con = sqlite3.connect(work / "db.sqlite")
    with con:
        con.execute("UPDATE runs SET params = 'not json'")
    con.close()
    refused(capsys, "report", "db.sqlite", "--out", "rep", "--quiet",
            message="db.sqlite: its runs cannot be read (malformed JSON)")
    assert not (work / "rep").exists()


def test_a_method_name_of_300_characters_still_gets_its_sweep_figure(capsys, work):
    import sqlite3

    from report_db import make_db

    make_db(work / "db.sqlite")
    con = sqlite3.connect(work / "db.sqlite")
    with con:
        con.execute("UPDATE runs SET method = ? WHERE method = 'gpm-rpf'", ("é" * 300,))
    con.close()
    code, _, err = tool(capsys, "report", "db.sqlite", "--out", "rep", "--quiet")
    assert code == 0, err
    sweeps = [p.name for p in (work / "rep").glob("sweep-*.png")]
    assert len(sweeps) == 1 and len(sweeps[0].encode()) <= 255, sweeps
