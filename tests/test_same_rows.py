"""scripts/same_rows.py: two databases with the same runs are SAME, whatever their times and hosts; one
changed figure, a missing run or a changed tuned row is DIFFERENT and named; bad input is one line, exit 2."""

from __future__ import annotations

import importlib.util
import shutil
import sqlite3
from pathlib import Path

from report_db import make_db

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("same_rows", ROOT / "scripts" / "same_rows.py")
same_rows = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(same_rows)


def _pair(tmp_path):
    a, b = tmp_path / "a.sqlite", tmp_path / "b.sqlite"
    make_db(a)
    shutil.copyfile(a, b)
    return a, b


def _change(db, sql, args=()):
    con = sqlite3.connect(db)
    with con:
        con.execute(sql, args)
    con.close()


def test_times_and_hosts_do_not_count(tmp_path):
    a, b = _pair(tmp_path)
    _change(b, "UPDATE runs SET solve_time = solve_time + 1, wall_s = 9, host = 'elsewhere', "
               "started_at = '2030-01-01T00:00:00Z'")
    same, lines = same_rows.compare(a, b)
    assert same and lines[-1] == "SAME"


def test_a_changed_figure_or_a_missing_run_is_named(tmp_path):
    a, b = _pair(tmp_path)
    con = sqlite3.connect(a)
    first, second = [k for (k,) in con.execute("SELECT run_key FROM runs ORDER BY run_key LIMIT 2")]
    con.close()
    _change(b, "UPDATE runs SET total_joint_displacement = total_joint_displacement + 1e-15 WHERE run_key = ?",
            (first,))
    _change(b, "DELETE FROM runs WHERE run_key = ?", (second,))
    same, lines = same_rows.compare(a, b)
    assert not same and lines[-1] == "DIFFERENT"
    assert f"  {first} differs" in lines and f"  {second} only in the first" in lines


def test_a_changed_tuned_row_is_named(tmp_path):
    a, b = _pair(tmp_path)
    for db, config in ((a, '{"eta": 0.3}'), (b, '{"eta": 1.0}')):
        _change(db, "INSERT INTO tuned (method, mode, config, train_tasks, train_runs, train_success, configs, "
                    "version, tuned_at) VALUES ('gpm-rpf', 'ccp', ?, 1, 2, 0.5, 3, 'v', 'now')", (config,))
    same, lines = same_rows.compare(a, b)
    assert not same and "  gpm-rpf ccp differs" in lines


def test_a_missing_database_is_one_line_exit_2(tmp_path, capsys):
    a, _ = _pair(tmp_path)
    assert same_rows.main([str(a), str(tmp_path / "none.sqlite")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "none.sqlite" in err
