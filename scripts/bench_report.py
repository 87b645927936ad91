"""Time the benchmark report on a large synthetic results database (10⁵ runs by default).

    python scripts/bench_report.py [--runs 100000] [--keep DIR]

Builds the database (100 tasks, both modes, the five methods, seeds and swept parameters, failures of
every cause), then prints the time to aggregate it and the time to write the page with its figures.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from mjredund import failures, report, resultsdb

TASKS = 100
# One failure per cause, by the code's wording: (kind, message).
MESSAGES = tuple((w.kind.value, "step 17: " + w(**{name: 1 for name, _ in w.fields()}).text) for w in (
    failures.LINK_CLEARANCE, failures.GA_STALL, failures.POSE, failures.JUMP, failures.RANGE, failures.SIM_CLEARANCE))


def _plan(runs: int):
    """Per task and mode: (method, seed, params) so that the database holds about ``runs`` runs."""
    per = max(runs // (TASKS * 2), 5)
    sweep = max((per - 1) // 8, 1)
    plan = [("optimal", None, {})]
    plan += [("gpm-mxdc", None, {"psi_max": round(0.05 * (i + 1), 3)}) for i in range(sweep)]
    plan += [("gpm-rpf", None, {"eta": round(0.05 * (i + 1), 3)}) for i in range(sweep)]
    plan += [("ejm", None, {"max_iterations": 10 * (i + 1)}) for i in range(sweep)]
    plan += [("ga", s, {}) for s in range(max(per - len(plan), 1))]
    return plan


def build(path: Path, runs: int, seed: int = 0) -> int:
    rng = np.random.default_rng(seed)
    con = resultsdb.create(path)
    plan = _plan(runs)
    gap = {"optimal": 0.0, "gpm-mxdc": 0.45, "gpm-rpf": 0.25, "ejm": 0.5, "ga": 0.12}
    step = {"optimal": 1e-3, "gpm-mxdc": 2e-4, "gpm-rpf": 2.5e-4, "ejm": 5e-5, "ga": 2e-2}
    rows = []
    with con:
        for t in range(TASKS):
            task_id = hashlib.sha256(f"task{t}".encode()).hexdigest()
            opt = (10 + rng.uniform(0, 5), 11 + rng.uniform(0, 5)) if t % 2 == 0 else (None, None)
            con.execute("INSERT INTO tasks (task_id, name, suite, n_joints, model, optimum_ccp, optimum_links) "
                        "VALUES (?, ?, 'standard', 4, '<mujoco/>', ?, ?)", (task_id, f"std-{t:03d}", *opt))
            hard = rng.uniform(0, 0.6)
            for mode, optimum in zip(("ccp", "links"), opt, strict=True):
                base = optimum or 12.0
                n = len(plan)
                fail = rng.random(n) < hard
                cause = rng.integers(len(MESSAGES) + 2, size=n)  # + error, timeout
                noise = rng.standard_normal(n)
                times = rng.lognormal(0, 0.3, n)
                for i, (method, s, params) in enumerate(plan):
                    if method == "optimal" and optimum is None:
                        continue
                    status, kind, message = "ok", None, "ok"
                    if fail[i] and method != "optimal":
                        status = ("failed",) * len(MESSAGES) + ("error", "timeout")
                        status = status[cause[i]]
                        kind, message = MESSAGES[cause[i]] if cause[i] < len(MESSAGES) else (status, None)
                    p = json.dumps(params, sort_keys=True)
                    key = hashlib.sha256(f"{task_id}{method}{mode}{s}{p}".encode()).hexdigest()
                    total = base * (1 + gap[method] * (1 + 0.3 * noise[i]) ** 2)
                    st = step[method] * times[i]
                    rows.append((key, task_id, method, mode, s, p, status, int(status == "ok"), message, kind,
                                 total, st, st * 2, "0.1.0", "2026-01-01T00:00:00Z"))
        con.executemany("INSERT INTO runs (run_key, task_id, method, mode, seed, params, status, success, message, "
                        "failure_kind, total_joint_displacement, step_time_median, step_time_p95, version, "
                        "started_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", rows)
    con.close()
    return len(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=100_000, help="about this many runs (default: %(default)s)")
    p.add_argument("--keep", metavar="DIR", help="write the database and the report here instead of a temp folder")
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        where = Path(args.keep or tmp)
        where.mkdir(parents=True, exist_ok=True)
        db = where / "bench.db"
        db.unlink(missing_ok=True)
        t0 = time.perf_counter()
        n = build(db, args.runs)
        t1 = time.perf_counter()
        con = resultsdb.open_existing(db)
        data = report.collect(con, source=db.name)
        con.close()
        t2 = time.perf_counter()
        report.write_report(data, where / "report")
        t3 = time.perf_counter()
    print(f"database: {n} runs on {TASKS} tasks, built in {t1 - t0:.1f} s")
    print(f"report:   aggregate {t2 - t1:.2f} s, figures and page {t3 - t2:.2f} s, total {t3 - t1:.2f} s")


if __name__ == "__main__":
    main()
