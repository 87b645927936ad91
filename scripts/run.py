#!/usr/bin/env python
"""Solve, simulate, verify and render the contour task: see `python scripts/run.py --help`."""

import sys

from mjredund.commands import run_tool

if __name__ == "__main__":
    sys.exit(run_tool("run"))
