"""Sweep methods over tasks, modes, seeds and parameters into a results database (see --help)."""
import sys

from _signals import interrupt_at_once

interrupt_at_once("sweep.py", __name__)  # a Ctrl-C while mjredund loads: one line too

from mjredund.commands import run_tool  # noqa: E402

if __name__ == "__main__":  # worker processes are spawned and import this module again
    sys.exit(run_tool("sweep"))
