#!/usr/bin/env python
"""Command line of mjredund: see `python scripts/run.py --help` (SPEC §5)."""

import os
import sys
from pathlib import Path

# Lets a fresh clone run the script before (or without) `pip install -e .`.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

try:
    from mjredund.cli import main
except (AttributeError, ImportError, OSError, RuntimeError) as exc:
    # `import mujoco` itself fails when MUJOCO_GL names a backend it cannot load (MUJOCO.md).
    backend = os.environ.get("MUJOCO_GL")
    if backend is None:
        raise
    reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    print(f"run.py: error: MuJoCo cannot start with MUJOCO_GL={backend} ({reason}); set MUJOCO_GL=egl "
          "(or unset it) and install EGL (Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri)",
          file=sys.stderr)
    sys.exit(2)

if __name__ == "__main__":
    sys.exit(main())
