"""A method's capabilities, not its name, decide how the sweep, the command line and the tables treat it:
a test-only method declared an optimum for one degree of redundancy is treated like the optimum."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest
from conftest import SEED_XML, five_link_xml

from mjredund import solvers, suites, sweep, table
from mjredund.cli import main

SHORT = SEED_XML.replace('name="contour_steps" data="120"', 'name="contour_steps" data="20"')
FIVE_SHORT = five_link_xml().replace('name="contour_steps" data="120"', 'name="contour_steps" data="20"')
NAME = "test-optimum"


@pytest.fixture
def registry():
    """A registry of gpm-rpf and a test-only optimum (gpm-rpf's solver under another name, r = 1 only),
    which leaves with the test: the same dict, which the command line imported by name, and in its order."""
    before = dict(solvers.METHODS)
    rpf = solvers.METHODS["gpm-rpf"]

    def solve(problem, params=None, rng=None):
        return dataclasses.replace(rpf.solve(problem, params, rng), method=NAME)

    solvers.METHODS.clear()
    solvers.METHODS.update({"gpm-rpf": rpf, NAME: dataclasses.replace(
        rpf, name=NAME, solve=solve, paper=False, scores_others=True, needs_redundancy=1)})
    yield solvers.METHODS
    solvers.METHODS.clear()
    solvers.METHODS.update(before)


def test_the_optimum_is_declared_and_nothing_else_scores_the_others():
    assert [m.name for m in solvers.METHODS.values() if m.scores_others] == ["optimal"]
    assert solvers.METHODS["optimal"].needs_redundancy == 1
    assert [m.name for m in solvers.METHODS.values() if m.needs_redundancy is not None] == ["optimal"]
    assert [m.name for m in solvers.METHODS.values() if m.stochastic] == ["ga"]


def test_applies_to_reads_the_declared_redundancy(registry):
    method = registry[NAME]
    assert method.applies_to(1) and not method.applies_to(2)
    assert method.why_not(1) is None
    assert method.why_not(2) == f"{NAME} needs redundancy n − m = 1, the task has 2"
    assert registry["gpm-rpf"].applies_to(7)


def test_the_sweep_runs_a_method_for_one_redundancy_on_four_joint_tasks_only(registry):
    tasks = [suites.Task("four", SHORT, 4), suites.Task("five", FIVE_SHORT, 5)]
    name = {t.task_id: t.name for t in tasks}
    cases = sweep.plan_cases(tasks, [NAME, "gpm-rpf"], ["ccp"], [0, 1], {})
    assert sorted((name[c.task_id], c.method) for c in cases) == [
        ("five", "gpm-rpf"), ("four", "gpm-rpf"), ("four", NAME)]


def _records(method: str, total: float, success: bool = True) -> dict:
    return {"method": method, "total_joint_displacement": total, "success": success,
            "max_position_error": 0.0, "max_orientation_error": 0.0, "min_ccp_clearance": 0.02,
            "min_link_clearance": 0.02, "step_times": [1e-4]}


def test_the_tables_score_the_others_by_the_declared_optimum(registry):
    records = [_records("gpm-rpf", 6.0), _records(NAME, 4.0)]
    assert table.optimum_total(records) == 4.0
    header, rule, rpf, best = table.summary_table(records).splitlines()
    assert header.split()[:4] == ["method", "Σ|Δθ|", "rad", "gap"]
    assert rpf.split()[:3] == ["gpm-rpf", "6", "1.5"] and best.split()[:3] == [NAME, "4", "1"]
    # A failed optimum scores nothing; neither does a method that is no longer registered.
    assert table.optimum_total([_records("gpm-rpf", 6.0), _records(NAME, 4.0, success=False)]) is None
    assert table.optimum_total([_records("gone", 4.0)]) is None
    assert "gap" not in table.summary_table([_records("gpm-rpf", 6.0)]).splitlines()[0]


def test_all_runs_the_declared_optimum_where_it_applies_and_skips_it_elsewhere(registry, capsys, tmp_path):
    four, five = tmp_path / "four.xml", tmp_path / "five.xml"
    four.write_text(SHORT)
    five.write_text(FIVE_SHORT)
    main(["--method", "all", "--model", str(four), "--no-sim", "--json", str(tmp_path / "4.json")])
    out, err = capsys.readouterr()
    assert [r["method"] for r in json.loads(Path(tmp_path / "4.json").read_text())] == ["gpm-rpf", NAME]
    assert "gap" in out.splitlines()[0] and "skipped" not in err
    main(["--method", "all", "--model", str(five), "--no-sim", "--json", str(tmp_path / "5.json")])
    out, err = capsys.readouterr()
    assert [r["method"] for r in json.loads(Path(tmp_path / "5.json").read_text())] == ["gpm-rpf"]
    assert f"{NAME}: skipped: {NAME} needs redundancy n − m = 1, the task has 2" in err
    assert "gap" not in out.splitlines()[0]
