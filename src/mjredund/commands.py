"""The mjredund command: run, verify, sweep and report, each also a script in scripts/.

mjredund run ... is python scripts/run.py ...; mjredund TOOL --help describes each tool.
"""

from __future__ import annotations

import importlib
import os
import sys

from mjredund.process import setup_process

# Tool name -> module with main(argv=None, prog=...) -> int.
TOOLS = {
    "run": "mjredund.cli",
    "verify": "mjredund.verify_cli",
    "sweep": "mjredund.sweep_cli",
    "report": "mjredund.report_cli",
}


def _mujoco_unusable(prog: str, exc: BaseException) -> int:
    backend = os.environ.get("MUJOCO_GL")
    reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    print(f"{prog}: error: MuJoCo cannot start with MUJOCO_GL={backend} ({reason}); set MUJOCO_GL=egl "
          "(or unset it) and install EGL (Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri)",
          file=sys.stderr)
    return 2


def run_tool(name: str, argv: list[str] | None = None, prog: str | None = None) -> int:
    """Set the process up (:func:`mjredund.process.setup_process`), import tool ``name`` and run its
    ``main`` under ``prog``; a MuJoCo that cannot start is one line and exit 2."""
    prog = prog or f"{name}.py"
    setup_process()  # before the tool's imports load MuJoCo and numba
    try:
        module = importlib.import_module(TOOLS[name])
        # Every tool uses MuJoCo, some only later (the report's thumbnails): a backend it cannot load is
        # bad input, said here and not as an internal error halfway through.
        importlib.import_module("mujoco")
    except KeyboardInterrupt:  # Ctrl-C while numpy, numba and MuJoCo load: still one line
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except (AttributeError, ImportError, OSError, RuntimeError) as exc:
        # `import mujoco` itself fails when MUJOCO_GL names a backend it cannot load.
        if os.environ.get("MUJOCO_GL") is None:
            raise
        return _mujoco_unusable(prog, exc)
    return module.main(argv, prog=prog)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    usage = f"usage: mjredund {{{','.join(TOOLS)}}} [options]   (mjredund TOOL --help)"
    if not argv or argv[0] in ("-h", "--help"):
        print(f"{usage}\n\n{__doc__.strip()}")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in TOOLS:
        print(f"mjredund: error: unknown tool '{name}'; valid: {', '.join(TOOLS)}", file=sys.stderr)
        return 2
    return run_tool(name, rest, prog=f"mjredund {name}")


if __name__ == "__main__":
    sys.exit(main())
