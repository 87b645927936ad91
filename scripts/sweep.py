"""Sweep methods over tasks, modes, seeds and parameters into a results database (see --help)."""
import sys

from mjredund.sweep_cli import main

sys.exit(main())
