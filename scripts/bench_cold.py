"""Cold and warm start: the README's test command and `run.py --method ga --render`, as a new user meets them.

The first run on a fresh checkout compiles the numba kernels; later runs load them from numba's cache.
"Cold" runs each command with an empty numba cache (what a fresh clone has), "warm" runs it again
with the cache the cold run left. Prints the wall times, the goals and whether each is met; asserts
nothing. Run it on idle cores: a busy machine measures the other load too.

    python scripts/bench_cold.py [--skip-tests] [--readme]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
GOALS = {"pytest": (120.0, 30.0), "run.py --method ga --render": (None, None)}  # [s] cold, warm


def timed(argv: list[str], cache: Path, out: Path) -> float:
    """Wall time [s] of ``argv`` run from the repository root with the numba cache at ``cache``."""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    start = time.perf_counter()
    done = subprocess.run(argv, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-1:] or ["(no output)"]
        raise SystemExit(f"bench_cold.py: {' '.join(argv[1:3])} failed (exit {done.returncode}): {tail[0]}")
    return wall


def measure(skip_tests: bool) -> list[tuple[str, float, float]]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="mjredund-cold-") as tmp:
        cache, out = Path(tmp) / "numba", Path(tmp) / "videos"
        commands = {"run.py --method ga --render": [sys.executable, "scripts/run.py", "--method", "ga", "--render",
                                                    "--out", str(out), "--quiet"]}
        if not skip_tests:
            commands = {"pytest": [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"], **commands}
        for name, argv in commands.items():
            cold = timed(argv, cache, out)
            warm = timed(argv, cache, out)
            rows.append((name, cold, warm))
            cache = Path(tmp) / f"numba-{len(rows)}"  # the next command starts cold again
    return rows


def table(rows: list[tuple[str, float, float]]) -> str:
    lines = ["| command | cold s | goal s | warm s | goal s | meets |", "|---|---:|---|---:|---|---|"]
    for name, cold, warm in rows:
        gc, gw = GOALS[name]
        ok = (gc is None or cold <= gc) and (gw is None or warm <= gw)
        lines.append(f"| `{name}` | {cold:.0f} | {gc or '–'} | {warm:.0f} | {gw or '–'} | "
                     f"{'yes' if ok else 'NO'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--skip-tests", action="store_true", help="time run.py only")
    p.add_argument("--readme", action="store_true", help="rewrite the README's cold-start block")
    args = p.parse_args(argv)
    text = table(measure(args.skip_tests))
    text += (f"\n\n({os.cpu_count()} cores; cold: an empty numba cache, as on a fresh clone; warm: the same "
             "command again. `python scripts/bench_cold.py --readme` rewrites this.)")
    print(text)
    if args.readme:
        readme = README.read_text()
        block = re.compile(r"(<!-- cold-start:start -->\n)(?:.*?\n)?(<!-- cold-start:end -->)", re.S)
        if not block.search(readme):
            raise SystemExit("bench_cold.py: README.md has no <!-- cold-start:start --> block")
        README.write_text(block.sub(lambda m: m.group(1) + text + "\n" + m.group(2), readme))
        print(f"wrote {README}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
