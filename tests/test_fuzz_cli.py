"""Fuzzing every tool and loader: mutated models and option values (run.py), hostile models (the model
loader), hostile joint paths, array files, records and executed motions (verify.py), hostile suite files
(the suite loader), suites, options and databases (sweep.py, report.py) and random bytes for each never
give a traceback, an internal error or an exit code outside the contract; the JSON is strict, and a
refusal leaves nothing behind.

The targets on hostile inputs run in one subprocess whose address space is capped at 2 GiB
(``test_the_hostile_targets_keep_under_2_gib``): an allocation past the cap is a MemoryError, "out of
memory" or MuJoCo's "could not allocate", each a failing example.

MJREDUND_FUZZ_EXAMPLES=N runs N random examples per target instead of the suite's fixed, derandomised
few hundred in all; MJREDUND_FUZZ_SIM=1 also simulates the fuzzed models of run.py.
"""

from __future__ import annotations

import contextlib
import functools
import io
import json
import os
import re
import resource
import sqlite3
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import SEED_XML, TINY_SUITE
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from mjredund import report_cli, sweep_cli, verify_cli
from mjredund.cli import main
from mjredund.errors import MjRedundError, ModelError
from mjredund.params import specs
from mjredund.solvers import METHODS

_EXAMPLES = os.environ.get("MJREDUND_FUZZ_EXAMPLES")
SIMULATE = bool(os.environ.get("MJREDUND_FUZZ_SIM"))  # also simulate the fuzzed models (slower)
CAP = 2 * 2**30  # [bytes] of address space in the subprocess of the hostile targets
CAPPED = bool(os.environ.get("MJREDUND_FUZZ_CAPPED"))  # this process is that subprocess
if CAPPED:
    resource.setrlimit(resource.RLIMIT_AS, (CAP, CAP))
in_the_capped_run = pytest.mark.skipif(not CAPPED, reason="runs in test_the_hostile_targets_keep_under_2_gib")


def fuzz(examples: int):
    """Hypothesis settings: ``examples`` fixed (derandomised) examples, or MJREDUND_FUZZ_EXAMPLES random ones."""
    return settings(max_examples=int(_EXAMPLES) if _EXAMPLES else examples, derandomize=not _EXAMPLES,
                    deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])


FUZZ = fuzz(200)

# The stock model with a short contour (10 steps) so that one example solves in milliseconds.
BASE_XML = re.sub(r"<!--.*?-->", "", SEED_XML.replace('name="contour_steps" data="120"',
                                                       'name="contour_steps" data="10"'), flags=re.S)
# Every attribute whose value is a list of numbers: (start, end) of the value in BASE_XML.
NUMERIC = [(m.start(2), m.end(2), m.group(1)) for m in re.finditer(r'(\w+)="([-+0-9.eE ]+)"', BASE_XML)
           if m.group(1) != "name"]
VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["0", "-1", "1e300", "-1e300", "1e-300", "nan", "inf", "-inf", "1e7", "3600", "abc", ""]),
    st.integers(-10**6, 10**6).map(str),
)


@st.composite
def models(draw) -> str:
    """BASE_XML with one or two numbers changed or an attribute removed."""
    xml = BASE_XML
    picks = {draw(st.integers(0, len(NUMERIC) - 1)) for _ in range(draw(st.integers(1, 2)))}
    for i in sorted(picks, reverse=True):  # from the end, so that earlier offsets stay valid
        start, end, name = NUMERIC[i]
        numbers = xml[start:end].split()
        if draw(st.booleans()) and draw(st.booleans()):  # a quarter: the attribute missing
            attr_start = xml.rfind(f"{name}=", 0, start)
            xml = xml[:attr_start] + xml[end + 1:]
            continue
        j = draw(st.integers(0, len(numbers) - 1))
        scaled = float(numbers[j]) * draw(st.floats(-2.0, 2.0))  # a plausible neighbour of the stock value
        numbers[j] = draw(st.one_of(VALUES, st.just(f"{scaled:g}")))
        xml = xml[:start] + " ".join(numbers) + xml[end:]
    return xml


def _mostly(valid: list[str]):
    """Valid values three times in four, so that most examples get past the option checks."""
    return st.one_of(st.sampled_from(valid), st.sampled_from(valid), st.sampled_from(valid), VALUES)


OPTIONS = {
    "--step-time": _mostly(["0.05", "0.002", "10", "11", "0.001"]),
    "--seed": _mostly(["0", "7", str(2**63 - 1), str(2**63)]),
    "--clearance": _mostly(["ccp", "links"]),
    "--json": st.sampled_from(["r.json", "r.json", "r.json", "d/r.json", "d/e/r.json", "", "d/", ".", "r.json/",
                               "x" * 300 + ".json", "/sys/r.json", "/proc/r.json"]),
}
# Every field of the cheap methods' parameters, from the registry (a new field is fuzzed too).
PARAMS = {m: list(specs(METHODS[m].params)) for m in ("gpm-rpf", "gpm-mxdc", "ejm")}
PARAM_VALUES = st.one_of(VALUES, st.sampled_from(["1", "2", "5", "1e-3", "0.5", "none", "newton", "transpose",
                                                  "true"]))


@st.composite
def command_lines(draw) -> list[str]:
    method = draw(st.sampled_from(["gpm-rpf", "gpm-mxdc", "ejm", "gpm-rpf", "gpm-mxdc", "ejm", "nope"]))
    argv = ["--method", method, "--no-sim", "--quiet"]
    for option, values in OPTIONS.items():
        if draw(st.booleans()):
            argv += [option, draw(values)]
    for _ in range(draw(st.integers(0, 2))):
        name = draw(st.sampled_from([*PARAMS.get(method, []), "nope"]))
        argv += ["--param", f"{name}={draw(PARAM_VALUES)}"]
    return argv


@st.composite
def tame_command_lines(draw) -> list[str]:
    """Good options (the model is what is fuzzed)."""
    argv = ["--method", draw(st.sampled_from(["gpm-rpf", "gpm-mxdc", "ejm", "ga"])), "--quiet"]
    argv += [] if SIMULATE else ["--no-sim"]
    argv += ["--clearance", draw(st.sampled_from(["ccp", "links"]))]
    return argv + draw(st.sampled_from([[], ["--json", "r.json"], ["--json", "d/r.json"]]))


CASES = st.one_of(st.tuples(models(), tame_command_lines()), st.tuples(st.just(BASE_XML), command_lines()))


def _strict(text: str):
    def refuse(constant):
        raise AssertionError(f"non-strict JSON constant {constant}")

    return json.loads(text, parse_constant=refuse)


def _files(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def _call(tool_main, argv: list[str], work: Path) -> tuple[int, str, str]:
    """``tool_main(argv)`` run in the folder ``work`` under umask 022: its exit code, stdout and stderr."""
    old_cwd, old_umask = os.getcwd(), os.umask(0o022)
    out, err = io.StringIO(), io.StringIO()
    try:
        os.chdir(work)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            code = tool_main(argv)
    finally:
        os.chdir(old_cwd)
        os.umask(old_umask)
    return code, out.getvalue(), err.getvalue()


def _assert_contract(prog: str, argv, code: int, err: str, created: set[str], codes=(0, 1, 2)) -> None:
    event(f"{prog} exit {code}")
    assert code in codes, (argv, err)
    for sign in ("traceback", "internal error", "out of memory", "could not allocate"):
        assert sign not in err.lower(), (argv, err)
    if code == 2:
        assert err.count("\n") == 1 and err.startswith(f"{prog}: error: "), (argv, err)
        assert created == set(), (argv, err, created)
    assert "MUJOCO_LOG.TXT" not in created


@FUZZ
@given(case=CASES)
def test_the_command_line_keeps_its_contract(case):
    xml, argv = case
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        (root / "model.xml").write_text(xml)
        work = root / "work"
        work.mkdir()
        code, _, err_text = _call(main, [*argv, "--model", str(root / "model.xml")], work)
        _assert_contract("run.py", argv, code, err_text, _files(work))
        if code != 2 and "--json" in argv:
            path = work / argv[argv.index("--json") + 1]
            record = _strict(path.read_text())
            assert record["success"] is (code == 0)
            assert path.stat().st_mode & 0o777 == 0o644


# --- the hostile targets, in a subprocess capped at 2 GiB ----------------------------------------------


def test_the_hostile_targets_keep_under_2_gib():
    if CAPPED:
        pytest.skip("this is the capped run")
    env = {**os.environ, "MJREDUND_FUZZ_CAPPED": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("MJREDUND_TRACEBACK", None)
    proc = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:xdist", "-p", "no:cacheprovider", "-o", "addopts=",
                           "-q", "-k", "hostile and not keep_under", __file__], cwd=Path(__file__).parent,
                          env=env, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert re.search(r"\b[5-9] passed", proc.stdout), proc.stdout[-500:]  # every target ran, none skipped


SIZES = ("memory", "nstack", "nuserdata", "nkey", "njmax", "nconmax", "nuser_body", "nuser_jnt", "nuser_geom",
         "nuser_site", "nuser_cam", "nuser_tendon", "nuser_actuator", "nuser_sensor")
BIG = st.one_of(st.sampled_from(["0", "-1", "-7", "1", "100", "1000", "1001", "100000", "2000000000", "2147483647",
                                 "2147483648", "99999999999", "1e9", "16M", "10G", "1K", "abc", "", "nan"]),
                st.integers(-10, 2**33).map(str))
COUNT = st.one_of(st.integers(0, 40).map(str), st.sampled_from(["1e9", "-3", "abc", "2147483647", "100000", "1001"]))


@st.composite
def hostile_models(draw) -> str:
    """Random bytes, a cut model, or the stock model with a size, a replicate nest, a grid, a height
    field or a texture of random counts."""
    kind = draw(st.sampled_from(["size", "size", "replicate", "grid", "hfield", "texture", "bytes", "cut"]))
    if kind == "bytes":
        return draw(st.binary(max_size=2000)).decode("latin-1")
    if kind == "cut":
        return BASE_XML[: draw(st.integers(0, len(BASE_XML)))]
    if kind == "size":
        attrs = draw(st.dictionaries(st.sampled_from(SIZES), BIG, min_size=1, max_size=3))
        fragment = "<size " + " ".join(f'{a}="{v}"' for a, v in attrs.items()) + "/>"
    elif kind == "replicate":
        counts = draw(st.lists(COUNT, min_size=1, max_size=3))
        fragment = ("<worldbody>" + "".join(f'<replicate count="{c}" offset="0 0 0.01">' for c in counts)
                    + '<geom size="0.001" contype="0" conaffinity="0"/>' + "</replicate>" * len(counts)
                    + "</worldbody>")
    elif kind == "grid":
        counts = " ".join(draw(st.lists(COUNT, min_size=3, max_size=3)))
        fragment = (f'<worldbody><flexcomp name="f" type="grid" count="{counts}" spacing="0.1 0.1 0.1" '
                    f'dim="{draw(st.integers(1, 3))}"/></worldbody>')
    elif kind == "hfield":
        fragment = f'<asset><hfield name="h" nrow="{draw(BIG)}" ncol="{draw(BIG)}" size="1 1 1 1"/></asset>'
    else:
        fragment = (f'<asset><texture name="t" type="{draw(st.sampled_from(["2d", "cube", "skybox"]))}" '
                    f'builtin="checker" width="{draw(BIG)}" height="{draw(BIG)}"/></asset>')
    return BASE_XML.replace("</mujoco>", f"{fragment}\n</mujoco>")


@in_the_capped_run
@fuzz(120)
@given(xml=hostile_models())
def test_hostile_models_are_loaded_or_refused_in_one_line(xml):
    from mjredund.model import load_arm_from_string

    try:
        arm = load_arm_from_string(xml, "fuzzed")
    except ModelError as exc:
        text = str(exc)
        event("refused")
        assert "\n" not in text and "allocate" not in text.lower(), text
    else:
        event("loaded")
        assert arm.n == 4


@functools.cache
def _graded() -> tuple[dict, bytes]:
    """gpm-rpf's record on the short contour and its executed motion (the .npz's bytes)."""
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        (root / "model.xml").write_text(BASE_XML)
        argv = ["--method", "gpm-rpf", "--quiet", "--model", str(root / "model.xml"), "--json", "r.json",
                "--trajectory", "m.npz"]
        assert _call(main, argv, root)[0] == 0
        return json.loads((root / "r.json").read_text()), (root / "m.npz").read_bytes()


def _npy(shape, descr: str, data: bytes | None = None) -> bytes:
    """An .npy file's bytes declaring ``shape`` and ``descr``, with ``data`` (default: zeros, or 64 bytes if
    the declared array is large) after the header."""
    f = io.BytesIO()
    np.lib.format.write_array_header_1_0(f, {"descr": descr, "fortran_order": False, "shape": tuple(shape)})
    size = int(np.prod(shape, dtype=object)) * np.dtype(descr).itemsize if descr != "|O" else 64
    f.write(data if data is not None else bytes(size if size <= 2**16 else 64))
    return f.getvalue()


def _npz(members: dict[str, bytes], bare: bool = False) -> bytes:
    """An .npz of the .npy ``members``, their names with ".npy" as numpy writes them or (``bare``) without."""
    f = io.BytesIO()
    with zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(name if bare else f"{name}.npy", data)
    return f.getvalue()


SHAPES = st.sampled_from([(11, 4), (11, 4), (12, 4), (50_000_000, 4), (11, 40_000_000), (2**40,), (), (11, 4, 1),
                          (0, 4), (1_000_002, 4), (11, 3)])
DESCRS = st.sampled_from(["<f8", "<f8", "<i4", "|O", "<U10", "<U100000000", "|b1", "<c16"])
CELLS = st.sampled_from(["1e308", "nan", "-inf", "1000", "-1e6", "0x10", "", " ", "1" * 5000, "1,2", '"0.1"',
                         "<img src=x>", "\x00"])
MODES = st.one_of(st.sampled_from(["ccp", "links", "bogus", "", "CCP"]), st.integers(-5, 5), st.none(),
                  st.just([["ccp"]]))


@st.composite
def hostile_paths(draw) -> tuple[str, bytes, list[str]]:
    """(file name, bytes, extra options) of a joint path, a record or an executed motion for verify.py."""
    record, executed = _graded()
    q = np.array(record["joint_references"])
    kind = draw(st.sampled_from(["bytes", "csv", "csv", "npy", "npz", "json", "json", "executed", "executed"]))
    if kind == "bytes":
        suffix = draw(st.sampled_from([".csv", ".npy", ".npz", ".json"]))
        return f"p{suffix}", draw(st.binary(max_size=3000)), []
    if kind == "csv":
        lines = ["joint1,joint2,joint3,joint4"] + [",".join(repr(float(v)) for v in row) for row in q]
        for _ in range(draw(st.integers(0, 2))):
            i = draw(st.integers(0, len(lines) - 1))
            cells = lines[i].split(",")
            edit = draw(st.sampled_from(["cell", "cell", "extra", "drop", "long", "dup", "blank"]))
            if edit == "cell":
                cells[draw(st.integers(0, len(cells) - 1))] = draw(CELLS)
            elif edit == "extra":
                cells += ["0.1"] * draw(st.integers(1, 3000))
            elif edit == "long":
                cells[-1] += " " * draw(st.integers(4000, 5000))
            lines[i:i + 1] = {"drop": [], "dup": [lines[i]] * 2, "blank": [""]}.get(edit, [",".join(cells)])
        return "p.csv", ("\n".join(lines) + "\n").encode(), []
    if kind in ("npy", "npz"):
        shape, descr = draw(SHAPES), draw(DESCRS)
        data = _npy(q.shape, "<f8", q.astype("<f8").tobytes()) if shape == (11, 4) and descr == "<f8" else \
            _npy(shape, descr)
        return (f"p.{kind}", data if kind == "npy" else _npz({"joint_references": data}, draw(st.booleans())), [])
    if kind == "json":
        edited = dict(record)
        key = draw(st.sampled_from(["clearance_mode", "joint_references", "model_sha256", "nesting", "digits"]))
        if key == "clearance_mode":
            edited[key] = draw(MODES)
        elif key == "joint_references":
            edited[key] = draw(st.sampled_from([[], [[]], "x", q[:5].tolist(), (q * 1e6).tolist(), [q.tolist()]]))
        elif key == "model_sha256":
            edited[key] = draw(st.sampled_from(["", "0" * 64, 5, None]))
        text = json.dumps(edited)
        if key == "nesting":
            depth = draw(st.sampled_from([10, 64, 65, 100_000]))
            text = text[:-1] + ', "x": ' + "[" * depth + "]" * depth + "}"
        elif key == "digits":
            text = text[:-1] + ', "x": ' + "7" * draw(st.sampled_from([10, 4300, 4301, 5000])) + "}"
        return "p.json", text.encode(), draw(st.sampled_from([[], ["--clearance", "links"]]))
    with np.load(io.BytesIO(executed)) as f:
        members = {}
        for name in f.files:
            one = io.BytesIO()
            np.save(one, f[name])
            members[name] = one.getvalue()
    key = draw(st.sampled_from(sorted(members)))
    members[key] = _npy(draw(SHAPES), draw(DESCRS)) if draw(st.booleans()) else _npy((), draw(DESCRS))
    return "m.npz", _npz(members), ["--executed"]


@in_the_capped_run
@fuzz(80)
@given(case=hostile_paths(), json_out=st.booleans())
def test_hostile_paths_keep_verify_s_contract(case, json_out):
    name, data, extra = case
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        (root / "model.xml").write_text(BASE_XML)
        (root / name).write_bytes(data)
        before = _files(root)
        argv = [*extra, str(root / name), "--model", str(root / "model.xml"), "--quiet"]
        argv += ["--json", str(root / "out.json")] if json_out else []
        code, _, err = _call(verify_cli.main, argv, root)
        _assert_contract("verify.py", argv, code, err, _files(root) - before)
        if code != 2 and json_out:
            assert _strict((root / "out.json").read_text())["success"] is (code == 0)


TOML_VALUES = st.one_of(
    st.sampled_from(["1", "0", "-1", "4", "13", "3600", "3601", "100000", "10001", "1e308", "nan", "inf", "true",
                     '"ccp"', '"<img src=x onerror=alert(4)>"', '"a\\u0000b"', '"a\\nb"', '"a|b"',
                     '"' + "x" * 300 + '"', "[1, 2]", "{uniform = [0, 1]}", "{uniform = [1, 0]}", "{choice = []}",
                     "{choice = [4, 5]}", "{choice = [4, 13]}", "{other = 1}", "[" * 70 + "]" * 70, "9" * 5000,
                     "1_000_000", '"widest"', str(2**63), "[[1]]"]),
    st.integers(-10**20, 10**20).map(str), st.floats(allow_nan=False, allow_infinity=False).map(repr))
SUITE_KEYS_FUZZED = ["name", "seed", "count", "feasible_only", "models", "contour_steps", "contour_step_deg",
                     "joints", "link_length", "tool_length", "obstacle_radius", "obstacle_distance",
                     "obstacle_bearing_deg", "contour_start_deg", "tool_angle_deg", "ccp_position", "home_margin",
                     "home", "nope"]


@st.composite
def hostile_suites(draw) -> bytes:
    """Random bytes, or a suite file of a few keys with hostile values, maybe with a [[family]] table."""
    if draw(st.integers(0, 3)) == 0:
        return draw(st.binary(max_size=2000))
    pairs = draw(st.dictionaries(st.sampled_from(SUITE_KEYS_FUZZED), TOML_VALUES, max_size=4))
    lines = [f"{k} = {v}" for k, v in pairs.items()]
    if draw(st.booleans()):
        lines += ["[[family]]"] + [f"{k} = {v}" for k, v in draw(
            st.dictionaries(st.sampled_from(["name", "weight", *SUITE_KEYS_FUZZED[7:]]), TOML_VALUES, max_size=2)
        ).items()]
    return ("\n".join(lines) + "\n").encode()


@in_the_capped_run
@fuzz(150)
@given(data=hostile_suites())
def test_hostile_suite_files_are_read_or_refused_in_one_line(data):
    from mjredund.suites import read_suite

    with tempfile.TemporaryDirectory() as scratch:
        path = Path(scratch) / "s.toml"
        path.write_bytes(data)
        try:
            suite = read_suite(path)
        except MjRedundError as exc:
            event("refused")
            assert "\n" not in str(exc), str(exc)
        else:
            event("read")
            assert 1 <= suite.contour_steps <= 3600 and all(c.isprintable() for c in suite.name)


SEEDS = st.sampled_from(["0", "0-1", "5-3", "-1", "0-100000000000", "a", "", "1,2,1", "0-2"])
PARAMS_SWEPT = st.sampled_from(["ga.population=10", "ga.population=0", "gpm-rpf.eta=0.1,0.2", "nope.x=1", "ga=1",
                                "gpm-rpf.max_iterations=1e9", "ga.population=" + ",".join(map(str, range(2, 400)))])


@st.composite
def sweep_command_lines(draw) -> tuple[bytes, list[str]]:
    tasks = TINY_SUITE.encode() if draw(st.integers(0, 2)) else draw(hostile_suites())
    argv = ["--tasks", "s.toml", "--methods", draw(st.sampled_from(["gpm-rpf", "ga", "gpm-rpf,ga", "nope", ""])),
            "--seeds", draw(SEEDS), "--quiet", "--workers", draw(st.sampled_from(["0", "0", "0", "-1", "x"])),
            "--db", draw(st.sampled_from(["x.sqlite", "x.sqlite", "", "d/", "/proc/x.sqlite", "x" * 300]))]
    for _ in range(draw(st.integers(0, 1))):
        argv += ["--param", draw(PARAMS_SWEPT)]
    if draw(st.integers(0, 3)) == 0:
        argv += ["--modes", draw(st.sampled_from(["ccp", "links,ccp", "bogus", ""]))]
    return tasks, argv


@in_the_capped_run
@fuzz(30)
@given(case=sweep_command_lines())
def test_hostile_sweeps_keep_the_contract(case):
    tasks, argv = case
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        (root / "s.toml").write_bytes(tasks)
        code, _, err = _call(sweep_cli.main, argv, root)
        _assert_contract("sweep.py", argv, code, err, _files(root) - {"s.toml"})


@functools.cache
def _database() -> bytes:
    from report_db import make_db

    with tempfile.TemporaryDirectory() as scratch:
        make_db(Path(scratch) / "db.sqlite")
        return (Path(scratch) / "db.sqlite").read_bytes()


NAMES = st.sampled_from(["<img src=x onerror=alert(4)>", "a\nb | c", "", "x" * 300, "é\u2028", None, 5])


@st.composite
def report_cases(draw) -> tuple[str, list[tuple[str, tuple]], list[str]]:
    kind = draw(st.sampled_from(["names", "names", "bytes", "cut", "foreign", "empty"]))
    edits = []
    if kind == "names":
        column = draw(st.sampled_from([("tasks", "name"), ("tasks", "suite"), ("runs", "method"), ("runs", "params"),
                                       ("runs", "message")]))
        edits.append((f"UPDATE {column[0]} SET {column[1]} = ? WHERE rowid % 3 = 0", (draw(NAMES),)))
    out = draw(st.sampled_from(["rep", "rep", "rep", "", "/proc/x", "r" * 300, "db.sqlite", "d/e/"]))
    return kind, edits, ["db.sqlite", "--out", out, "--quiet"]


@in_the_capped_run
@fuzz(10)  # a report that is written draws its figures: ~1 s each
@given(case=report_cases(), noise=st.binary(min_size=1, max_size=3000))
def test_hostile_databases_keep_report_s_contract(case, noise):
    kind, edits, argv = case
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        db = root / "db.sqlite"
        whole = _database()
        db.write_bytes({"bytes": noise, "cut": whole[: len(whole) // 2], "empty": b""}.get(kind, whole))
        if kind in ("names", "foreign"):
            con = sqlite3.connect(db)
            with con:
                if kind == "foreign":
                    con.executescript("DROP TABLE runs; DROP TABLE tasks; CREATE TABLE tasks(a); CREATE TABLE runs(b);")
                for sql, args in edits:
                    with contextlib.suppress(sqlite3.IntegrityError):  # a NOT NULL column keeps its value
                        con.execute(sql, args)
            con.close()
        before = _files(root)
        code, _, err = _call(report_cli.main, argv, root)
        _assert_contract("report.py", argv, code, err, _files(root) - before, codes=(0, 2))
        if code == 0:
            assert "<img" not in (root / argv[2] / "report.md").read_text()
