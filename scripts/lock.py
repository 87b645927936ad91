"""Write the lock of exact versions (constraints.txt), or the lower bounds of the dependency ranges.

    python scripts/lock.py                 # a fresh virtual environment, the newest versions the ranges
                                           # of pyproject.toml allow, frozen into constraints.txt
    python scripts/lock.py --lower-bounds  # print NAME==LOWER for every runtime dependency (.ci/run --oldest)

`pip install -c constraints.txt -e ".[dev]"` then installs exactly what was tested. Regenerate the lock
after a range in pyproject.toml changes, and pass `.ci/run` (the lock), `.ci/run --newest` and
`.ci/run --oldest` before a range is widened.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOCK = ROOT / "constraints.txt"
_LOWER = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)\s*(?:\[[^\]]*\])?\s*(.*)$")


def runtime_requirements() -> list[str]:
    """The runtime dependencies of pyproject.toml, as written there."""
    return tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]


def lower_bounds(requirements: list[str]) -> list[str]:
    """``NAME==LOWER`` for each requirement; every runtime dependency must state its tested lower bound."""
    out = []
    for req in requirements:
        match = _LOWER.match(req)
        name, spec = match.group(1), match.group(2)
        lower = [s.strip()[2:].strip() for s in spec.split(",") if s.strip().startswith(">=")]
        if len(lower) != 1:
            raise SystemExit(f"lock.py: error: '{req}' in pyproject.toml has no single '>=' lower bound")
        out.append(f"{name}=={lower[0]}")
    return out


def freeze() -> str:
    """The exact versions that a fresh virtual environment gets from ``pip install -e .[dev]`` today."""
    with tempfile.TemporaryDirectory(prefix="mjredund-lock-") as tmp:
        venv = Path(tmp) / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        pip = [str(venv / "bin" / "python"), "-m", "pip"]
        subprocess.run([*pip, "install", "-q", "--upgrade", "pip"], check=True)
        subprocess.run([*pip, "install", "-q", "-e", f"{ROOT}[dev]"], check=True)
        frozen = subprocess.run([*pip, "freeze", "--exclude-editable"], check=True, capture_output=True,
                                text=True).stdout
        version = subprocess.run([str(venv / "bin" / "python"), "-c", "import sys; print(sys.version.split()[0])"],
                                 check=True, capture_output=True, text=True).stdout.strip()
    lines = sorted((line for line in frozen.splitlines() if line and not line.startswith("#")), key=str.lower)
    head = ("# The exact versions tested (pip install -c constraints.txt -e \".[dev]\"); written by\n"
            f"# python scripts/lock.py on Python {version}. Do not edit by hand.\n")
    return head + "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--lower-bounds", action="store_true",
                   help="print the lower bound of every runtime dependency as NAME==VERSION and exit")
    args = p.parse_args(argv)
    if args.lower_bounds:
        print("\n".join(lower_bounds(runtime_requirements())))
        return 0
    LOCK.write_text(freeze())
    print(f"wrote {LOCK}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
