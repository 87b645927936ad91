"""The contract on hostile input files and names, one test per break: every size is refused before it is
allocated (in a subprocess whose address space is capped at 2 GiB, where an allocation past the cap is
"out of memory" instead of the bound's own line), every refusal is one line naming the problem, and a
path is graded, not blamed on the model."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import SEED_XML

ROOT = Path(__file__).resolve().parents[1]
CAP = 2 * 2**30  # [bytes] of address space for a capped tool
_CAPPED = f"""
import resource, sys
resource.setrlimit(resource.RLIMIT_AS, ({CAP}, {CAP}))
from mjredund.commands import run_tool
sys.exit(run_tool(sys.argv[1], sys.argv[2:]))
"""


def capped(tool: str, *argv: str, cwd: Path) -> subprocess.CompletedProcess:
    """``tool`` run in a subprocess that cannot allocate past CAP."""
    env = {**os.environ, "MUJOCO_GL": "egl"}
    env.pop("MJREDUND_TRACEBACK", None)
    return subprocess.run([sys.executable, "-c", _CAPPED, tool, *argv], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=300)


def assert_one_line(proc: subprocess.CompletedProcess, prog: str, message: str) -> None:
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(f"{prog}: error: "), proc.stderr
    assert message in proc.stderr, proc.stderr
    assert "out of memory" not in proc.stderr and "internal error" not in proc.stderr


# Row 3: a model's sizes are read from its text and its parsed spec, before MuJoCo compiles or allocates.
@pytest.mark.parametrize(("fragment", "message"), [
    ('<size nuserdata="2000000000"/>', "the model asks for 15259 MiB per simulation state"),
    ('<size memory="10G"/>', "the model asks for 10240 MiB per simulation state"),
    ('<size nstack="2000000000"/>', "the model asks for 15259 MiB per simulation state"),
    ('<size nkey="100000000"/>', '<size nkey="100000000"> is above 1000'),
    ('<size njmax="100000000"/>', '<size njmax="100000000"> is above 1000'),
    ('<size nuser_geom="100000000"/>', "MiB of arrays (<size nuser_geom>: 4578 MiB); at most 256 MiB"),
    ('<asset><hfield name="h" nrow="30000" ncol="30000" size="1 1 1 1"/></asset>',
     "(hfield 'h': 3433 MiB); at most 256 MiB"),
    ('<worldbody><replicate count="10000000" offset="0 0 1"><geom size="0.01" contype="0" conaffinity="0"/>'
     '</replicate></worldbody>', '<replicate count="10000000"> makes more than 10000 elements'),
])
def test_row3_model_sizes_are_refused_before_mujoco_allocates_them(tmp_path, fragment, message):
    model = tmp_path / "m.xml"
    model.write_text(SEED_XML.replace("</mujoco>", f"{fragment}\n</mujoco>"))
    work = tmp_path / "work"
    work.mkdir()
    proc = capped("run", "--method", "gpm-rpf", "--no-sim", "--quiet", "--model", str(model), cwd=work)
    assert_one_line(proc, "run.py", message)
    assert list(work.iterdir()) == []


# Rows 5 and 6: an array file's header and a CSV line are bounded before the data is read or split.
def test_row5_a_compressed_array_bomb_is_refused_from_its_header(tmp_path):
    np.savez_compressed(tmp_path / "bomb.npz", joint_references=np.zeros((50_000_000, 4)))
    assert (tmp_path / "bomb.npz").stat().st_size < 2 * 2**20  # 1.6 GB of zeros in ~1.5 MB
    proc = capped("verify", "--quiet", "bomb.npz", cwd=tmp_path)
    assert_one_line(proc, "verify.py", "bomb.npz: joint_references: 50000000 rows, the model's contour needs 121")


def test_row6_a_40_million_column_csv_line_is_refused_before_it_is_split(tmp_path):
    with (tmp_path / "wide.csv").open("w") as f:
        f.write("joint1,joint2,joint3,joint4\n" + "0.1," * 40_000_000 + "0.1\n")
    proc = capped("verify", "--quiet", "wide.csv", cwd=tmp_path)
    assert_one_line(proc, "verify.py", "wide.csv: line 2 is longer than 4096 characters")
