"""Sweeps on the seven-joint arms: a model file, a folder and a suite file that lists models land rows
whose figures are run.py --json's for the same case; a method written for the planar arm is left out;
a rerun skips every row; local workers and Dask give the same rows; the report labels the spatial tasks
with their arm and renders a database that mixes them with planar ones; a database of the schema before
tasks.arm is read as it is and brought up to date."""

from __future__ import annotations

import hashlib
import json
import sqlite3
from pathlib import Path

import pytest
from conftest import SEED_XML, query
from test_sweep import rows

from mjredund import cli, report_cli, resultsdb, solvers, suites, sweep, sweep_cli
from mjredund.solvers import gpm

MODELS = Path(__file__).resolve().parents[1] / "models"
STEPS = 4  # the Panda's contour cut to four references: each case takes well under a second once compiled
PANDA_SHORT = (MODELS / "panda.xml").read_text().replace('name="contour_steps" data="60"',
                                                          f'name="contour_steps" data="{STEPS}"')
PLANAR_SHORT = SEED_XML.replace('name="contour_steps" data="120"', 'name="contour_steps" data="8"')
PLANAR_ONLY = "test-planar-only"
METHODS = "ejm,pink"


@pytest.fixture(scope="module", autouse=True)
def _planar_only_method():
    """A method marked as written for the planar arm, registered while this module's tests run (the
    in-process sweeps see it; workers do not)."""
    solvers.METHODS[PLANAR_ONLY] = solvers.Method(PLANAR_ONLY, gpm.solve_rpf, gpm.RpfParams, paper=False,
                                                  planar_only=True)
    yield
    del solvers.METHODS[PLANAR_ONLY]


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("arms") / "models"
    path.mkdir()
    (path / "panda-short.xml").write_text(PANDA_SHORT)
    return path


@pytest.fixture(scope="module")
def serial_db(folder, tmp_path_factory) -> Path:
    """The short Panda task, simulated, in this process; the planar-only method named too."""
    db = tmp_path_factory.mktemp("serial") / "runs.sqlite"
    assert sweep_cli.main(["--tasks", str(folder / "panda-short.xml"), "--methods", f"{METHODS},{PLANAR_ONLY}",
                           "--modes", "ccp,links", "--sim", "--db", str(db), "--workers", "0", "--quiet"]) == 0
    return db


def test_the_task_is_the_spatial_arm_by_its_text(serial_db, folder):
    ((task_id, name, suite, n, model, arm, feasible, optimum),) = query(
        serial_db, "SELECT task_id, name, suite, n_joints, model, arm, feasible_ccp, optimum_ccp FROM tasks")
    assert model == PANDA_SHORT and task_id == hashlib.sha256(PANDA_SHORT.encode()).hexdigest()
    assert (name, suite, n, arm) == ("panda-short", None, 7, "panda")
    # Known exactly where the optimum runs on the arm (arms.why_not), from the optimum's own record.
    task = suites.task_from_file(folder / "panda-short.xml")
    if sweep.optimum_applies(task):
        ok, best = sweep.feasibility_of(task.arm(), ["ccp"])["ccp"]
        assert (feasible, optimum) == (int(ok), best)
    else:
        assert feasible is None and optimum is None


def test_a_method_written_for_the_planar_arm_is_left_out(serial_db, folder, capsys):
    assert query(serial_db, "SELECT DISTINCT method FROM runs ORDER BY method") == [("ejm",), ("pink",)]
    assert sweep_cli.main(["--tasks", str(folder), "--methods", PLANAR_ONLY, "--db", str(folder.parent / "x.db"),
                           "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert err == (f"sweep.py: error: the sweep has no cases: {PLANAR_ONLY} is written for the planar arm, "
                   "panda-short is a spatial one\n")
    assert not (folder.parent / "x.db").exists()


@pytest.mark.parametrize("mode", ["ccp", "links"])
@pytest.mark.parametrize("method", METHODS.split(","))
def test_each_row_holds_the_figures_of_run_py_json(serial_db, folder, tmp_path, method, mode):
    record_path = tmp_path / "record.json"
    assert cli.main(["--model", str(folder / "panda-short.xml"), "--method", method, "--clearance", mode,
                     "--json", str(record_path), "--quiet"]) in (0, 1)
    record = json.loads(record_path.read_text())
    con = sqlite3.connect(serial_db)
    con.row_factory = sqlite3.Row
    row = dict(con.execute("SELECT * FROM runs WHERE method = ? AND mode = ?", (method, mode)).fetchone())
    con.close()
    assert row["status"] == ("ok" if record["success"] else "failed")
    assert json.loads(row["joint_references"]) == record["joint_references"]
    assert len(record["joint_references"]) == STEPS + 1
    for column, _ in resultsdb.RUN_FIGURES:
        if column in resultsdb.PORTABLE_COLUMNS:
            want = int(record[column]) if isinstance(record[column], bool) else record[column]
            assert row[column] == want, column
    for column, _ in resultsdb.SIM_COLUMNS:
        if column in resultsdb.PORTABLE_COLUMNS:
            want = record["sim"][column.removeprefix("sim_")]
            assert row[column] == (int(want) if isinstance(want, bool) else want), column


def test_a_rerun_skips_every_row_whatever_names_the_task(serial_db, folder, tmp_path):
    before = rows(serial_db)
    suite = tmp_path / "short.toml"
    suite.write_text(f'name = "short"\nmodels = ["{folder / "panda-short.xml"}"]\n')
    for spec in (folder / "panda-short.xml", folder, suite):  # one model's text: one task, one set of keys
        tasks, _ = suites.load_tasks(spec)
        cases = sweep.plan_cases(tasks, METHODS.split(","), ["ccp", "links"], [0], {})
        out = sweep.run_sweep(serial_db, tasks, cases, sweep.InlinePool(), simulate=True, progress=False)
        assert sum(out.written.values()) == 0 and out.skipped == len(cases) == 4
    assert rows(serial_db) == before


def test_the_arms_suite_lists_the_two_flagship_tasks():
    tasks, gen = suites.load_tasks(Path(__file__).resolve().parents[1] / "suites" / "arms.toml")
    assert [(t.name, t.suite, t.n_joints, t.spatial_arm) for t in tasks] == [
        ("panda", "arms", 7, "panda"), ("iiwa", "arms", 7, "iiwa")]
    assert [t.model for t in tasks] == [(MODELS / f"{n}.xml").read_text() for n in ("panda", "iiwa")]
    assert gen.rejected == {}


def test_local_workers_and_dask_give_the_same_rows(serial_db, folder, tmp_path):
    import distributed

    common = ["--tasks", str(folder), "--methods", "ejm", "--modes", "ccp", "--sim", "--quiet"]
    assert sweep_cli.main([*common, "--db", str(tmp_path / "local.sqlite"), "--workers", "1"]) == 0
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        assert sweep_cli.main([*common, "--db", str(tmp_path / "dask.sqlite"),
                               "--scheduler", cluster.scheduler_address]) == 0
    want = rows(serial_db, "method = 'ejm' AND mode = 'ccp'")
    assert len(want) == 1
    assert rows(tmp_path / "local.sqlite") == want and rows(tmp_path / "dask.sqlite") == want


def test_the_report_of_a_spatial_database_holds_its_rows(serial_db, tmp_path, capsys):
    out = tmp_path / "report"
    assert report_cli.main([str(serial_db), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    md = (out / "report.md").read_text()
    summary = md.split("<!-- table summary -->")[1].split("\n\n")[0].splitlines()[3:]  # past the header
    got = {tuple(c.strip() for c in line.strip("| ").split("|")[:4]) for line in summary}
    want = {(m, d, "1", str(ok)) for m, d, ok in query(serial_db, "SELECT method, mode, status = 'ok' FROM runs")}
    assert got == want and len(want) == 4
    assert "| panda-short (panda, spatial) |" in md
    assert all((out / name).stat().st_size > 1000 for name in ("outcome.png", "steptime.png", "successmap.png"))


def test_the_report_labels_the_spatial_task_in_a_mixed_database(serial_db, tmp_path, capsys):
    db = tmp_path / "mixed.sqlite"
    db.write_bytes(serial_db.read_bytes())
    planar = tmp_path / "planar"
    planar.mkdir()
    (planar / "seed-short.xml").write_text(PLANAR_SHORT)
    assert sweep_cli.main(["--tasks", str(planar), "--methods", f"ejm,{PLANAR_ONLY}", "--modes", "ccp,links",
                           "--db", str(db), "--workers", "0", "--quiet"]) == 0
    assert query(db, "SELECT name, arm FROM tasks ORDER BY name") == [("panda-short", "panda"), ("seed-short", None)]
    assert query(db, "SELECT count(*) FROM runs")[0][0] == 4 + 4
    out = tmp_path / "report"
    assert report_cli.main([str(db), "--out", str(out), "--quiet"]) == 0
    capsys.readouterr()
    md = (out / "report.md").read_text()
    page = (out / "index.html").read_text()
    successmap = md.split("<!-- table successmap -->")[1].split("\n\n")[0]
    by_task = {line.split(" | ")[0].lstrip("| "): line for line in successmap.splitlines()[3:]}
    assert set(by_task) == {"panda-short (panda, spatial)", "seed-short"}
    # The spatial task's cells: ejm and pink in both modes, the planar-only method left out (–).
    cells = [c.strip() for c in by_task["panda-short (panda, spatial)"].strip("| ").split("|")]
    header = [c.strip() for c in successmap.splitlines()[1].strip("| ").split("|")]
    got = dict(zip(header, cells, strict=True))
    ok = dict(query(db, "SELECT method || ' ' || mode, SUM(status = 'ok') FROM runs r JOIN tasks t USING (task_id) "
                        "WHERE t.arm = 'panda' GROUP BY method, mode"))
    assert {k: v for k, v in got.items() if k not in ("task", "suite", "all")} == {
        **{g: f"{ok[g]}/1" for g in ok}, f"{PLANAR_ONLY} ccp": "–", f"{PLANAR_ONLY} links": "–"}
    assert "Spatial arms: panda (1 task)" in md and "Spatial arms: panda (1 task)" in page
    assert "panda-short (panda, spatial)" in page
    assert "runs of 3 methods on 2 tasks" in md


def test_a_database_of_the_schema_before_arms_is_read_as_it_is_and_upgraded(serial_db, tmp_path, capsys):
    db = tmp_path / "v2.sqlite"
    db.write_bytes(serial_db.read_bytes())
    con = sqlite3.connect(db)
    con.execute("ALTER TABLE tasks DROP COLUMN arm")
    con.execute("ALTER TABLE tasks DROP COLUMN split")  # version 4's, which version 2 lacks as well
    con.execute("PRAGMA user_version = 2")
    con.commit()
    con.close()
    before = db.read_bytes()
    assert report_cli.main([str(db), "--out", str(tmp_path / "report"), "--quiet"]) == 0
    capsys.readouterr()
    assert "| panda-short |" in (tmp_path / "report" / "report.md").read_text()  # no arm known: the name alone
    assert db.read_bytes() == before
    resultsdb.create(db).close()  # what a sweep into it does first
    assert query(db, "PRAGMA user_version") == [(resultsdb.SCHEMA_VERSION,)]
    assert query(db, "SELECT name, arm FROM tasks") == [("panda-short", None)]
    assert rows(db) == rows(serial_db)
