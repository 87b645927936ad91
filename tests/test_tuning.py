"""Train / test splits, the tuning search on the training split and the held-out sweep, and the report's
table of defaults against tuned."""

from __future__ import annotations

import dataclasses
import hashlib
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from conftest import query

from mjredund import report, resultsdb, solvers, suites, sweep, sweep_cli, tuning
from mjredund.params import Params, choice
from mjredund.results import run_method
from mjredund.solvers import gpm
from mjredund.task import Problem

# Three training and three test tasks (by their ids), on which η changes the totals of GPM-RPF.
SUITE = """
name = "split"
seed = 5
count = 6
contour_steps = 8
obstacle_radius = {uniform = [0.02, 0.04]}
contour_start_deg = {uniform = [0, 360]}
obstacle_bearing_deg = {uniform = [0, 360]}
"""
SPACE = {"gpm-rpf": tuning.Space({"eta": (0.03, 3.0)}, "test")}


def _ids(n: int) -> list[str]:
    return [hashlib.sha256(str(i).encode()).hexdigest() for i in range(n)]


def test_the_split_is_a_function_of_the_id_near_the_fraction():
    ids = _ids(20_000)
    for fraction in (0.2, 0.5, 0.8):
        train = [suites.split_of(i, fraction) for i in ids].count("train")
        assert abs(train / len(ids) - fraction) < 0.02
    # A task's split is the same alone as among others, and again.
    together = [suites.split_of(i) for i in ids[:50]]
    assert [suites.split_of(i) for i in reversed(ids[:50])] == together[::-1]
    assert {suites.split_of(i) for i in ids[:50]} == {"train", "test"}
    # A larger fraction only moves tasks from test to train.
    assert all(suites.split_of(i, 0.7) == "train" for i in ids[:500] if suites.split_of(i, 0.3) == "train")


@pytest.fixture(scope="module")
def suite(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("suite") / "split.toml"
    path.write_text(SUITE)
    return path


@pytest.fixture(scope="module")
def tasks(suite):
    tasks = suites.load_tasks(suite)[0]
    assert {t.split for t in tasks} == {"train", "test"}  # the suite has both, or the tests say nothing
    return tasks


def test_sweep_split_train_sweeps_the_training_tasks_only(suite, tasks, tmp_path):
    db = tmp_path / "train.sqlite"
    assert sweep_cli.main(["--tasks", str(suite), "--split", "train", "--methods", "gpm-mxdc", "--modes", "ccp",
                           "--workers", "0", "--db", str(db), "--quiet"]) == 0
    train = {t.task_id for t in tasks if t.split == "train"}
    assert {r[0] for r in query(db, "SELECT task_id FROM runs")} == train
    assert set(query(db, "SELECT task_id, split FROM tasks")) == {(i, "train") for i in train}


def test_a_suite_sets_its_train_fraction(tmp_path):
    path = tmp_path / "f.toml"
    path.write_text(SUITE + "train_fraction = 0.99\n")
    tasks = suites.load_tasks(path)[0]
    assert [t.split for t in tasks] == [suites.split_of(t.task_id, 0.99) for t in tasks]
    assert all(t.train_fraction == 0.99 for t in tasks)


def _refused(capsys, argv: list[str], says: str, db: Path) -> None:
    assert sweep_cli.main([*argv, "--methods", "gpm-mxdc", "--workers", "0", "--db", str(db)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and says in err and "Traceback" not in err
    assert not db.exists()


def test_an_unknown_split_is_one_line_exit_2_and_creates_nothing(suite, tmp_path, capsys):
    _refused(capsys, ["--tasks", str(suite), "--split", "foo"], "--split", tmp_path / "x.sqlite")


@pytest.mark.parametrize("fraction", ["0", "1", "1.5", "-0.25", '"half"', "true"])
def test_a_train_fraction_outside_0_1_is_one_line_exit_2_and_creates_nothing(tmp_path, capsys, fraction):
    bad = tmp_path / "bad.toml"
    bad.write_text(SUITE + f"train_fraction = {fraction}\n")
    _refused(capsys, ["--tasks", str(bad)], "train_fraction", tmp_path / "x.sqlite")


def test_select_split_refuses_another_name(tasks):
    with pytest.raises(Exception, match="--split"):
        sweep.select_split(tasks, "foo")


@pytest.fixture(scope="module")
def tuned(tasks, tmp_path_factory):
    db = tmp_path_factory.mktemp("tune") / "tune.sqlite"
    mp = pytest.MonkeyPatch()
    mp.setattr(tuning, "SEARCH_SPACES", SPACE)
    try:
        best = tuning.tune(db, tasks, "gpm-rpf")
        cases, _ = tuning.held_out(db, tasks, best)
    finally:
        mp.undo()
    return db, best, cases


def _scores(db: Path, tasks, split: str) -> dict[tuple[str, str], tuple]:
    """Per (mode, params) the runs, successes, and the sorted gaps, by this test's own SQL."""
    ids = {t.task_id for t in tasks if t.split == split}
    out: dict = {}
    for tid, mode, params, status, tjd, oc, ol in query(
            db, "SELECT r.task_id, r.mode, r.params, r.status, r.total_joint_displacement, t.optimum_ccp, "
                "t.optimum_links FROM runs r JOIN tasks t USING (task_id)"):
        if tid in ids:
            runs, ok, gaps = out.get((mode, params), (0, 0, []))
            opt = oc if mode == "ccp" else ol
            out[mode, params] = (runs + 1, ok + (status == "ok"),
                                 sorted(gaps + ([tjd / opt] if status == "ok" and opt else [])))
    return out


def _feasible(db: Path, tasks, split: str) -> dict[tuple[str, str], tuple[int, int]]:
    """Per (mode, params) the runs and successes on the split's tasks that the optimum finds feasible."""
    ids = {t.task_id for t in tasks if t.split == split}
    out: dict = {}
    for tid, mode, params, status, fc, fl in query(
            db, "SELECT r.task_id, r.mode, r.params, r.status, t.feasible_ccp, t.feasible_links "
                "FROM runs r JOIN tasks t USING (task_id)"):
        if tid in ids and (fc if mode == "ccp" else fl) == 1:
            runs, ok = out.get((mode, params), (0, 0))
            out[mode, params] = (runs + 1, ok + (status == "ok"))
    return out


def _median(sorted_values: list[float]) -> float:
    v = sorted_values
    return (v[(len(v) - 1) // 2] + v[len(v) // 2]) / 2 if v else float("inf")


def test_tune_picks_the_best_training_score(tasks, tuned):
    db, best, _ = tuned
    scores = _scores(db, tasks, "train")
    for mode in ("ccp", "links"):
        mine = {p: s for (m, p), s in scores.items() if m == mode}
        assert set(mine) == {"{}", '{"eta":0.03}', '{"eta":3.0}'}
        key = {p: (-ok / runs, _median(gaps)) for p, (runs, ok, gaps) in mine.items()}
        chosen = sweep.canonical_params(best["gpm-rpf", mode].config)
        assert key[chosen] == min(key.values())
        assert best["gpm-rpf", mode].score.ok == mine[chosen][1]
        assert key[chosen] < key["{}"]  # on these tasks tuning beats the defaults in both modes
    stored = query(db, "SELECT method, mode, config FROM tuned")
    assert {(m, d) for m, d, _ in stored} == {("gpm-rpf", "ccp"), ("gpm-rpf", "links")}


def test_held_out_rows_never_include_a_training_task(tasks, tuned):
    db, best, cases = tuned
    test = {t.task_id for t in tasks if t.split == "test"}
    assert {c.task_id for c in cases} == test
    held = {c.run_key for c in cases}
    train_keys = {k for (k, tid) in query(db, "SELECT run_key, task_id FROM runs") if tid not in test}
    assert not held & train_keys
    assert {c.params for c in cases} == {"{}"} | {sweep.canonical_params(b.config) for b in best.values()}


def test_ties_go_to_the_earlier_configuration():
    a = tuning.score([("ok", 2.0, 1.0), ("failed", None, 1.0)])
    b = tuning.score([("ok", 2.0, 1.0), ("ok", 3.0, None)])
    assert a.key() > b.key()  # a higher success rate wins
    assert tuning.score([("ok", 1.5, 1.0)]).key() < tuning.score([("ok", 3.0, 2.0), ("ok", 4.0, 2.0)]).key()
    assert tuning.configurations("ga")[0] == {} and len(tuning.configurations("mink")) <= tuning.MAX_CONFIGS + 1
    assert tuning.configurations("pink") == tuning.configurations("pink")


def test_the_report_table_holds_both_splits_figures(tasks, tuned):
    db, best, _ = tuned
    with resultsdb.reading(db) as con:
        data = report.collect(con, source="t")
    table = report.by_split_table(data)
    # The held-out split first; the training split's rows are the tuning's own runs.
    assert [tuple(r[:3]) for r in table.rows] == [(s, "gpm-rpf", m) for s in ("held-out", "training")
                                                  for m in ("ccp", "links")]
    for row in table.rows:
        split = "test" if row[0] == "held-out" else "train"
        scores, feasible = _scores(db, tasks, split), _feasible(db, tasks, split)
        cfg = sweep.canonical_params(best["gpm-rpf", row[2]].config)
        for offset, params in ((3, "{}"), (9, cfg)):
            f_runs, f_ok = feasible.get((row[2], params), (0, 0))
            assert row[offset + 5] == f"{f_ok}/{f_runs}"
            runs, ok, gaps = scores[row[2], params]
            assert row[offset] == str(runs)
            assert row[offset + 1] == f"{100 * ok / runs:.1f}"
            lo, hi = report.wilson_interval(ok, runs)
            assert row[offset + 2] == f"{100 * lo:.1f} – {100 * hi:.1f}"
            assert row[offset + 3] == (f"{_median(gaps):.3f}" if gaps else "–")
        assert row[-1] == tuning.describe(best["gpm-rpf", row[2]].config)
    secs = report.sections(data)
    assert "<!-- table splits -->" in report.render_markdown(data, secs)
    assert '<table id="splits">' in report.render_html(data, secs)


def test_no_tuned_runs_no_table(tmp_path):
    from report_db import make_db

    make_db(tmp_path / "r.sqlite")
    with resultsdb.reading(tmp_path / "r.sqlite") as con:
        data = report.collect(con)
    assert data.by_split == [] and "splits" not in report.render_markdown(data, report.sections(data))


@dataclasses.dataclass(frozen=True)
class _ChoiceParams(Params):
    """Which of two real methods to run, or neither (the tool stays at the start: it misses every pose)."""

    which: str = choice("rpf", ("rpf", "mxdc", "still"))


def _choose(problem, params=None, rng=None):
    params = _ChoiceParams() if params is None else params
    if params.which == "mxdc":
        return gpm.solve_mxdc(problem)
    result = gpm.solve_rpf(problem)
    if params.which == "still":
        return dataclasses.replace(result, q=np.repeat(result.q[:1], len(problem.references), axis=0), success=True)
    return result


def test_tune_picks_the_known_best(tasks, tmp_path, monkeypatch):
    """A method whose configurations are two real methods and one that never moves: its best per mode is
    the better of the two by success rate, then median gap, each solved here on its own; the one that
    never moves is never picked, and a point that repeats the defaults ties with them and loses."""
    monkeypatch.setitem(solvers.METHODS, "test-choice", solvers.Method("test-choice", _choose, _ChoiceParams,
                                                                       paper=False))
    monkeypatch.setattr(tuning, "SEARCH_SPACES", {"test-choice": tuning.Space(
        {"which": ("still", "rpf", "mxdc")}, "test")})
    best = tuning.tune(tmp_path / "k.sqlite", tasks, "test-choice")
    train = [t for t in tasks if t.split == "train"]
    for mode in ("ccp", "links"):
        by = {}
        for which in ("rpf", "mxdc", "still"):
            rows = []
            for t in train:
                rec, _ = run_method(Problem(t.arm(), mode), "gpm-" + which if which != "still" else "test-choice",
                                    None if which != "still" else _ChoiceParams("still"))
                opt = next(iter(sweep.feasibility_of(t.arm(), [mode]).values()))[1]
                rows.append(("ok" if rec["success"] else "failed", rec["total_joint_displacement"], opt))
            by[which] = tuning.score(rows)
        assert by["still"].ok == 0 < max(by["rpf"].ok, by["mxdc"].ok)  # the case says something
        want = {} if by["rpf"].key() <= by["mxdc"].key() else {"which": "mxdc"}
        assert best["test-choice", mode].config == want
        assert best["test-choice", mode].score == by["rpf" if not want else "mxdc"]


def test_a_database_of_schema_3_is_read_as_it_is_and_gets_its_splits(tasks, tuned, tmp_path, capsys):
    db = tmp_path / "v3.sqlite"
    con = sqlite3.connect(db)
    src = sqlite3.connect(tuned[0])
    src.backup(con)
    src.close()
    con.execute("ALTER TABLE tasks DROP COLUMN split")
    con.execute("DROP TABLE tuned")
    con.execute("PRAGMA user_version = 3")
    con.commit()
    con.close()
    before = db.read_bytes()
    with resultsdb.reading(db) as con:
        assert report.collect(con).by_split == []  # no splits, no tuning: no table
    assert db.read_bytes() == before
    assert sweep_cli.main(["--tasks", str(tasks_file(tasks, tmp_path)), "--methods", "gpm-mxdc", "--modes", "ccp",
                           "--workers", "0", "--db", str(db), "--quiet"]) == 0
    assert query(db, "PRAGMA user_version") == [(resultsdb.SCHEMA_VERSION,)]
    assert sorted(query(db, "SELECT task_id, split FROM tasks")) == sorted((t.task_id, t.split) for t in tasks)


def tasks_file(tasks, folder: Path) -> Path:
    """The tasks as a folder of models (split by their ids at the default fraction, as the suite's)."""
    suites.write_models(tasks, folder / "models")
    return folder / "models"


@pytest.mark.parametrize("method", sorted(tuning.SEARCH_SPACES))
def test_every_search_point_is_a_valid_configuration_on_any_arm(method):
    points = tuning.configurations(method)
    assert points[0] == {} and 2 <= len(points) <= tuning.MAX_CONFIGS + 1
    assert len({sweep.canonical_params(p) for p in points}) == len(points)
    for point in points:
        for n in (4, 5, 7):
            solvers.make_params(method, tuning.realise(method, point, n))  # raises where the dataclass refuses
