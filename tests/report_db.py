"""A small results database of synthetic but plausible runs (seeded), for the report's tests.

Every failed run carries a message in the task contract's wording of one cause, and the cause it was
made for is returned beside it, so that a test can count causes without the report's classifier.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from pathlib import Path

import numpy as np

from mjredund import resultsdb

# (cause the run was made for, status, message): the wordings of the solvers, the record and the CLI.
FAILURES = (
    ("entered the obstacle", "failed", "step 17: link 2 is 3.10 mm from the obstacle, needs ≥ 10 mm"),
    ("entered the obstacle", "failed", "step 8: CCP 1 is 12.40 mm from the obstacle, needs ≥ 15 mm"),
    ("entered the obstacle", "failed", "step 21: link 3 touches the obstacle (-0.10 mm)"),
    ("entered the obstacle", "failed", "step 30: a guarded distance is ≤ 0: g = Σ 1/d is undefined"),
    ("entered the obstacle", "failed", "step 50: the pose puts the tool 0.70 mm into the obstacle (at most 0.5 mm)"),
    ("entered the obstacle", "failed", "step 40: the tool is 0.80 mm inside the obstacle (at most 0.5 mm)"),
    ("entered the obstacle", "failed", "step 5: guarded distance -0.20 mm ≤ 0 at the start of the step: the "
                                      "criterion is undefined inside the obstacle"),
    ("no feasible step / dead end", "failed", "step 33: no individual satisfies the constraints after 100 "
                                             "generations"),
    ("no feasible step / dead end", "failed", "step 12: no configuration meets the pose and the ccp clearance "
                                             "within 10° per joint of any path that reaches step 11 (θ1 grid 720)"),
    ("ε_d missed", "failed", "step 3: pose error (1.200 mm, 0.100 mm, 0.010°) exceeds ε_d"),
    ("ε_d missed", "failed", "step 9: the transpose iteration missed ε_d after 50 iterations with f_c and 20 "
                            "without"),
    ("the 10° rule", "failed", "step 61: a joint jumps 14.2° (at most 10° between references)"),
    ("joint range", "failed", "step 44: joint 2 leaves its range [-3.1, 3.1] rad (3.2 rad)"),
    ("no feasible step / dead end", "failed", "only 80 of 120 steps were solved"),
    ("tracking in simulation", "failed", "simulation: link 2 clearance 8.10 mm at t = 1.200 s (step 12), "
                                        "needs ≥ 9.5 mm (links mode)"),
    ("error", "error", None),
    ("timeout", "timeout", None),
)

# name, suite, optimum ccp, optimum links (None: unknown), and how hard it is (failure probability).
TASKS = (
    ("paper", "paper", 11.2, 12.4, 0.1),
    ("wide-arm", "standard", 9.8, None, 0.25),
    ("std-017", "standard", None, None, 0.3),
    ("impossible", "standard", None, None, 1.0),
)
DETERMINISTIC = ("gpm-mxdc", "gpm-rpf", "ejm")
GA_SEEDS = range(6)
RPF_ETA = (0.1, 0.3, 0.5)  # the swept parameter
MODES = ("ccp", "links")
_GAP = {"gpm-mxdc": 0.45, "gpm-rpf": 0.25, "ejm": 0.5, "ga": 0.12, "optimal": 0.0}
_STEP_TIME = {"gpm-mxdc": 2e-4, "gpm-rpf": 2.5e-4, "ejm": 5e-5, "ga": 2e-2, "optimal": 1e-3}  # [s]


def make_db(path: str | Path, seed: int = 0) -> list[dict]:
    """Fill a results database at ``path``; returns the runs as dicts with the ``cause`` they were made for."""
    rng = np.random.default_rng(seed)
    causes = itertools.cycle(FAILURES)  # in turn, so that every cause occurs
    con = resultsdb.create(path)
    runs = []
    with con:
        for name, suite, opt_ccp, opt_links, hard in TASKS:
            task_id = hashlib.sha256(name.encode()).hexdigest()
            con.execute("INSERT INTO tasks (task_id, name, suite, n_joints, model, optimum_ccp, optimum_links) "
                        "VALUES (?, ?, ?, 4, ?, ?, ?)", (task_id, name, suite, f"<mujoco model='{name}'/>",
                                                         opt_ccp, opt_links))
            for mode, optimum in (("ccp", opt_ccp), ("links", opt_links)):
                base = optimum if optimum is not None else 10.0 + len(name) * 0.3
                for method, seed_, params in _plan(optimum is not None):
                    runs.append(_insert(con, rng, causes, task_id, name, mode, method, seed_, params, base, hard))
    con.close()
    return runs


def _plan(optimum_known: bool):
    for m in DETERMINISTIC:
        if m == "gpm-rpf":
            for eta in RPF_ETA:
                yield m, None, {"eta": eta, "rho0": 0.02}
        else:
            yield m, None, {}
    for s in GA_SEEDS:
        yield "ga", s, {"population": 50}
    if optimum_known:
        yield "optimal", None, {"grid": 720}


def _insert(con, rng, causes, task_id, task, mode, method, seed, params, base, hard) -> dict:
    failed = rng.random() < (hard if method != "optimal" else 0.0)
    if failed:
        cause, status, message = next(causes)
    else:
        cause, status, message = None, "ok", "ok"
    total = base * (1 + _GAP[method] * (1 + 0.3 * rng.standard_normal()) ** 2 * (method != "optimal"))
    if failed:
        total *= rng.uniform(0.1, 0.9)  # a failed run stops part way
    step_median = _STEP_TIME[method] * rng.lognormal(0, 0.3)
    row = {
        "run_key": hashlib.sha256(json.dumps([task_id, method, mode, seed, params]).encode()).hexdigest(),
        "task_id": task_id, "method": method, "mode": mode, "seed": seed, "params": json.dumps(params),
        "status": status, "success": int(status == "ok"), "message": message,
        "total_joint_displacement": None if status in ("error", "timeout") else float(total),
        "step_time_median": None if status in ("error", "timeout") else float(step_median),
        "step_time_p95": None if status in ("error", "timeout") else float(step_median * rng.uniform(1.2, 3)),
        "sim_ok": None if status in ("error", "timeout") else int(cause != "tracking in simulation"),
        "error": "RuntimeError: lost the path" if status == "error" else None,
        "version": "0.1.0", "started_at": "2026-01-01T00:00:00Z",
    }
    con.execute(f"INSERT INTO runs ({', '.join(row)}) VALUES ({', '.join('?' * len(row))})", list(row.values()))
    return {**row, "task": task, "cause": cause}
