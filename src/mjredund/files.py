"""Output files written whole or not at all (a temporary file beside the target, then a rename), and
input text files read within bounds (their size, their nesting, their integers) before they are parsed."""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import secrets
import stat
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from mjredund.errors import MjRedundError


def write_atomically(path: str | Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(tmp)`` on a temporary path beside ``path``, then rename it to ``path``.

    A failure or an interruption leaves nothing behind, not even the folders it made. The temporary
    name keeps the suffix, which ffmpeg and matplotlib read as the format, and is no longer than the
    final name allows. The file gets the usual permissions (0644 under umask 022). A symbolic link is
    followed: its target is written (the temporary file beside it), the link stays a link.
    """
    path = Path(path)
    target = Path(os.path.realpath(path)) if path.is_symlink() else path
    # The stem is cut so that the temporary name fits wherever the final name (≤ 255 bytes) fits.
    stem = os.fsencode(target.stem)[:_TMP_STEM].decode(errors="ignore")
    tmp = target.with_name(f".{stem}.{os.getpid()}-{secrets.token_hex(4)}.tmp{target.suffix}")
    made = [p for p in target.parents if not p.exists()]
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        write(tmp)
        os.replace(tmp, target)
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


# Bounds on an input text file (docs/limits.md), each checked before the file is parsed.
MAX_TEXT_FILE = 16 * 2**20  # [bytes] a suite file or a JSON record (a record of 3600 steps takes ~5 MB)
MAX_NESTING = 64  # arrays and tables (objects) inside one another
MAX_INT_DIGITS = sys.int_info.default_max_str_digits  # Python's own bound on reading an integer (4300)
# JSON and TOML strings, whose brackets do not nest; a multi-line TOML string reads as three of them.
_QUOTED = re.compile(rb'"(?:[^"\\]|\\.)*"|\'[^\'\n]*\'')
_DIGITS = re.compile(rb"\d{%d}" % (MAX_INT_DIGITS + 1))
_CHUNK = 2**20  # [bytes] the nesting is counted a chunk at a time, to keep its arrays small


def read_text(path: str | Path, what: str) -> str:
    """The UTF-8 text of the input file ``path`` (``what`` names it in messages), refused with one
    MjRedundError line if it is missing, not a regular file, above MAX_TEXT_FILE, not UTF-8 text,
    nested deeper than MAX_NESTING or holding a number of more than MAX_INT_DIGITS digits."""
    path = Path(path)
    try:
        if not stat.S_ISREG(path.stat().st_mode):  # a pipe or a device could be read for ever
            raise MjRedundError(f"{what} {path} is not a regular file")
        with path.open("rb") as f:
            data = f.read(MAX_TEXT_FILE + 1)
    except OSError as exc:
        raise MjRedundError(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_TEXT_FILE:
        raise MjRedundError(f"{path}: a {what} may have at most {MAX_TEXT_FILE // 2**20} MiB")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise MjRedundError(f"{path}: not a text file (byte {exc.start} is not UTF-8)") from None
    bare = _QUOTED.sub(b"", data)
    depth = 0
    for at in range(0, len(bare), _CHUNK):
        chunk = np.frombuffer(bare, dtype=np.uint8, count=min(_CHUNK, len(bare) - at), offset=at)
        steps = np.isin(chunk, _OPEN).astype(np.int32) - np.isin(chunk, _CLOSE)
        levels = depth + np.cumsum(steps)
        if levels.size and levels.max() > MAX_NESTING:
            line = bare[: at + int(np.argmax(levels > MAX_NESTING))].count(b"\n") + 1
            raise MjRedundError(f"{path}: line {line}: nested more than {MAX_NESTING} deep (arrays, tables)")
        depth = int(levels[-1]) if levels.size else depth
    if (long := _DIGITS.search(bare)) is not None:
        line = bare[: long.start()].count(b"\n") + 1
        raise MjRedundError(f"{path}: line {line}: a number of more than {MAX_INT_DIGITS} digits")
    return text


_OPEN, _CLOSE = (np.frombuffer(b"[{", dtype=np.uint8), np.frombuffer(b"]}", dtype=np.uint8))
