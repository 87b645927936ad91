"""Fuzzing the command line: mutated models and option values never give a traceback or an exit code
outside the contract, the JSON is strict, and a refusal leaves nothing behind.

MJREDUND_FUZZ_EXAMPLES=N runs N random examples instead of the suite's fixed, derandomised few hundred;
MJREDUND_FUZZ_SIM=1 also simulates the fuzzed models.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import tempfile
from pathlib import Path

from conftest import SEED_XML
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from mjredund.cli import main
from mjredund.params import specs
from mjredund.solvers import METHODS

_EXAMPLES = os.environ.get("MJREDUND_FUZZ_EXAMPLES")
SIMULATE = bool(os.environ.get("MJREDUND_FUZZ_SIM"))  # also simulate the fuzzed models (slower)
FUZZ = settings(max_examples=int(_EXAMPLES) if _EXAMPLES else 200, derandomize=not _EXAMPLES, deadline=None,
                database=None, suppress_health_check=[HealthCheck.too_slow])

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


@FUZZ
@given(case=CASES)
def test_the_command_line_keeps_its_contract(case):
    xml, argv = case
    with tempfile.TemporaryDirectory() as scratch:
        root = Path(scratch)
        (root / "model.xml").write_text(xml)
        work = root / "work"
        work.mkdir()
        old_cwd, old_umask = os.getcwd(), os.umask(0o022)
        out, err = io.StringIO(), io.StringIO()
        try:
            os.chdir(work)
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                code = main([*argv, "--model", str(root / "model.xml")])
        finally:
            os.chdir(old_cwd)
            os.umask(old_umask)
        err_text = err.getvalue()
        event(f"exit {code}")
        assert code in (0, 1, 2), (argv, err_text)
        assert "Traceback" not in err_text and "internal error" not in err_text, (argv, err_text)
        created = _files(work)
        if code == 2:
            assert err_text.count("\n") == 1 and err_text.startswith("run.py: error: "), (argv, err_text)
            assert created == set(), (argv, err_text, created)
            return
        assert "MUJOCO_LOG.TXT" not in created
        if "--json" in argv:
            path = work / argv[argv.index("--json") + 1]
            record = _strict(path.read_text())
            assert record["success"] is (code == 0)
            assert path.stat().st_mode & 0o777 == 0o644
