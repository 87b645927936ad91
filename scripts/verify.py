#!/usr/bin/env python
"""Verify anyone's joint path, or re-verify a recorded executed motion: see `python scripts/verify.py --help`."""

import sys

from _signals import interrupt_at_once

interrupt_at_once("verify.py", __name__)  # a Ctrl-C while mjredund loads: one line too

from mjredund.commands import run_tool  # noqa: E402

if __name__ == "__main__":
    sys.exit(run_tool("verify"))
