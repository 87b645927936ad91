#!/usr/bin/env python
"""Whether two results databases hold the same runs, bit for bit but for times and host.

    python scripts/same_rows.py A.sqlite B.sqlite

Compares every run's portable columns (mjredund.resultsdb.PORTABLE_COLUMNS: the case, its verdict, its
figures and its joint references) and the tasks and tuned tables, row by row, keyed by run_key; prints
how many rows each holds, how many agree and the first few that differ or are missing from one side. A
sweep, a study or a tuning run locally and on a Dask cluster must give the same rows. Exit status: 0
when the comparison ran, whatever it found (the last line says SAME or DIFFERENT); 2 for bad input.
"""

from __future__ import annotations

import argparse
import sys

import mjredund

mjredund.setup_process()

from mjredund import resultsdb  # noqa: E402
from mjredund.cli_support import OneLineParser, run_main  # noqa: E402

PROG = "same_rows.py"
SHOWN = 5  # differing keys printed per table


# Per table its key columns and the columns compared: runs by their portable columns, the others
# whole but for their time stamps.
KEYS = {"tasks": 1, "runs": 1, "tuned": 2}


def _table(con, table: str) -> dict[tuple, tuple]:
    """The rows of ``table`` keyed by its key columns (none when the database has no such table)."""
    if table == "runs":
        cols = list(resultsdb.PORTABLE_COLUMNS)
    else:
        cols = [r[1] for r in con.execute(f"PRAGMA table_info({table})") if not r[1].endswith("_at")]
    if not cols:
        return {}
    return {r[:KEYS[table]]: r for r in con.execute(f"SELECT {', '.join(cols)} FROM {table}")}


def compare(a: str, b: str) -> tuple[bool, list[str]]:
    """(Whether ``a`` and ``b`` hold the same rows, the lines that say so)."""
    lines, same = [], True
    with resultsdb.reading(a) as ca, resultsdb.reading(b) as cb:
        for table in KEYS:
            ra, rb = _table(ca, table), _table(cb, table)
            equal = sum(1 for k, v in ra.items() if rb.get(k) == v)
            differ = sorted(k for k in ra.keys() & rb.keys() if ra[k] != rb[k])
            only_a, only_b = sorted(ra.keys() - rb.keys()), sorted(rb.keys() - ra.keys())
            lines.append(f"{table}: {len(ra)} and {len(rb)} rows, {equal} the same, {len(differ)} differ, "
                         f"{len(only_a)} only in the first, {len(only_b)} only in the second")
            for what, keys in (("differs", differ), ("only in the first", only_a), ("only in the second", only_b)):
                lines += [f"  {' '.join(map(str, k))} {what}" for k in keys[:SHOWN]]
            same = same and not (differ or only_a or only_b)
    return same, lines + ["SAME" if same else "DIFFERENT"]


def main(argv: list[str] | None = None) -> int:
    def body() -> int:
        p = OneLineParser(prog=PROG, description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
        p.add_argument("first")
        p.add_argument("second")
        args = p.parse_args(argv)
        print("\n".join(compare(args.first, args.second)[1]))
        return 0

    return run_main(PROG, body)


if __name__ == "__main__":
    sys.exit(main())
