"""scripts/studies.py on tiny tasks: the figures it writes are those of the runs, grouped and ranked right."""

from __future__ import annotations

import importlib.util
import json
import sqlite3
from pathlib import Path

import numpy as np
import pytest
from conftest import TINY_SUITE

from mjredund import suites, sweep, tuning
from mjredund.errors import MjRedundError
from mjredund.results import run_method
from mjredund.solvers import make_params
from mjredund.task import CLEARANCE_MODES, Problem

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("studies", ROOT / "scripts" / "studies.py")
studies = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(studies)

# One far-side task of 10 contour steps (feasible in both modes) and two of 8 anywhere (mostly not).
ONE = """
name = "one"
seed = 3
count = 1
contour_steps = 10
contour_start_deg = {uniform = [-15, 35]}
"""
GRID = {"gpm-mxdc": {"psi_max": (0.2, 0.4)}, "gpm-rpf": {"eta": (0.3, 1.0, 3.0)}, "ga": {"population": (10, 20)}}


@pytest.fixture(scope="module")
def one(tmp_path_factory):
    path = tmp_path_factory.mktemp("one") / "one.toml"
    path.write_text(ONE)
    return suites.load_tasks(path)[0]


def _total(task, mode, method, overrides=None, seed=0):
    problem = Problem(task.arm(), mode)
    rec, _ = run_method(problem, method, make_params(method, overrides) if overrides else None, seed)
    return rec["total_joint_displacement"] if rec["success"] else None


@pytest.fixture(scope="module")
def sensitivity(one, tmp_path_factory):
    db = tmp_path_factory.mktemp("sens") / "sens.sqlite"
    return studies.sensitivity(db, one, 0, True, ga_seeds=2, grids=studies.sensitivity_grids(GRID)), db


def test_sensitivity_figures_are_the_runs(one, sensitivity):
    out, _ = sensitivity
    task = one[0]
    detail = {(r[0], r[1], r[2]): r[3:] for r in out["detail"]}
    # Every value of every parameter, under both ψ schedules for MXDC: 2·2 + 3 + 2.
    assert len(detail) == 9
    for mode, col in zip(CLEARANCE_MODES, (1, 3), strict=True):
        assert detail["gpm-rpf", "eta", "1"][col] == f"{_total(task, mode, 'gpm-rpf', {'eta': 1.0}):.3f}"
        const = _total(task, mode, "gpm-mxdc", {"psi_schedule": "constant", "psi_max": 0.2})
        assert detail["gpm-mxdc", "psi_max (constant)", "0.2"][col] == f"{const:.3f}"
        ga = [_total(task, mode, "ga", {"population": 10}, seed) for seed in (0, 1)]
        assert detail["ga", "population", "10"][col - 1] == "2/2"
        assert detail["ga", "population", "10"][col] == f"{np.mean(ga):.3f}"


def test_sensitivity_best_value_and_its_standing(one, sensitivity):
    out, _ = sensitivity
    task = one[0]
    h = out["headers"]
    for row in out["summary"]:
        method, parameter, mode = row[:3]
        col = 4 + 2 * CLEARANCE_MODES.index(mode)
        got = {r[2]: float(r[col]) for r in out["detail"] if r[:2] == [method, parameter] and r[col] != "–"}
        best = row[h.index("best value")]  # every run of the tiny task succeeds: the least mean wins
        assert got[best] == min(got.values())  # (to the table's rounding: a tie may go either way)
        assert row[h.index("Σ|Δθ| at best [rad]")] == f"{got[best]:.3f}"
        optimum = _total(task, mode, "optimal")
        assert float(row[h.index("best ÷ optimum")]) == pytest.approx(got[best] / optimum, abs=2e-3)  # both rounded
        default = {"gpm-mxdc": "0.4", "gpm-rpf": "0.3"}.get(method) if "constant" not in parameter else None
        assert row[h.index("at the default [rad]")] == (f"{got[default]:.3f}" if default else "–")
    assert h == studies.SUMMARY_HEADERS[:-1]  # mink is not in this grid: no column to compare with it


def test_sensitivity_figure(sensitivity, tmp_path):
    out, _ = sensitivity
    studies.sensitivity_figure(out, tmp_path / "s.png")
    assert (tmp_path / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_readme_block_replaced_in_place(sensitivity, tmp_path):
    out, _ = sensitivity
    readme = tmp_path / "README.md"
    readme.write_text("# x\n\n<!-- study-sensitivity:start -->\nold\n<!-- study-sensitivity:end -->\n\nafter\n")
    studies.write_readme_block(readme, "study-sensitivity", studies.sensitivity_block(out))
    text = readme.read_text()
    assert "old" not in text and text.endswith("\n\nafter\n") and "| gpm-rpf | eta | ccp |" in text


def test_ga_seeds_against_single_runs(one, tmp_path):
    headers, rows = studies.ga_seeds(tmp_path / "ga.sqlite", one, 3, 0, True)
    for row in rows:
        totals = [_total(one[0], row[0], "ga", seed=s) for s in range(3)]
        assert row[headers.index("succeeded")] == 3
        assert row[headers.index("mean Σ|Δθ| [rad]")] == f"{np.mean(totals):.3f}"
        assert row[headers.index("min [rad]")] == f"{min(totals):.3f}"
        assert row[headers.index("optimum [rad]")] == f"{_total(one[0], row[0], 'optimal'):.3f}"


def test_a_database_of_another_plan_is_refused(one, tmp_path):
    db = tmp_path / "s.sqlite"
    studies.run_study(db, one, ["gpm-rpf"], [0], {}, 0, progress=False)
    studies.run_study(db, one, ["gpm-rpf"], [0], {}, 0, progress=False)  # the same plan resumes
    with pytest.raises(MjRedundError, match="another plan"):
        studies.run_study(db, one, ["gpm-mxdc"], [0], {}, 0, progress=False)
    studies.run_study(db, one, ["gpm-mxdc"], [0], {}, 0, fresh=True, progress=False)
    con = sqlite3.connect(db)
    assert {m for (m,) in con.execute("SELECT method FROM runs")} == {"gpm-mxdc"}
    con.close()


def test_standard_on_a_tiny_suite(tmp_path):
    suite = tmp_path / "tiny.toml"
    suite.write_text(TINY_SUITE)
    db = tmp_path / "std.sqlite"
    out = studies.standard(db, suite, [0, 1], 0, True, tmp_path / "report", lambda _: None)
    assert (tmp_path / "report" / "index.html").is_file()
    con = sqlite3.connect(db)
    feasible = dict(zip(CLEARANCE_MODES, con.execute("SELECT SUM(feasible_ccp), SUM(feasible_links) FROM tasks")
                        .fetchone(), strict=True))
    h = studies.STANDARD_HEADERS
    by = {(r[0], r[1]): r for r in out["rows"]}
    for (method, mode), row in by.items():
        runs, ok = con.execute("SELECT count(*), SUM(status = 'ok') FROM runs WHERE method = ? AND mode = ?",
                               (method, mode)).fetchone()
        assert row[h.index("runs")] == runs == 2 * (2 if method == "ga" else 1)
        assert row[h.index("succeeded [%] (95 % Wilson)")].startswith(f"{100 * ok / runs:.0f} (")
        on_feasible = con.execute(
            f"SELECT count(*), SUM(r.status = 'ok') FROM runs r JOIN tasks t USING (task_id) WHERE r.method = ? "
            f"AND r.mode = ? AND t.feasible_{mode} = 1", (method, mode)).fetchone()
        assert on_feasible[0] == feasible[mode] * (2 if method == "ga" else 1)
        assert row[h.index("feasible 4-joint tasks")] == ("–" if not feasible[mode] else
                                                          f"{on_feasible[1]}/{on_feasible[0]}")
        if method == "optimal":  # feasibility is the optimum's verdict
            assert on_feasible[1] == on_feasible[0]
        assert row[h.index("infeasible ones")] in ("–", f"0/{(2 - feasible[mode]) * (2 if method == 'ga' else 1)}")
    con.close()
    block = studies.standard_block(out, suite)
    assert f"{out['cases']} cases" in block and "local workers" in block


@pytest.mark.parametrize("argv, words", [(["ga-seeds", "--seeds", "1"], "--seeds must be ≥ 2"),
                                         (["standard", "--suite", "nope.toml"], "nope.toml"),
                                         (["sensitivity", "--workers", "-1"], "--workers"),
                                         (["spatial", "--spatial-suite", "nope.toml"], "--spatial-suite: no such"),
                                         (["spatial", "--spatial-suite", str(ROOT / "suites" / "standard.toml")],
                                          "unknown key"),
                                         (["spatial", "--scheduler", "tcp://127.0.0.1:1"], "--scheduler")])
def test_bad_input_is_one_line_and_creates_nothing(argv, words, tmp_path, capsys):
    results = tmp_path / "results"
    assert studies.main([*argv, "--results", str(results), "--no-readme"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("studies.py: error: ") and words in err, err
    assert not results.exists()


# --- on a spatial arm ------------------------------------------------------------------------------------

PANDA_SHORT = (ROOT / "models" / "panda.xml").read_text().replace('name="contour_steps" data="60"',
                                                                  'name="contour_steps" data="4"')


def test_spatial_grid_sweeps_the_box_as_one_angle_per_joint():
    grid = studies.spatial_grid(7)
    boxes = grid["ga"]["delta_theta"]
    assert all(len(b) == 7 and len(set(b)) == 1 for b in boxes)
    assert [round(np.degrees(b[0]), 9) for b in boxes] == list(studies.SPATIAL_SENSITIVITY["ga"]["delta_theta"])
    assert studies._value(boxes[-1]) == "10° each" and studies._value((0.1, 0.2)) == "(0.1, 0.2)"
    # JSON gives a box back as a list: the study keys it as the tuple it swept.
    assert studies._swept({"delta_theta": list(boxes[0])}) == ("delta_theta", boxes[0])
    assert studies._default("ga", "delta_theta", 7) == boxes[-1]  # the spatial box: the task's 10° step


def test_sensitivity_on_a_spatial_arm(tmp_path):
    model = tmp_path / "panda-short.xml"
    model.write_text(PANDA_SHORT)
    tasks = suites.load_tasks(model)[0]
    grid = studies.sensitivity_grids({"gpm-rpf": {"rho0": (0.02, 0.12)}, "ga": {"delta_theta": (
        (np.radians(6.0),) * 7, (np.radians(10.0),) * 7)}})
    out = studies.sensitivity(tmp_path / "s.sqlite", tasks, 0, True, ga_seeds=1, grids=grid, spatial_n=7)
    detail = {(r[0], r[1], r[2]): r[3:] for r in out["detail"]}
    assert set(detail) == {("gpm-rpf", "rho0", "0.02"), ("gpm-rpf", "rho0", "0.12"), ("ga", "delta_theta", "6° each"),
                           ("ga", "delta_theta", "10° each")}
    problem_total = _spatial_total(model, "links", "ga", {"delta_theta": (np.radians(10.0),) * 7})
    assert detail["ga", "delta_theta", "10° each"][3] == f"{problem_total:.3f}"
    summary = {(r[0], r[2]): r for r in out["summary"]}
    at_default = out["headers"].index("at the default [rad]")
    assert summary["ga", "links"][at_default] == f"{problem_total:.3f}"  # 10° is the spatial default
    block = studies.sensitivity_block(out, "panda", "models/panda.xml")
    assert block.startswith("#### Parameter sensitivity on the panda task\n")
    assert "`python scripts/studies.py sensitivity --model models/panda.xml`" in block
    assert "results/panda-sensitivity.sqlite" in block and "(docs/sensitivity-panda.png)" in block
    studies.sensitivity_figure(out, tmp_path / "s.png", "panda")
    assert (tmp_path / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def _spatial_total(model, mode, method, overrides):
    from mjredund.arms import load_any, problem_for

    rec, _ = run_method(problem_for(load_any(model), mode), method, make_params(method, overrides), 0)
    return rec["total_joint_displacement"] if rec["success"] else None


# --- the spatial study --------------------------------------------------------------------------------

TINY_SPATIAL = """
name = "tiny-spatial"
seed = 11
count = 4
arm = "iiwa"
post_distance = 0.71
contour_height = 0.45
steps = 4
[[family]]
name = "turned"
post_bearing_deg = {uniform = [-20, 20]}
"""


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    """The spatial study on 4 iiwa tasks, gpm-rpf tuned on one: (its folder, tasks, plan, lines, output)."""
    tmp_path = tmp_path_factory.mktemp("spatial-study")
    suite = tmp_path / "tiny.toml"
    suite.write_text(TINY_SPATIAL)
    tasks, _ = suites.load_tasks(suite)
    plan = studies.spatial_plan(tasks, ["gpm-rpf"], [0], tuning_tasks=1)
    lines = []
    out = studies.spatial(tmp_path / "s.sqlite", suite, [0], 0, True, tmp_path / "report", lines.append,
                          tuning_tasks=1, methods=["gpm-rpf"])
    return tmp_path, tasks, plan, lines, out


def test_spatial_study_tunes_on_training_tasks_and_scores_defaults_and_tuned_on_both_splits(tiny_study):
    tmp_path, tasks, plan, lines, out = tiny_study
    suite = tmp_path / "tiny.toml"
    assert len(plan["tuning"]) == 1 and plan["tuning"][0].split == "train"
    assert plan["test"] and all(t.split == "test" for t in plan["test"])
    assert len(plan["train"]) + len(plan["test"]) == len(tasks) == 4
    assert lines[0].startswith(f"spatial: 4 tasks, tuning on 1 of the {len(plan['train'])} of the training split, "
                               f"{len(plan['test'])} held out: about {plan['cases']} cases, about ")
    con = sqlite3.connect(tmp_path / "s.sqlite")
    try:
        split = dict(con.execute("SELECT task_id, split FROM tasks"))
        params = {}
        for task_id, p in con.execute("SELECT task_id, params FROM runs WHERE method = 'gpm-rpf'"):
            params.setdefault(task_id, set()).add(p)
        tuned = dict(((m, d), c) for m, d, c in con.execute("SELECT method, mode, config FROM tuned"))
        held = con.execute("SELECT r.mode, count(*), SUM(r.status = 'ok') FROM runs r JOIN tasks t ON "
                           "t.task_id = r.task_id WHERE t.split = 'test' AND r.method = 'gpm-rpf' AND "
                           "r.params = '{}' GROUP BY r.mode").fetchall()
    finally:
        con.close()
    # The search ran on the tuning task only; every task, of either split, has the defaults and the tuned
    # point (one and the same when the defaults won).
    tuning_id = plan["tuning"][0].task_id
    assert split[tuning_id] == "train" and len(params[tuning_id]) == len(tuning.configurations("gpm-rpf"))
    chosen = {"{}"} | {sweep.canonical_params(tuning.realise("gpm-rpf", json.loads(c), 7)) for c in tuned.values()}
    assert set(params) == {t.task_id for t in tasks}
    assert all(p == chosen for k, p in params.items() if k != tuning_id)
    rows = {r[1]: r for r in out["rows"]}
    for mode, n, ok in held:
        assert rows[mode][2].startswith(f"{ok}/{n} (")
    assert {r[0] for r in out["training"]} == {"gpm-rpf"} and len(out["feasible"]) == 1
    assert (tmp_path / "report" / "index.html").exists()
    block = studies.spatial_block(out, suite)
    assert block.startswith("### 4. The seven-joint arms") and "| gpm-rpf | ccp |" in block
    studies.spatial_figure(out["by_split"], tmp_path / "success.png")
    assert (tmp_path / "success.png").stat().st_size > 5000


def test_the_spatial_reports_page_shows_both_splits_and_the_thumbnails_in_chromium(tiny_study):
    from test_report import _browser_or_skip, _chromium

    tmp_path, tasks, plan, _, out = tiny_study
    sync_playwright = _browser_or_skip()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=_chromium(), args=studies.CHROMIUM_FLAGS)
        try:
            page = browser.new_page()
            page.goto((tmp_path / "report" / "index.html").resolve().as_uri(), wait_until="load")
            rows = page.evaluate("() => [...document.querySelectorAll('table#splits tbody tr')].map(r => "
                                 "[...r.cells].map(c => c.textContent))")
            thumbs = page.evaluate("() => [...document.querySelectorAll('div.gallery img')].map(i => "
                                   "[i.complete, i.naturalWidth])")
        finally:
            browser.close()
    # Per split, mode: the defaults' and the tuned runs, as the study's own figures count them.
    want = {(r["split"], r["mode"]): r for r in out["by_split"]}
    assert [(row[0], row[2]) for row in rows] == [(s, m) for s in ("held-out", "training") for m in ("ccp", "links")]
    for row in rows:
        figures = want["test" if row[0] == "held-out" else "train", row[2]]
        assert row[3] == str(figures["defaults"]["runs"]) and row[9] == str(figures["tuned"]["runs"])
    assert figures["defaults"]["runs"] == len(plan["train"])  # the training split's every task, at the defaults
    assert len(thumbs) == len(tasks) and all(done and width > 0 for done, width in thumbs)


def test_the_screenshot_starts_where_it_is_asked_to(tiny_study):
    from PIL import Image
    from test_report import _browser_or_skip

    _browser_or_skip()
    page = tiny_study[0] / "report" / "index.html"
    top, tasks = tiny_study[0] / "top.png", tiny_study[0] / "tasks.png"
    studies.screenshot(page, top, (800, 300))
    studies.screenshot(page, tasks, (800, 300), start="h2#Spatial_tasks")
    a, b = (np.asarray(Image.open(p).convert("RGB")) for p in (top, tasks))
    assert a.shape == b.shape == (300, 800, 3) and not np.array_equal(a, b)
