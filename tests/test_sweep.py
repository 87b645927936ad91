"""Sweeps: the same rows serially, on local workers and on Dask; resumable, lossless, one-line bad input."""

from __future__ import annotations

import json
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import TINY_SUITE

from mjredund import cli, resultsdb, solvers, suites, sweep, sweep_cli

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
SUITE = TINY_SUITE
SWEEP = ["--methods", "gpm-rpf,ga", "--seeds", "0-1", "--quiet"]
FIGURES = resultsdb.PORTABLE_COLUMNS


@pytest.fixture(autouse=True)
def _registry_restored():
    """The test-only methods that ``--plugin sweep_hooks`` registers in this process leave with the test."""
    before = dict(solvers.METHODS)
    yield
    solvers.METHODS.clear()
    solvers.METHODS.update(before)


def rows(db: Path, where: str = "1") -> list[tuple]:
    con = sqlite3.connect(db)
    try:
        return sorted(con.execute(f"SELECT {', '.join(FIGURES)} FROM runs WHERE {where}"))
    finally:
        con.close()


def tasks_table(db: Path) -> list[tuple]:
    con = sqlite3.connect(db)
    try:
        return sorted(con.execute("SELECT * FROM tasks"))
    finally:
        con.close()


@pytest.fixture(scope="module")
def suite_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("suite") / "tiny.toml"
    path.write_text(SUITE)
    return path


@pytest.fixture(scope="module")
def serial_db(suite_file, tmp_path_factory) -> Path:
    db = tmp_path_factory.mktemp("serial") / "runs.sqlite"
    assert sweep_cli.main(["--tasks", str(suite_file), "--db", str(db), "--workers", "0", *SWEEP]) == 0
    return db


def test_serial_sweep_has_the_product_and_the_feasibility(serial_db):
    got = rows(serial_db)
    # 2 tasks × 2 modes × (gpm-rpf once + ga for seeds 0 and 1)
    assert len(got) == 12
    assert {r[FIGURES.index("status")] for r in got} <= {"ok", "failed"}
    ga_seeds = {r[FIGURES.index("seed")] for r in got if r[FIGURES.index("method")] == "ga"}
    rpf_seeds = {r[FIGURES.index("seed")] for r in got if r[FIGURES.index("method")] == "gpm-rpf"}
    assert ga_seeds == {0, 1} and rpf_seeds == {None}
    for t in tasks_table(serial_db):
        assert t[7] in (0, 1) and t[8] in (0, 1)  # feasible_ccp, feasible_links known for n = 4
        assert (t[5] is not None) == bool(t[7]) and (t[6] is not None) == bool(t[8])


def test_local_workers_give_the_same_rows_and_record_broken_cases(suite_file, serial_db, tmp_path):
    db = tmp_path / "local.sqlite"
    common = ["--tasks", str(suite_file), "--db", str(db), "--workers", "2", "--seeds", "0-1", "--plugin",
              "sweep_hooks", "--modes", "ccp", "--quiet"]
    # The real cases under a timeout that no machine, however busy, reaches (the timeout machinery is on
    # but never fires), then the case that sleeps for 120 s under a timeout of 1 s.
    assert sweep_cli.main([*common, "--methods", "gpm-rpf,ga,test-raise,test-crash", "--case-timeout", "900"]) == 0
    assert sweep_cli.main([*common, "--methods", "test-slow", "--case-timeout", "1"]) == 0
    assert rows(db, "method IN ('gpm-rpf', 'ga')") == rows(serial_db, "mode = 'ccp'")
    assert tasks_table(db) == tasks_table(serial_db)
    con = sqlite3.connect(db)
    status = dict(con.execute("SELECT method, group_concat(DISTINCT status || ' ' || failure_kind) FROM runs "
                              "WHERE method LIKE 'test-%' GROUP BY method"))
    errors = dict(con.execute("SELECT method, error FROM runs WHERE method LIKE 'test-%'"))
    con.close()
    # A case that did not finish has its status as its failure kind.
    assert status == {"test-raise": "error error", "test-crash": "error error", "test-slow": "timeout timeout"}
    assert "RuntimeError: injected failure" in errors["test-raise"]
    assert "died (exit code 3)" in errors["test-crash"]
    # Each broken case once per task: none lost, none written twice.
    assert len(rows(db, "method LIKE 'test-%'")) == 3 * 2


def test_dask_cluster_gives_the_same_rows(suite_file, serial_db, tmp_path):
    import distributed

    db = tmp_path / "dask.sqlite"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        argv = ["--tasks", str(suite_file), "--db", str(db), "--scheduler", cluster.scheduler_address, *SWEEP]
        assert sweep_cli.main(argv) == 0
    assert rows(db) == rows(serial_db)
    assert tasks_table(db) == tasks_table(serial_db)


def test_a_second_run_adds_no_rows(suite_file, serial_db):
    tasks, _ = suites.load_tasks(suite_file)
    cases = sweep.plan_cases(tasks, ["gpm-rpf", "ga"], ["ccp", "links"], [0, 1], {})
    before = rows(serial_db)
    out = sweep.run_sweep(serial_db, tasks, cases, sweep.InlinePool(), progress=False)
    assert sum(out.written.values()) == 0 and out.skipped == len(cases) == 12
    assert rows(serial_db) == before


def fresh_copy(serial_db: Path, path: Path) -> Path:
    """The serial database without its runs: the tasks and their feasibility are known already."""
    path.write_bytes(serial_db.read_bytes())
    con = sqlite3.connect(path)
    with con:
        con.execute("DELETE FROM runs")
    con.close()
    return path


def test_interrupted_sweep_resumes_to_the_same_rows(suite_file, serial_db, tmp_path):
    db = fresh_copy(serial_db, tmp_path / "resumed.sqlite")
    tasks, _ = suites.load_tasks(suite_file)
    cases = sweep.plan_cases(tasks, ["gpm-rpf", "ga"], ["ccp", "links"], [0, 1], {})
    seen = []

    def interrupt(row):
        seen.append(row["run_key"])
        if len(seen) == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        sweep.run_sweep(db, tasks, cases, sweep.InlinePool(), progress=False, on_row=interrupt)
    assert len(rows(db)) == 5  # every row committed before the interrupt stays
    out = sweep.run_sweep(db, tasks, cases, sweep.InlinePool(), progress=False)
    assert sum(out.written.values()) == 7 and out.skipped == 5
    assert rows(db) == rows(serial_db)


def test_ctrl_c_exits_130_and_keeps_the_rows(suite_file, serial_db, tmp_path):
    db = fresh_copy(serial_db, tmp_path / "sigint.sqlite")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(TESTS)])}
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "scripts" / "sweep.py"), "--tasks", str(suite_file), "--db", str(db),
         "--methods", "gpm-rpf,test-slow", "--workers", "1", "--plugin", "sweep_hooks", "--quiet"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 600  # a hang detector, not a speed limit
        count = 0
        while count < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.05)
            con = sqlite3.connect(db)
            count = con.execute("SELECT count(*) FROM runs").fetchone()[0]
            con.close()
        assert count >= 2, "no rows before the slow case"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130
    assert "interrupted" in err and "Traceback" not in err
    assert rows(db, "method = 'test-slow'") == []
    assert len(rows(db)) >= 2


def test_a_row_equals_the_run_json_of_the_same_case(serial_db, tmp_path):
    con = sqlite3.connect(serial_db)
    con.row_factory = sqlite3.Row
    row = con.execute("SELECT runs.*, tasks.model FROM runs JOIN tasks USING (task_id) "
                      "WHERE method = 'ga' AND mode = 'links' AND seed = 1 ORDER BY run_key LIMIT 1").fetchone()
    con.close()
    model = tmp_path / "task.xml"
    model.write_text(row["model"])
    out = tmp_path / "run.json"
    rc = cli.main(["--method", "ga", "--model", str(model), "--clearance", "links", "--seed", "1", "--no-sim",
                   "--json", str(out), "--quiet"])
    record = json.loads(out.read_text())
    assert rc == (0 if record["success"] else 1)
    assert json.loads(row["joint_references"]) == record["joint_references"]
    for key in ("total_joint_displacement", "max_position_error", "max_orientation_error", "min_ccp_clearance",
                "min_link_clearance", "message", "failure_kind"):
        assert row[key] == record[key], key
    assert row["success"] == int(record["success"])


@pytest.mark.parametrize("extra, says", [
    (["--methods", "gpm-rpf,nope"], "unknown method 'nope'"),
    (["--modes", "ccp,all"], "unknown clearance mode 'all'"),
    (["--seeds", "3-1"], "--seeds"),
    (["--param", "ga.population=10,x"], "population"),
    (["--param", "ejm.iteration=newton"], "not swept"),
    (["--param", "ga.nope=1"], "unknown parameter 'nope'"),
    (["--workers", "-1"], "--workers"),
    (["--workers", "0", "--case-timeout", "5"], "--case-timeout"),
    (["--case-timeout", "0"], "--case-timeout"),
    (["--scheduler", "tcp://127.0.0.1:9", "--workers", "2"], "exclude"),
])
def test_bad_options_are_one_line_and_create_nothing(suite_file, tmp_path, capsys, extra, says):
    db = tmp_path / "runs.sqlite"
    argv = ["--tasks", str(suite_file), "--db", str(db), "--methods", "gpm-rpf,ga", "--quiet", *extra]
    assert sweep_cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("tasks", ["missing.toml", "bad.toml", "model.txt"])
def test_bad_tasks_are_one_line_and_leave_the_database_untouched(tmp_path, capsys, serial_db, tasks):
    (tmp_path / "bad.toml").write_text('name = "x"\ncount = 2\nlink_lenght = 0.1\n')
    (tmp_path / "model.txt").write_text("<mujoco/>")
    db = tmp_path / "runs.sqlite"
    db.write_bytes(serial_db.read_bytes())
    before = db.read_bytes()
    assert sweep_cli.main(["--tasks", str(tmp_path / tasks), "--db", str(db), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sweep.py: error: ")
    assert db.read_bytes() == before


def test_a_database_of_another_schema_is_refused_untouched(suite_file, tmp_path, capsys):
    db = tmp_path / "old.sqlite"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE runs (x)")
    con.execute("CREATE TABLE tasks (y)")
    con.execute(f"PRAGMA user_version = {resultsdb.SCHEMA_VERSION + 1}")
    con.commit()
    con.close()
    before = db.read_bytes()
    assert sweep_cli.main(["--tasks", str(suite_file), "--db", str(db), *SWEEP]) == 2
    assert "schema version" in capsys.readouterr().err
    assert db.read_bytes() == before


def test_a_database_of_the_schema_before_failure_kinds_is_refused_untouched(suite_file, tmp_path, capsys):
    db = tmp_path / "v1.sqlite"
    con = sqlite3.connect(db)
    con.execute("CREATE TABLE runs (run_key TEXT, message TEXT)")
    con.execute("CREATE TABLE tasks (task_id TEXT)")
    con.execute("PRAGMA user_version = 1")
    con.commit()
    con.close()
    before = db.read_bytes()
    assert sweep_cli.main(["--tasks", str(suite_file), "--db", str(db), *SWEEP]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "schema version 1, this version reads 2" in err
    assert "no failure kinds: sweep again into a new --db file" in err
    assert db.read_bytes() == before


def test_parameter_values_split_outside_brackets():
    assert sweep.split_values("(4, 7, 8, 4),(1, 2, 3, 4), 'a,b'") == ["(4, 7, 8, 4)", "(1, 2, 3, 4)", "'a,b'"]
    assert sweep.parse_seeds("0,2,5-7") == [0, 2, 5, 6, 7]


def test_param_values_multiply_the_cases(suite_file):
    tasks, _ = suites.load_tasks(suite_file)
    grids = sweep_cli.parse_grid(["ga.population=10,20", "ga.elite=1,2,3"], ["ga", "gpm-rpf"])
    cases = sweep.plan_cases(tasks, ["ga", "gpm-rpf"], ["ccp"], [0, 1], grids)
    ga = [c for c in cases if c.method == "ga"]
    assert len(ga) == 2 * 2 * 6 and len(cases) - len(ga) == 2
    assert len({c.run_key for c in cases}) == len(cases)


class RecordingPool(sweep.InlinePool):
    """The in-process pool, noting the kind of every job it runs."""

    def __init__(self):
        super().__init__()
        self.kinds: list[str] = []

    def run(self, jobs):
        jobs = list(jobs)
        self.kinds += [job["kind"] for _, job in jobs]
        yield from super().run(jobs)


def test_feasibility_is_read_from_the_optimal_runs_when_the_sweep_has_them(suite_file, serial_db, tmp_path):
    tasks, _ = suites.load_tasks(suite_file)
    cases = sweep.plan_cases(tasks, ["optimal"], ["ccp", "links"], [0], {})
    pool = RecordingPool()
    out = sweep.run_sweep(tmp_path / "opt.sqlite", tasks, cases, pool, progress=False)
    assert pool.kinds == ["case"] * 4 and out.feasibility_done == 4
    # The same figures as the feasibility jobs of the serial sweep computed.
    assert tasks_table(tmp_path / "opt.sqlite") == tasks_table(serial_db)


def test_angle_list_parameters_are_one_value_each():
    grids = sweep_cli.parse_grid(["ga.delta_theta=(0.07,0.12,0.14,0.07),(0.05,0.1,0.1,0.05)"], ["ga"])
    assert [g["delta_theta"] for g in grids["ga"]] == [(0.07, 0.12, 0.14, 0.07), (0.05, 0.1, 0.1, 0.05)]


def test_a_method_that_reads_the_model_file_runs_in_a_sweep(suite_file, serial_db, tmp_path):
    # mink builds its planning model from the model file: workers give every task one.
    tasks, _ = suites.load_tasks(suite_file)
    cases = sweep.plan_cases(tasks[:1], ["mink"], ["ccp"], [0], {})
    db = fresh_copy(serial_db, tmp_path / "mink.sqlite")
    sweep.run_sweep(db, tasks[:1], cases, sweep.InlinePool(), progress=False)
    ((status, error),) = sqlite3.connect(db).execute("SELECT status, error FROM runs").fetchall()
    assert status in ("ok", "failed"), error


@pytest.mark.parametrize("extra, says", [
    (["--seeds", "0-100000"], "more than 100000 seeds"),
    (["--seeds", f"{2**63}"], "--seeds"),
])
def test_sizes_above_their_bounds_are_refused(suite_file, tmp_path, capsys, extra, says):
    db = tmp_path / "sub" / "runs.sqlite"
    assert sweep_cli.main(["--tasks", str(suite_file), "--db", str(db), "--quiet", *extra]) == 2
    assert says in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []
