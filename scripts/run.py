#!/usr/bin/env python
"""Command line of mjredund: see `python scripts/run.py --help` (SPEC §5)."""

import sys
from pathlib import Path

# Lets a fresh clone run the script before (or without) `pip install -e .`.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from mjredund.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())
