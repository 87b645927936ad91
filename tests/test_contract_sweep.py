"""The sweep's and the tools' contract under signals, hostile schedulers and foreign databases: every
interruption is one line and 130, every refusal one line and 2 with nothing created or changed, and no
process (driver, worker, Dask client) prints a traceback."""

from __future__ import annotations

import concurrent.futures
import contextlib
import http.server
import os
import random
import re
import signal
import socket
import sqlite3
import subprocess
import sys
import threading
import time
import tracemalloc
from pathlib import Path

import pytest
from conftest import TINY_SUITE

from mjredund import cli_support, render, report_cli, resultsdb, solvers, suites, sweep, sweep_cli
from mjredund.errors import MjRedundError

ROOT = Path(__file__).resolve().parents[1]
TESTS = Path(__file__).resolve().parent
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(TESTS)])}
HANG = 120.0  # [s] a process that has not ended by then is hung (cold numba caches compile for ~20 s): only a
# hang detector, never a speed bound
NOTE = "the rows written so far are kept, the same command resumes"


@pytest.fixture
def hooks(monkeypatch):
    """``--plugin sweep_hooks`` in this process: its test-only methods registered afresh (whatever imported
    it before), in a registry of their own that leaves with the test, and registered afresh after it too."""
    monkeypatch.setattr(solvers, "METHODS", dict(solvers.METHODS))
    sys.modules.pop("sweep_hooks", None)
    yield
    sys.modules.pop("sweep_hooks", None)


@pytest.fixture(scope="module")
def suite_file(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("suite") / "tiny.toml"
    path.write_text(TINY_SUITE)
    return path


def script(name: str) -> str:
    return str(ROOT / "scripts" / f"{name}.py")


def start(argv: list[str], env: dict | None = None, **kw) -> subprocess.Popen:
    """A tool in its own session, so that a signal can go to its process group as a terminal's Ctrl-C does."""
    return subprocess.Popen([sys.executable, *argv], env=env or ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True, **kw)


def finish(proc: subprocess.Popen) -> tuple[str, str]:
    try:
        return proc.communicate(timeout=HANG)
    except subprocess.TimeoutExpired:
        pytest.fail(f"hung: {proc.args}")
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def caught(pid: int) -> int:
    """The signals the process catches (Linux: SigCgt of /proc/PID/status), as a bit mask."""
    with contextlib.suppress(OSError):
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("SigCgt:"):
                return int(line.split()[1], 16)
    return 0


def wait_for_the_tool(proc: subprocess.Popen) -> None:
    """Until the script's first statement has run: it catches SIGTERM, which Python itself never does.
    (A signal before it meets the interpreter's own start-up, which no program of its can handle.)"""
    deadline = time.monotonic() + HANG
    while not caught(proc.pid) & (1 << (signal.SIGTERM - 1)):
        assert proc.poll() is None and time.monotonic() < deadline, "the tool never started"
        time.sleep(0.002)


def rows(db: Path) -> int:
    if not db.exists():
        return 0
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        return con.execute("SELECT count(*) FROM runs").fetchone()[0]
    except sqlite3.OperationalError:  # the driver is creating the schema
        return 0
    finally:
        con.close()


def wait_for_rows(proc: subprocess.Popen, db: Path, n: int = 1) -> None:
    deadline = time.monotonic() + HANG
    while rows(db) < n:
        assert proc.poll() is None and time.monotonic() < deadline, "no rows"
        time.sleep(0.02)


def assert_one_line(err: str, start: str) -> None:
    assert "Traceback" not in err and err.count("\n") == 1 and err.startswith(start), err


# --- row 1 and the signals: any number of signals at any moment -----------------------------------

def slow_sweep(suite_file: Path, db: Path, workers: str) -> list[str]:
    """Two fast cases, then one that sleeps for two minutes: the sweep is alive whenever a signal comes."""
    return [script("sweep"), "--tasks", str(suite_file), "--db", str(db), "--methods", "gpm-rpf,test-slow",
            "--workers", workers, "--plugin", "sweep_hooks", "--quiet"]


def long_run(out: Path) -> list[str]:
    """A two-minute video of the motion: rendering it takes far longer than any moment the loop picks."""
    return [script("run"), "--method", "gpm-rpf", "--step-time", "1", "--render", "--out", str(out), "--quiet"]


def have_gl() -> bool:
    try:
        render.check_gl()
    except MjRedundError:
        return False
    return True


def two_signals(argv: list[str], delay: float, gap: float, first: int, cwd: Path) -> tuple[int | None, str]:
    proc = start(argv, cwd=cwd)
    try:
        wait_for_the_tool(proc)
        time.sleep(delay)
        assert proc.poll() is None, "ended before the signals"
        os.killpg(proc.pid, first)
        time.sleep(gap)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = finish(proc)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    return proc.returncode, err


def test_two_signals_back_to_back_at_random_moments_are_one_line_and_130(suite_file, tmp_path):
    """Each try: a real tool, two signals to its process group at a seeded random moment from its first
    statement on (imports, suite generation, worker start-up, cases, the slow case), back to back or a
    few milliseconds apart, the first a SIGTERM now and then. Two tries run at a time."""
    rng = random.Random(20261216)
    gl = have_gl()
    tries = []
    for i in range(54):
        folder = tmp_path / f"try{i}"
        folder.mkdir()
        kind = ("run", long_run(folder / "v")) if i % 4 == 3 and gl else \
            ("sweep", slow_sweep(suite_file, folder / "x.sqlite", "1" if i % 2 else "0"))
        gap = 0.0 if i % 3 else rng.uniform(0, 0.2)
        first = signal.SIGTERM if i % 5 == 4 else signal.SIGINT
        tries.append((kind, rng.uniform(0, 2.5), gap, first, folder))
    with concurrent.futures.ThreadPoolExecutor(2) as pool:
        results = list(pool.map(lambda t: two_signals(t[0][1], t[1], t[2], t[3], t[4]), tries))
    bad = [(t[0][0], f"{t[1]:.2f} s", code, err) for t, (code, err) in zip(tries, results, strict=True)
           if not (code == 130 and err.count("\n") == 1 and err.startswith(f"{t[0][0]}.py: interrupted")
                   and "Traceback" not in err)]
    assert not bad, bad
    for _, _, _, _, folder in tries:  # nothing half-written: no video of an interrupted run
        assert not list(folder.glob("v/*.mp4"))


def test_a_second_signal_does_not_cut_the_clean_up_short(capsys):
    """In-process (a test calling main): the first signal interrupts, the next ones during the clean-up the
    first started are counted, and the handlers are given back."""
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    cleaned = []

    def body() -> int:
        try:
            signal.raise_signal(signal.SIGINT)
            time.sleep(60)
        finally:
            signal.raise_signal(signal.SIGTERM)
            signal.raise_signal(signal.SIGINT)
            cleaned.append(True)
        return 0

    assert cli_support.run_main("tool.py", body) == 130
    assert capsys.readouterr().err == "tool.py: interrupted\n" and cleaned == [True]
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


def test_a_signal_that_a_library_turns_into_a_bad_input_error_is_still_an_interruption(capsys):
    """A signal's KeyboardInterrupt caught by library code (ctypes inside EGL's start-up) and reported as an
    input error, e.g. the renderer's GL check: the tool says it was interrupted and exits 130, not 2."""
    from mjredund.errors import MjRedundError

    def body() -> int:
        try:
            signal.raise_signal(signal.SIGINT)
            time.sleep(60)
        except KeyboardInterrupt:
            pass  # swallowed, as a ctypes callback does
        raise MjRedundError("off-screen rendering failed with MUJOCO_GL=egl (argument 1: KeyboardInterrupt:)")

    assert cli_support.run_main("tool.py", body) == 130
    assert capsys.readouterr().err == "tool.py: interrupted\n"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_sweep_says_one_line_that_it_resumes(suite_file, tmp_path, sig):
    db = tmp_path / "x.sqlite"
    proc = start(slow_sweep(suite_file, db, "1"))
    wait_for_rows(proc, db, 2)
    os.killpg(proc.pid, sig)
    _, err = finish(proc)
    assert proc.returncode == 130 and err == f"sweep.py: interrupted; {NOTE}\n"
    assert rows(db) == 2


# --- row 18: a signal in the last moments of a run -------------------------------------------------

EXIT_HOOK = """
import atexit, sys, time

def _last_moments():
    print("exiting", flush=True)
    time.sleep(60)

atexit.register(_last_moments)
"""


@pytest.mark.parametrize("tool", ["sweep", "run"])
def test_a_signal_while_the_tool_exits_is_still_one_line(suite_file, tmp_path, tool):
    """An exit hook that announces itself and waits holds the tool in its last moments, its work done."""
    (tmp_path / "lastmoments.py").write_text(EXIT_HOOK)
    if tool == "sweep":
        argv = [script("sweep"), "--tasks", str(suite_file), "--db", str(tmp_path / "x.sqlite"), "--methods",
                "gpm-rpf", "--workers", "0", "--plugin", "lastmoments", "--quiet"]
    else:  # no plugins: the hook comes in as the interpreter's own customisation
        (tmp_path / "sitecustomize.py").write_text("import lastmoments\n")
        argv = [script("run"), "--method", "gpm-rpf", "--no-sim", "--quiet", "--json", str(tmp_path / "r.json")]
    env = {**ENV, "PYTHONPATH": os.pathsep.join([str(tmp_path), ENV["PYTHONPATH"]])}
    proc = start(argv, env=env, cwd=tmp_path)
    try:
        assert "exiting\n" in iter(proc.stdout.readline, "")
        os.killpg(proc.pid, signal.SIGINT)
        _, err = finish(proc)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130
    assert_one_line(err, f"{tool}.py: interrupted")
    if tool == "sweep":
        assert rows(tmp_path / "x.sqlite") == 4  # the work was done: every row stays
    else:
        assert (tmp_path / "r.json").is_file()


# --- row 12: workers print nothing, whatever happens to the driver ---------------------------------

def children(pid: int) -> list[str]:
    """The command lines of a process's children (Linux)."""
    out = []
    with contextlib.suppress(OSError):
        for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split():
            with contextlib.suppress(OSError):
                out.append(Path(f"/proc/{child}/cmdline").read_text().replace("\0", " "))
    return out


def test_ctrl_c_while_a_worker_starts_is_one_line(suite_file, tmp_path):
    proc = start([script("sweep"), "--tasks", str(suite_file), "--db", str(tmp_path / "x.sqlite"), "--methods",
                  "gpm-rpf", "--workers", "1", "--quiet"])
    deadline = time.monotonic() + HANG
    while not any("spawn_main" in c for c in children(proc.pid)):  # a worker: it imports for a second
        assert proc.poll() is None and time.monotonic() < deadline, "no worker started"
        time.sleep(0.002)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = finish(proc)
    assert proc.returncode == 130
    assert_one_line(err, "sweep.py: interrupted")


def test_a_worker_whose_driver_is_killed_ends_without_a_word(suite_file, tmp_path):
    db = tmp_path / "x.sqlite"
    proc = start([script("sweep"), "--tasks", str(suite_file), "--db", str(db), "--methods", "ga", "--seeds",
                  "0-99", "--workers", "1", "--quiet"])
    wait_for_rows(proc, db)
    os.kill(proc.pid, signal.SIGKILL)  # the worker keeps a case in hand and the next in its pipe
    _, err = finish(proc)  # the end of stderr: every process that shares it has ended
    assert proc.returncode == -signal.SIGKILL and err == ""


# --- row 2: a parameter product is counted before it is made ----------------------------------------

def test_a_parameter_product_is_refused_before_it_is_made(suite_file, tmp_path, capsys):
    values = ",".join(str(v) for v in range(10, 1010))
    argv = ["--tasks", str(suite_file), "--db", str(tmp_path / "x.sqlite"), "--methods", "ga", "--quiet",
            "--param", f"ga.population={values}", "--param", f"ga.max_generations={values}",
            "--param", f"ga.stall_generations={values}"]
    sweep_cli.parse_grid(["ga.population=10"], ["ga"])  # what it imports is not the product's memory
    tracemalloc.start()
    try:
        assert sweep_cli.main(argv) == 2
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    err = capsys.readouterr().err
    assert err == (f"sweep.py: error: --param: the values of ga make 1000000000 combinations (1000 × 1000 × 1000), "
                   f"above the {sweep.MAX_GRID} one sweep may run; split it\n")
    assert peak < 20 * 2**20  # the product as lists of dicts would take gigabytes
    assert list(tmp_path.iterdir()) == []


def test_too_many_values_of_one_parameter_are_refused(suite_file, tmp_path, capsys):
    values = ",".join(["10"] * (sweep.MAX_GRID + 1))
    argv = ["--tasks", str(suite_file), "--db", str(tmp_path / "x.sqlite"), "--methods", "ga", "--quiet",
            "--param", f"ga.population={values}"]
    assert sweep_cli.main(argv) == 2
    assert f"make {sweep.MAX_GRID + 1} combinations" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# --- row 7: the worker count is bounded ------------------------------------------------------------

def test_more_workers_than_the_bound_are_refused(suite_file, tmp_path, capsys):
    assert sweep.max_workers() >= 2
    too_many = sweep.max_workers() + 1
    argv = ["--tasks", str(suite_file), "--db", str(tmp_path / "x.sqlite"), "--workers", str(too_many), "--quiet"]
    assert sweep_cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err == f"sweep.py: error: --workers must be in [0, {too_many - 1}] (one per core), it is {too_many}\n"
    assert list(tmp_path.iterdir()) == []


# --- row 4: whatever answers at --scheduler, the refusal is one line within the deadline -------------

class _QuietHandler(http.server.BaseHTTPRequestHandler):
    def log_message(self, *args):
        pass


@contextlib.contextmanager
def hostile_servers():
    """On 127.0.0.1: a web server, a port that sends random bytes, a port that accepts and never says a
    word, and a port where nothing listens. Stopped on leaving."""
    web = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _QuietHandler)
    noise, silent = socket.create_server(("127.0.0.1", 0)), socket.create_server(("127.0.0.1", 0))
    noise.settimeout(0.2)
    stop = threading.Event()

    def babble():
        rng = random.Random(7)
        while not stop.is_set():
            try:
                conn, _ = noise.accept()
            except TimeoutError:
                continue
            with conn, contextlib.suppress(OSError):
                conn.settimeout(5)
                for _ in range(64):
                    conn.sendall(rng.randbytes(4096))
                conn.recv(1)  # until the client gives up

    threads = [threading.Thread(target=web.serve_forever, daemon=True), threading.Thread(target=babble, daemon=True)]
    for t in threads:
        t.start()
    with socket.create_server(("127.0.0.1", 0)) as probe:
        closed = probe.getsockname()[1]
    try:
        yield {"web": web.server_address[1], "noise": noise.getsockname()[1], "silent": silent.getsockname()[1],
               "closed": closed}
    finally:
        stop.set()
        web.shutdown()
        web.server_close()
        for t in threads:
            t.join(10)
        noise.close()
        silent.close()


def test_whatever_answers_at_the_scheduler_address_is_refused_in_one_line(suite_file, tmp_path):
    waited = f"no Dask scheduler answered at tcp://127.0.0.1:{{}} within {sweep.SCHEDULER_TIMEOUT:g} s"
    stranger = "what answers at tcp://127.0.0.1:{} is not a Dask scheduler"
    expect = {"web": {waited, stranger}, "silent": {waited}, "noise": {stranger},
              "closed": {"nothing listens at tcp://127.0.0.1:{}"}}
    with hostile_servers() as ports:
        procs = {}
        for name, port in ports.items():  # all at once: two of them wait out the deadline
            db = tmp_path / name / "x.sqlite"
            procs[name] = (db, start([script("sweep"), "--tasks", str(suite_file), "--db", str(db), "--methods",
                                      "gpm-rpf", "--quiet", "--scheduler", f"tcp://127.0.0.1:{port}"]))
        for name, (db, proc) in procs.items():
            _, err = finish(proc)
            assert proc.returncode == 2, (name, err)
            assert err in {f"sweep.py: error: --scheduler: {e.format(ports[name])}\n" for e in expect[name]}, name
            assert not db.parent.exists()


@pytest.mark.parametrize("address", ["garbage", "http://127.0.0.1:8786", "inproc://x", "tcp://[::1",
                                     "tcp://127.0.0.1:0", "tcp://127.0.0.1:99999", "tcp://:8786"])
def test_a_scheduler_address_of_the_wrong_form_is_refused_at_once(suite_file, tmp_path, capsys, address):
    argv = ["--tasks", str(suite_file), "--db", str(tmp_path / "x.sqlite"), "--quiet", "--scheduler", address]
    assert sweep_cli.main(argv) == 2
    assert capsys.readouterr().err == (f"sweep.py: error: --scheduler takes a Dask scheduler's address, "
                                       f"[tcp://]HOST:PORT, not '{address}'\n")
    assert list(tmp_path.iterdir()) == []


def test_a_dask_worker_is_not_taken_for_its_scheduler(suite_file, tmp_path, capsys):
    import distributed

    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp://",
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        worker = next(iter(cluster.scheduler_info["workers"]))
        argv = ["--tasks", str(suite_file), "--db", str(tmp_path / "x.sqlite"), "--quiet", "--scheduler", worker]
        assert sweep_cli.main(argv) == 2
    assert capsys.readouterr().err == f"sweep.py: error: --scheduler: what answers at {worker} is a Dask Worker, " \
                                      "not a scheduler\n"
    assert list(tmp_path.iterdir()) == []


# --- rows 8 and 10: a foreign database is never changed, a read leaves nothing behind -----------------

def foreign(path: Path, wal: bool) -> bytes:
    """Another program's SQLite file with tables named like ours and our schema version."""
    con = sqlite3.connect(path)
    if wal:
        con.execute("PRAGMA journal_mode=WAL")
    con.execute("CREATE TABLE tasks (a)")
    con.execute("CREATE TABLE runs (b)")
    con.execute("INSERT INTO runs VALUES (42)")
    con.execute(f"PRAGMA user_version = {resultsdb.SCHEMA_VERSION}")
    con.commit()
    con.close()
    assert sidecars(path) == []
    return path.read_bytes()


@pytest.mark.parametrize("wal", [False, True])
def test_a_foreign_database_is_refused_unchanged(suite_file, tmp_path, capsys, wal):
    db = tmp_path / "theirs.sqlite"
    before = foreign(db, wal)
    assert sweep_cli.main(["--tasks", str(suite_file), "--db", str(db), "--methods", "gpm-rpf", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"sweep.py: error: {db}: not a results database (its table tasks has no column ")
    assert err.count("\n") == 1
    assert db.read_bytes() == before  # not switched to WAL (header byte 18), not a row added
    assert sorted(p.name for p in tmp_path.iterdir()) == ["theirs.sqlite"]


@pytest.fixture(scope="module")
def swept(suite_file, tmp_path_factory) -> Path:
    db = tmp_path_factory.mktemp("swept") / "runs.sqlite"
    assert sweep_cli.main(["--tasks", str(suite_file), "--db", str(db), "--methods", "gpm-rpf", "--workers", "0",
                           "--quiet"]) == 0
    return db


def sidecars(db: Path) -> list[str]:
    return sorted(p.name for p in db.parent.iterdir() if p.name != db.name and p.name.startswith(db.name))


def test_a_report_leaves_no_sqlite_files_beside_the_database(swept, tmp_path, capsys):
    db = tmp_path / "runs.sqlite"
    db.write_bytes(swept.read_bytes())
    empty = tmp_path / "empty.sqlite"
    resultsdb.create(empty).close()  # this project's, in WAL mode, without runs
    theirs = tmp_path / "theirs.sqlite"
    foreign(theirs, wal=True)
    assert report_cli.main([str(db), "--out", str(tmp_path / "report"), "--quiet"]) == 0
    assert report_cli.main([str(empty), "--out", str(tmp_path / "r2"), "--quiet"]) == 2
    assert report_cli.main([str(theirs), "--out", str(tmp_path / "r3"), "--quiet"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert "no runs" in err[0] and "not a results database" in err[1]
    for path in (db, empty, theirs):
        assert sidecars(path) == [], path


def test_a_report_leaves_the_sqlite_files_of_a_sweep_that_is_writing(swept, tmp_path):
    db = tmp_path / "runs.sqlite"
    db.write_bytes(swept.read_bytes())
    writer = resultsdb.create(db)  # as a running sweep holds it
    try:
        with writer:
            writer.execute("UPDATE runs SET host = 'elsewhere'")
        assert report_cli.main([str(db), "--out", str(tmp_path / "report"), "--quiet"]) == 0
        assert sidecars(db) == ["runs.sqlite-shm", "runs.sqlite-wal"]  # still the writer's
        with writer:
            writer.execute("UPDATE runs SET host = 'here'")
    finally:
        writer.close()
    assert sidecars(db) == []
    assert {h for (h,) in sqlite3.connect(db).execute("SELECT host FROM runs")} == {"here"}


# --- row 16 and the log: progress lines ------------------------------------------------------------

def test_a_suite_that_takes_long_to_generate_says_so_early(monkeypatch, tmp_path):
    """Each candidate of a feasible-only suite costs its optimum, about a second: the lines come from the
    start, before any task is kept."""
    monkeypatch.setattr(suites, "_PROGRESS_FIRST", 0.0)
    path = tmp_path / "feasible.toml"
    path.write_text(TINY_SUITE.replace("count = 2", "count = 2\nfeasible_only = true"))
    lines = []
    tasks, _ = suites.load_tasks(path, progress=lines.append)
    assert len(tasks) == 2
    assert lines[0] == "suite tiny: 0 of 2 tasks from 0 draws, 0 s"


def test_a_sweep_logging_to_a_file_prints_plain_lines_with_timeouts_apart(suite_file, tmp_path, monkeypatch,
                                                                           capsys, hooks):
    monkeypatch.setattr(sweep, "PROGRESS_EVERY", 0.0)  # a line for every case
    # Cases that raise at once beside the slow ones: a real method's first case in a fresh worker may load or
    # compile its kernels for longer than the 1 s timeout on a busy machine.
    argv = ["--tasks", str(suite_file), "--db", str(tmp_path / "x.sqlite"), "--methods", "test-raise,test-slow",
            "--modes", "ccp", "--workers", "1", "--case-timeout", "1", "--plugin", "sweep_hooks"]
    assert sweep_cli.main(argv) == 0
    err = capsys.readouterr().err
    assert "\r" not in err  # no bar redrawn in a log
    progress = [line for line in err.splitlines() if line.startswith("sweep: ")]
    assert len(progress) == 4
    assert re.fullmatch(r"sweep: 4/4 cases \(ok 0, failed 0, error 2, timeout 2\), \d+ s", progress[-1])


def test_the_sweep_bounds_are_in_docs_limits():
    text = (ROOT / "docs" / "limits.md").read_text()
    for value in (sweep.MAX_GRID, sweep.MAX_CASES, sweep.MAX_SEEDS):
        assert f"{value:,}" in text, value
    assert f"answer within {sweep.SCHEDULER_TIMEOUT:g} s" in text
    assert f"plain line every {sweep.PROGRESS_EVERY:g} s" in text


FAILING_FINALISER = """
import sys, time
sys.path.insert(0, {scripts!r})
from _signals import interrupt_at_once
interrupt_at_once("tool.py", "__main__")
from mjredund.cli_support import run_main

class HalfMade:  # what an interrupted renderer leaves: a finaliser that fails
    def __del__(self):
        raise RuntimeError("eglDestroyContext failed")

def body():
    held = [HalfMade()]
    print("ready", flush=True)
    try:
        time.sleep(60)
    finally:
        held.clear()
    return 0

sys.exit(run_main("tool.py", body))
"""


def test_a_finaliser_that_fails_after_the_interruption_adds_no_line(tmp_path):
    path = tmp_path / "tool.py"
    path.write_text(FAILING_FINALISER.format(scripts=str(ROOT / "scripts")))
    proc = start([str(path)])
    try:
        assert proc.stdout.readline() == "ready\n"
        os.killpg(proc.pid, signal.SIGINT)
        _, err = finish(proc)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert (proc.returncode, err) == (130, "tool.py: interrupted\n")
