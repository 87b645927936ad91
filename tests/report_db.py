"""A small results database of synthetic but plausible runs (seeded), for the report's tests.

Every failed run carries a failure kind and a message made by the code's own wording of it
(:data:`mjredund.failures.WORDINGS`, or the status error / timeout), and the cause it was made for is
returned beside it, so that a test can count causes without the report's SQL.
"""

from __future__ import annotations

import hashlib
import itertools
import json
from pathlib import Path

import numpy as np

from mjredund import failures, report, resultsdb
from mjredund.failures import FailureKind

# Values for a wording's fields that read as the code would fill them; any other field is a number.
_SAMPLE = {"need": "≥ 10 mm", "where": "t = 1.200 s (step 12)", "mode": "links", "solver": "daqp",
           "requirement": "every CCP 15 mm and links 1-3 0.05 mm clear of the obstacle",
           "broken": "pose outside ε_d (|e| = 1.200 mm, 0.100 mm, 0.010°)", "warnings": "mjWARN_BADQACC"}


def message_of(wording: failures.Wording, step: int = 17) -> str:
    """A failed record's message in ``wording``, with the prefix the record gives that kind."""
    text = wording(**{name: _SAMPLE.get(name, 3.1 if spec[-1:] in ("f", "g") else 2)
                      for name, spec in wording.fields()}).text
    if wording.kind in failures.SIMULATION_KINDS:
        return failures.SIMULATION_PREFIX + text  # the executed motion names its time and step inside
    if wording.kind is FailureKind.INCOMPLETE:
        return text
    return failures.step_prefix(step) + text


# (cause the run was made for, status, failure kind, message): every wording of the code, and the
# statuses of a case that did not finish.
FAILURES = tuple(
    [(report.CAUSE_OF[w.kind], "failed", w.kind.value, message_of(w, 5 + i)) for i, w in enumerate(failures.WORDINGS)]
    + [(report.CAUSE_OF[k], k.value, k.value, None) for k in (FailureKind.ERROR, FailureKind.TIMEOUT)])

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
        cause, status, kind, message = next(causes)
    else:
        cause, status, kind, message = None, "ok", None, "ok"
    simulated = kind is not None and FailureKind(kind) in failures.SIMULATION_KINDS
    total = base * (1 + _GAP[method] * (1 + 0.3 * rng.standard_normal()) ** 2 * (method != "optimal"))
    if failed:
        total *= rng.uniform(0.1, 0.9)  # a failed run stops part way
    step_median = _STEP_TIME[method] * rng.lognormal(0, 0.3)
    row = {
        "run_key": hashlib.sha256(json.dumps([task_id, method, mode, seed, params]).encode()).hexdigest(),
        "task_id": task_id, "method": method, "mode": mode, "seed": seed, "params": json.dumps(params),
        "status": status, "success": int(status == "ok"), "message": message, "failure_kind": kind,
        "total_joint_displacement": None if status in ("error", "timeout") else float(total),
        "step_time_median": None if status in ("error", "timeout") else float(step_median),
        "step_time_p95": None if status in ("error", "timeout") else float(step_median * rng.uniform(1.2, 3)),
        "sim_ok": None if status in ("error", "timeout") else int(not simulated),
        "sim_failure_kind": kind if simulated else None,
        "error": "RuntimeError: lost the path" if status == "error" else None,
        "version": "0.1.0", "started_at": "2026-01-01T00:00:00Z",
    }
    con.execute(f"INSERT INTO runs ({', '.join(row)}) VALUES ({', '.join('?' * len(row))})", list(row.values()))
    return {**row, "task": task, "cause": cause}
