#!/usr/bin/env python
"""Verify anyone's joint path, or re-verify a recorded executed motion: see `python scripts/verify.py --help`."""

import sys

from mjredund.commands import run_tool

if __name__ == "__main__":
    sys.exit(run_tool("verify"))
