"""The process set-up: importing mjredund changes no environment variable and loads neither MuJoCo nor
numba for the report; a tool, the library's setup_process and every sweep worker choose MuJoCo's GL backend
and numba's cache folder before those load; a worker's cache and MuJoCo's warnings live as long as their
owner."""

from __future__ import annotations

import ctypes.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import SEED_XML

from mjredund import cli_support, process, suites, sweep
from mjredund.errors import MjRedundError
from mjredund.model import load_arm_from_string

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
VARIABLES = ("MUJOCO_GL", "NUMBA_CACHE_DIR")
# A process started without either variable, as a user's shell starts one.
BARE = {**{k: v for k, v in os.environ.items() if k not in VARIABLES},
        "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(TESTS)])}
HANG = 300.0  # [s] only a hang detector: a cold numba cache compiles for a while


def python(code: str, env: dict[str, str] = BARE) -> dict:
    """Run ``code`` in a fresh interpreter; it prints one JSON object last, which is returned."""
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=HANG,
                          cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def expected() -> dict[str, str]:
    """What the set-up chooses in a process without either variable."""
    out = {"NUMBA_CACHE_DIR": str(process.numba_cache_folder())}
    if ctypes.util.find_library("EGL"):
        out["MUJOCO_GL"] = "egl"
    return out


@pytest.mark.parametrize("module", ["mjredund", "mjredund.report", "mjredund.report_figures",
                                    "mjredund.report_cli", "mjredund.commands"])
def test_importing_changes_no_environment_variable(module):
    seen = python(f"import json, os, sys\nbefore = dict(os.environ)\nimport {module}\n"
                  "print(json.dumps({'changed': sorted(k for k in set(before) | set(os.environ) "
                  "if before.get(k) != os.environ.get(k)), 'loaded': sorted(m for m in ('mujoco', 'numba', "
                  "'mediapy', 'mjredund.render') if m in sys.modules)}))")
    assert seen == {"changed": [], "loaded": []}


def test_setup_process_sets_both_and_leaves_a_set_variable_alone():
    seen = python("import json, os, mjredund\nset_ = mjredund.setup_process()\n"
                  "print(json.dumps({'set': set_, 'env': {k: os.environ.get(k) for k in "
                  f"{VARIABLES!r}}}, 'again': mjredund.setup_process()}}))")
    assert seen["set"] == expected() and seen["again"] == {}
    assert {k: v for k, v in seen["env"].items() if v is not None} == expected()
    mine = python("import json, os, mjredund\nprint(json.dumps(mjredund.setup_process()))",
                  {**BARE, "MUJOCO_GL": "osmesa", "NUMBA_CACHE_DIR": "/tmp/elsewhere"})
    assert mine == {}


PROBE = """
import json, sys
from mjredund import commands

class Probe:  # a tool whose import and main look at what the set-up did before the tool loaded
    @staticmethod
    def main(argv, prog):
        import os
        early = sorted(m for m in ("mujoco", "numba") if m in sys.modules)
        import mujoco, numba
        print(json.dumps({"early": early, "MUJOCO_GL": os.environ.get("MUJOCO_GL"),
                          "NUMBA_CACHE_DIR": os.environ.get("NUMBA_CACHE_DIR"), "numba_cache": numba.config.CACHE_DIR,
                          "gl": mujoco.GLContext.__module__.rsplit(".", 1)[-1]}))
        return 0

sys.modules["probe_tool"] = Probe
commands.TOOLS["probe"] = "probe_tool"
sys.exit(commands.run_tool("probe", []))
"""


def test_a_tool_is_set_up_before_mujoco_and_numba_load():
    seen = python(PROBE)
    want = expected()
    # run_tool itself imports MuJoCo once the process is set up (a backend MuJoCo refuses is one line
    # there); that it came after the set-up is the backend it chose, checked below.
    assert seen["early"] in ([], ["mujoco"])
    assert seen["NUMBA_CACHE_DIR"] == seen["numba_cache"] == want["NUMBA_CACHE_DIR"]
    if "MUJOCO_GL" in want:
        assert seen["MUJOCO_GL"] == seen["gl"] == "egl"


def test_a_script_sets_both_for_its_tool():
    # The script's tool (verify) loads MuJoCo and numba; --help shows that it got that far.
    proc = subprocess.run([sys.executable, "-X", "importtime", "scripts/verify.py", "--help"], env=BARE, cwd=ROOT,
                          capture_output=True, text=True, timeout=HANG)
    assert proc.returncode == 0, proc.stderr[-2000:]
    order = [line.rsplit("|", 1)[-1].strip() for line in proc.stderr.splitlines() if line.startswith("import time:")]
    assert order.index("mjredund.process") < min(order.index(m) for m in ("mujoco", "numba") if m in order)


WORKER = """
import json, os, sys
from pathlib import Path
from mjredund import suites, sweep
from process_hooks import MARK

assert not {"MUJOCO_GL", "NUMBA_CACHE_DIR"} & set(os.environ)  # the driver is not set up, only its workers
task = suites.Task("probe", Path("models/planar4r.xml").read_text(), 4)
job = ("k", sweep._job(sweep.Case(task.task_id, "test-environment", "ccp", None, "{}"), task, False, 0.05))

def seen(pool):
    try:
        ((_, row),) = pool.run([job])
    finally:
        pool.close()
    return json.loads(row["error"].split(MARK)[1])

out = {"local": seen(sweep.LocalPool(1, plugins=["process_hooks"]))}
if "dask" in sys.argv:
    import distributed
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster:
        out["dask"] = seen(sweep.DaskPool(cluster.scheduler_address, plugins=["process_hooks"]))
print(json.dumps(out))
"""


def test_sweep_workers_are_set_up_though_their_driver_is_not():
    proc = subprocess.run([sys.executable, "-c", WORKER, "dask"], env=BARE, cwd=ROOT, capture_output=True,
                          text=True, timeout=HANG)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    want = expected()
    assert set(out) == {"local", "dask"}
    for where in ("local", "dask"):
        seen = out[where]
        assert seen["NUMBA_CACHE_DIR"] == seen["numba_cache"] == want["NUMBA_CACHE_DIR"], where
        if "MUJOCO_GL" in want:
            assert seen["MUJOCO_GL"] == seen["gl"] == "egl", where


def _job(task):
    return sweep._job(sweep.Case(task.task_id, "gpm-rpf", "ccp", None, "{}"), task, False, 0.05)


def test_a_worker_cache_keeps_its_models_and_removes_its_folder_when_closed(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep, "_ARM_CACHE_SIZE", 1)
    first, second = suites.Task("a", SEED_XML, 4), suites.Task("b", SEED_XML.replace("<mujoco", "<mujoco ", 1), 4)
    with sweep.WorkerCache(tmp_path) as cache:
        arm = cache.arm(first.task_id, first.name, first.model)
        assert cache.arm(first.task_id, first.name, first.model) is arm
        (folder,) = tmp_path.iterdir()
        assert (folder / first.task_id / "a.xml").read_text() == first.model
        cache.arm(second.task_id, second.name, second.model)  # the cache holds one: the first goes
        assert cache.arm(first.task_id, first.name, first.model) is not arm
    assert list(tmp_path.iterdir()) == []


def test_execute_without_a_cache_leaves_no_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(sweep.tempfile, "tempdir", str(tmp_path))
    task = suites.Task("a", SEED_XML.replace('data="120"', 'data="4"'), 4)
    assert sweep.execute(_job(task))["status"] in ("ok", "failed")
    assert list(tmp_path.iterdir()) == []
    pool = sweep.InlinePool()
    assert [row["status"] in ("ok", "failed") for _, row in pool.run([("k", _job(task))] * 2)] == [True, True]
    assert len(list(tmp_path.iterdir())) == 1  # the pool's cache, kept between its jobs
    pool.close()
    assert list(tmp_path.iterdir()) == []


def test_each_outermost_warnings_block_has_a_list_of_its_own():
    # MuJoCo warns about the NaN when it compiles the model; loading it is a nested block.
    nan = SEED_XML.replace('<body name="link2" pos="0.12 0 0">', '<body name="link2" pos="0.12 nan 0">')
    with cli_support.mujoco_warnings() as first:
        with pytest.raises(MjRedundError):
            load_arm_from_string(nan, "nan")
        with cli_support.mujoco_warnings() as inner:
            assert inner is first
    with cli_support.mujoco_warnings() as second:
        load_arm_from_string(SEED_XML, "seed")
    assert any("NaN" in w for w in first) and second == []
