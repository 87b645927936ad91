"""The results database: one SQLite file of tasks and runs, written by one process (the sweep's driver).

The schema is documented in ``docs/results-db.md``; its version is SQLite's ``user_version``. A run's
figures are the result record's keys under the same names (lengths [m], angles [rad], times [s]).
"""

from __future__ import annotations

import contextlib
import functools
import sqlite3
from collections.abc import Iterator
from pathlib import Path

from mjredund.errors import MjRedundError

# 2: runs.failure_kind and runs.sim_failure_kind (the names of mjredund.failures.FailureKind).
# 3: tasks.arm (a spatial arm's model name).
# 4: tasks.split (train / test, mjredund.suites.split_of) and the table tuned (mjredund.tuning).
SCHEMA_VERSION = 4
# The columns each version added to the one before, by the older version: a database of that version is
# read as it is (the columns read as NULL) and brought up to date by create(). Version 2 could sweep only
# the planar arm, so NULL is each of its tasks' arm; a task of version 3 gets its split when a sweep
# stores it again. A new table (tuned) is made by create() and needs no entry.
UPGRADES = {2: (("tasks", "arm", "TEXT"),), 3: (("tasks", "split", "TEXT"),)}

# Figures of the result record stored as columns, in the record's units; with --sim also SIM_COLUMNS.
RUN_FIGURES = (
    ("success", "INTEGER"),
    ("message", "TEXT"),
    ("failed_step", "INTEGER"),
    ("failure_kind", "TEXT"),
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
    ("sim_failure_kind", "TEXT"),
)
STATUSES = ("ok", "failed", "error", "timeout")
# Every column of a run but its times and its host: what agrees bit for bit wherever the case ran.
PORTABLE_COLUMNS = ("run_key", "task_id", "method", "mode", "seed", "params", "status", "version",
                    "joint_references", "error", *(c for c, _ in RUN_FIGURES + SIM_COLUMNS if c not in (
                        "solve_time", "step_time_median", "step_time_p95", "sim_realtime_factor")))

SCHEMA = f"""
CREATE TABLE IF NOT EXISTS tasks (
  task_id TEXT PRIMARY KEY,          -- sha256 of the model's MJCF text
  name TEXT NOT NULL,
  suite TEXT,
  n_joints INTEGER NOT NULL,
  model TEXT NOT NULL,               -- the MJCF text itself
  optimum_ccp REAL,                  -- least Σ|Δθ| [rad] in ccp mode; NULL where none exists or unknown
  optimum_links REAL,
  feasible_ccp INTEGER,              -- 1 / 0 where known (the optimum runs on the task), else NULL
  feasible_links INTEGER,
  arm TEXT,                          -- a spatial arm's model name (<mujoco model=…>); NULL: the planar arm
  split TEXT                         -- train / test (mjredund.suites.split_of); NULL: stored before splits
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
  wall_s REAL,
  CHECK ((status = 'ok') = (failure_kind IS NULL))  -- every failure has a kind, error and timeout too
);
-- The best configuration per method and mode that mjredund.tuning.tune found on the training split.
CREATE TABLE IF NOT EXISTS tuned (
  method TEXT NOT NULL,
  mode TEXT NOT NULL,
  config TEXT NOT NULL,              -- JSON object of the search point (tuning.realise makes a task's params)
  train_tasks INTEGER NOT NULL,
  train_runs INTEGER NOT NULL,
  train_success REAL NOT NULL,       -- share of the training runs of status ok
  train_gap_median REAL,             -- median Σ|Δθ| ÷ optimum of its ok runs where the optimum is known
  train_mean_total REAL,             -- mean Σ|Δθ| [rad] of its ok runs
  configs INTEGER NOT NULL,          -- configurations searched
  version TEXT NOT NULL,
  tuned_at TEXT NOT NULL,            -- ISO 8601, UTC
  PRIMARY KEY (method, mode)
);
CREATE INDEX IF NOT EXISTS runs_by_method ON runs (method, mode);
CREATE INDEX IF NOT EXISTS runs_by_task ON runs (task_id);
"""


def _what_to_do(version: int) -> str:
    """What to do with a database of schema ``version``, not ours. An older one kept each failure's message
    only: its kinds are not guessed from the messages, whose wording has changed between versions, but
    made by running the cases again."""
    if version > SCHEMA_VERSION:
        return "it was written by a newer mjredund: update mjredund to read it"
    return "it has no failure kinds: sweep again into a new --db file (the same command, another path)"


_SIDECARS = ("-wal", "-shm")  # SQLite's files beside a WAL database while it is open


@functools.cache
def _columns() -> dict[str, frozenset[str]]:
    """The columns of each table of SCHEMA."""
    con = sqlite3.connect(":memory:")
    try:
        con.executescript(SCHEMA)
        return {t: frozenset(r[1] for r in con.execute(f"PRAGMA table_info({t})")) for t in ("tasks", "runs")}
    finally:
        con.close()


def _readable() -> list[int]:
    """The schema versions this version reads: its own and those it upgrades (UPGRADES)."""
    return sorted({SCHEMA_VERSION, *UPGRADES})


def _added_since(version: int) -> dict[str, set[str]]:
    """The columns of each table that databases of ``version`` lack (UPGRADES)."""
    out: dict[str, set[str]] = {}
    for v in range(version, SCHEMA_VERSION):
        for table, column, _ in UPGRADES[v]:
            out.setdefault(table, set()).add(column)
    return out


def _kind(con: sqlite3.Connection, path: Path) -> str:
    """"ours" for a results database of this schema, "older" for one of a version it upgrades (UPGRADES),
    "empty" for a database with nothing in it; any other is MjRedundError (a file that is no database,
    another schema, or another program's tables)."""
    try:
        version = con.execute("PRAGMA user_version").fetchone()[0]
        objects = con.execute("SELECT count(*) FROM sqlite_master").fetchone()[0]
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
        have = {t: {r[1] for r in con.execute(f"PRAGMA table_info({t})")} for t in _columns() if t in tables}
    except sqlite3.DatabaseError as exc:
        raise MjRedundError(f"{path}: not a results database ({exc})") from None
    if not objects and not version:
        return "empty"
    if len(have) < len(_columns()):
        raise MjRedundError(f"{path}: not a results database (no tasks and runs tables)")
    if version not in _readable():
        raise MjRedundError(f"{path}: results database of schema version {version}, this version reads "
                            f"{' or '.join(map(str, _readable()))}; {_what_to_do(version)}")
    added = _added_since(version)
    for table, columns in _columns().items():
        if missing := sorted(columns - added.get(table, set()) - have[table]):
            raise MjRedundError(f"{path}: not a results database (its table {table} has no column "
                                f"{', '.join(missing[:3])}{', …' if len(missing) > 3 else ''})")
    return "ours" if version == SCHEMA_VERSION else "older"


def has_column(con: sqlite3.Connection, table: str, column: str) -> bool:
    """Whether ``table`` has ``column``: a database read as it is, of an older version (UPGRADES), may lack
    one."""
    return any(r[1] == column for r in con.execute(f"PRAGMA table_info({table})"))


def _connect_read_only(path: Path) -> sqlite3.Connection:
    if not path.is_file():
        raise MjRedundError(f"results database not found: {path}")
    try:
        return sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    except sqlite3.DatabaseError as exc:
        raise MjRedundError(f"{path}: cannot open the results database ({exc})") from None


@contextlib.contextmanager
def _read_only(path: Path, empty_ok: bool) -> Iterator[sqlite3.Connection]:
    """``path`` opened read-only and checked (:func:`_kind`); leaving, the -wal and -shm files the read made
    are gone again (reading a WAL database makes them, and a read-only connection cannot remove them)."""
    before = {s for s in _SIDECARS if Path(f"{path}{s}").exists()}
    con = _connect_read_only(path)
    try:
        if _kind(con, path) == "empty" and not empty_ok:
            raise MjRedundError(f"{path}: not a results database (no tasks and runs tables)")
        yield con
    finally:
        con.close()
        if any(s not in before and Path(f"{path}{s}").exists() for s in _SIDECARS):
            _fold_sidecars(path)


def _fold_sidecars(path: Path) -> None:
    """Let SQLite remove the -wal and -shm files: the last connection that may write does so as it closes,
    and it leaves them to any other program that has the database open (deleting them by hand would not)."""
    with contextlib.suppress(sqlite3.Error):
        con = sqlite3.connect(path)
        try:
            con.execute("SELECT count(*) FROM sqlite_master").fetchone()
        finally:
            con.close()


def check(path: str | Path) -> None:
    """MjRedundError, with nothing changed, unless ``path`` is missing, empty or a results database of this
    schema: what :func:`create` may open."""
    path = Path(path)
    if path.is_file() and path.stat().st_size:
        with _read_only(path, empty_ok=True):
            pass


def create(path: str | Path) -> sqlite3.Connection:
    """Open (creating it and its folder if needed) a results database at ``path`` in WAL mode, schema in
    place. An existing file is checked read-only first (:func:`check`): another program's database is never
    changed, not even to WAL."""
    check(path)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    con = sqlite3.connect(str(path))
    con.execute("PRAGMA journal_mode=WAL")
    version = con.execute("PRAGMA user_version").fetchone()[0]
    with con:
        for v in range(version, SCHEMA_VERSION) if version in UPGRADES else ():
            for table, column, kind in UPGRADES[v]:
                con.execute(f"ALTER TABLE {table} ADD COLUMN {column} {kind}")
        con.executescript(SCHEMA)
        con.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
    return con


def open_existing(path: str | Path) -> sqlite3.Connection:
    """Open an existing results database read-only; MjRedundError if missing or not one of this schema.
    Closing it may leave -wal and -shm files beside it: :func:`reading` does not."""
    path = Path(path)
    con = _connect_read_only(path)
    try:
        if _kind(con, path) == "empty":
            raise MjRedundError(f"{path}: not a results database (no tasks and runs tables)")
    except MjRedundError:
        con.close()
        raise
    return con


def reading(path: str | Path) -> contextlib.AbstractContextManager[sqlite3.Connection]:
    """``with reading(path) as con``: an existing results database read-only, as :func:`open_existing`;
    leaving, the -wal and -shm files the read made are removed, also when the database is refused."""
    return _read_only(Path(path), empty_ok=False)
