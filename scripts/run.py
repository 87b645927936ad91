#!/usr/bin/env python
"""Solve, simulate, verify and render the contour task: see `python scripts/run.py --help`."""

import sys

from _signals import interrupt_at_once

interrupt_at_once("run.py", __name__)  # a Ctrl-C while mjredund loads: one line too

from mjredund.commands import run_tool  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_tool("run"))
