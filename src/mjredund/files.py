"""Writing output files whole or not at all: a temporary file in the target folder, then a rename."""

from __future__ import annotations

import contextlib
import json
import math
import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import Any

from mjredund.errors import MjRedundError


def write_atomically(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``path``, then rename it to ``path``.

    A failure or an interruption leaves nothing behind, not even the folders it made. The temporary
    name keeps the suffix, which ffmpeg and matplotlib read as the format, and is no longer than the
    final name allows. The file gets the usual permissions (0644 under umask 022).
    """
    path = Path(path)
    # The stem is cut so that the temporary name fits wherever the final name (≤ 255 bytes) fits.
    stem = os.fsencode(path.stem)[:_TMP_STEM].decode(errors="ignore")
    tmp = path.with_name(f".{stem}.{os.getpid()}-{secrets.token_hex(4)}.tmp{path.suffix}")
    made = [p for p in path.parents if not p.exists()]
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        _discard(tmp, made)
        raise MjRedundError(f"cannot write {path}: {exc.strerror or exc}") from None
    except BaseException:
        _discard(tmp, made)
        raise
    return path


_TMP_STEM = 150  # [bytes] of the final stem kept in the temporary name


def _discard(tmp: Path, made: list[Path]) -> None:
    with contextlib.suppress(OSError):
        tmp.unlink(missing_ok=True)
    for folder in made:  # innermost first; a folder that something else filled meanwhile stays
        with contextlib.suppress(OSError):
            folder.rmdir()


def strict_json(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None, so that the JSON is strict (RFC 8259)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json(v) for v in value]
    return value


def write_json(path: str | Path, payload: Any) -> Path:
    """Write ``payload`` as strict JSON (NaN and infinities as null), whole or not at all."""
    text = json.dumps(strict_json(payload), indent=1, allow_nan=False) + "\n"
    return write_atomically(path, lambda tmp: tmp.write_text(text))
