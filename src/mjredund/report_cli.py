"""Write the benchmark report of a results database: DIR/index.html (a static page, figures as PNG
files beside it) and DIR/report.md with the same tables.

Exit status: 0 when the report was written, 2 for bad input (a missing file, not a results database,
another schema version, no runs, an output folder that cannot be written), with nothing created.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from mjredund.cli_support import OneLineParser, check_output_dir, progress, run_main


def build_parser(prog: str = "report.py") -> argparse.ArgumentParser:
    p = OneLineParser(prog=prog, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("db", metavar="DB", help="results database (SQLite) written by a sweep")
    p.add_argument("--out", default="report", metavar="DIR", help="output folder (default: %(default)s/)")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv: list[str] | None = None, prog: str = "report.py") -> int:
    return run_main(prog, lambda: _run(build_parser(prog).parse_args(argv)))


def _run(args: argparse.Namespace) -> int:
    from mjredund import report, resultsdb

    def say(text: str) -> None:
        progress(args.quiet, f"report: {text}")

    out = check_output_dir(args.out, "--out")  # before reading anything; creates nothing
    t0 = time.perf_counter()
    with resultsdb.reading(args.db) as con:  # leaves no -wal or -shm file behind, also when refused
        data = report.collect(con, source=Path(args.db).name)
    say(f"aggregated {data.counts['runs']} runs in {time.perf_counter() - t0:.1f} s")
    page = report.write_report(data, out, say)  # the folder only now: the database is known good
    say(f"done in {time.perf_counter() - t0:.1f} s")
    print(f"wrote {page} and {out / 'report.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
