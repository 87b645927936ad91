"""Sweep methods over tasks, modes, seeds and parameters into a results database (see --help)."""
import sys

from mjredund.sweep_cli import main

if __name__ == "__main__":  # worker processes are spawned and import this module again
    sys.exit(main())
