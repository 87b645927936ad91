"""The results database: one SQLite file of tasks and runs, written by one process (the sweep's driver).

The schema is documented in ``docs/results-db.md``; its version is SQLite's ``user_version``. A run's
figures are the result record's keys under the same names (lengths [m], angles [rad], times [s]).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from mjredund.errors import MjRedundError

SCHEMA_VERSION = 1

# Figures of the result record stored as columns, in the record's units; with --sim also SIM_COLUMNS.
RUN_FIGURES = (
    ("success", "INTEGER"),
    ("message", "TEXT"),
    ("failed_step", "INTEGER"),
    ("total_joint_displacement", "REAL"),
    ("max_position_error", "REAL"),
    ("max_orientation_error", "REAL"),
    ("min_ccp_clearance", "REAL"),
    ("min_link_clearance", "REAL"),
    ("solve_time", "REAL"),
    ("step_time_median", "REAL"),
    ("step_time_p95", "REAL"),
    ("iterations_median", "REAL"),
)
SIM_COLUMNS = (
    ("sim_max_position_error", "REAL"),
    ("sim_max_orientation_error", "REAL"),
    ("sim_min_link_clearance", "REAL"),
    ("sim_min_tool_clearance", "REAL"),
    ("sim_contacts", "INTEGER"),
    ("sim_realtime_factor", "REAL"),
    ("sim_ok", "INTEGER"),
    ("sim_message", "TEXT"),
)
STATUSES = ("ok", "failed", "error", "timeout")

SCHEMA = f"""
CREATE TABLE IF NOT EXISTS tasks (
  task_id TEXT PRIMARY KEY,          -- sha256 of the model's MJCF text
  name TEXT NOT NULL,
  suite TEXT,
  n_joints INTEGER NOT NULL,
  model TEXT NOT NULL,               -- the MJCF text itself
  optimum_ccp REAL,                  -- least Σ|Δθ| [rad] in ccp mode; NULL where none exists or unknown
  optimum_links REAL,
  feasible_ccp INTEGER,              -- 1 / 0 where known (n = 4), else NULL
  feasible_links INTEGER
);
CREATE TABLE IF NOT EXISTS runs (
  run_key TEXT PRIMARY KEY,          -- sha256 of task_id, method, mode, seed, canonical params, version
  task_id TEXT NOT NULL REFERENCES tasks(task_id),
  method TEXT NOT NULL,
  mode TEXT NOT NULL,
  seed INTEGER,                      -- NULL for deterministic methods
  params TEXT NOT NULL,              -- JSON object of the parameters that were set
  status TEXT NOT NULL CHECK (status IN ({", ".join(repr(s) for s in STATUSES)})),
  {", ".join(f"{name} {kind}" for name, kind in RUN_FIGURES + SIM_COLUMNS)},
  joint_references TEXT,             -- JSON list of lists, k = 0 first
  error TEXT,                        -- the exception's text (status error / timeout)
  host TEXT,
  version TEXT NOT NULL,
  started_at TEXT NOT NULL,          -- ISO 8601, UTC
  wall_s REAL
);
CREATE INDEX IF NOT EXISTS runs_by_method ON runs (method, mode);
CREATE INDEX IF NOT EXISTS runs_by_task ON runs (task_id);
"""


def create(path: str | Path) -> sqlite3.Connection:
    """Open (creating it and its folder if needed) a results database at ``path`` in WAL mode, schema in
    place."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    con = sqlite3.connect(str(path))
    con.execute("PRAGMA journal_mode=WAL")
    version = con.execute("PRAGMA user_version").fetchone()[0]
    has_tables = con.execute("SELECT count(*) FROM sqlite_master WHERE type = 'table'").fetchone()[0]
    if has_tables and version != SCHEMA_VERSION:
        con.close()
        raise MjRedundError(f"{path}: results database of schema version {version}, this version reads "
                            f"{SCHEMA_VERSION}")
    with con:
        con.executescript(SCHEMA)
        con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
    return con


def open_existing(path: str | Path) -> sqlite3.Connection:
    """Open an existing results database read-only; MjRedundError if missing or of another schema."""
    path = Path(path)
    if not path.is_file():
        raise MjRedundError(f"results database not found: {path}")
    try:
        con = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
        version = con.execute("PRAGMA user_version").fetchone()[0]
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    except sqlite3.DatabaseError as exc:
        raise MjRedundError(f"{path}: not a results database ({exc})") from None
    if not {"tasks", "runs"} <= tables:
        con.close()
        raise MjRedundError(f"{path}: not a results database (no tasks and runs tables)")
    if version != SCHEMA_VERSION:
        con.close()
        raise MjRedundError(f"{path}: results database of schema version {version}, this version reads "
                            f"{SCHEMA_VERSION}")
    return con
