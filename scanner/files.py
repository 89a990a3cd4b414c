"""Files written whole or not at all: each appears under its final name only once fully
written (a temporary ``NAME.part`` beside it is renamed over it), so a full disk, a
read-only folder or a kill mid-write never leaves half a file where a good one was."""

from __future__ import annotations

import json
import os
from pathlib import Path

from .errors import storage_error


def discard(path: Path) -> None:
    """Remove ``path`` if it is there; a failure to remove is not the error to report."""
    try:
        path.unlink(missing_ok=True)
    except OSError:
        pass


def write_file_atomic(path: Path, *chunks: bytes | memoryview) -> None:
    """``chunks`` one after another at ``path``; StorageError naming the path and the
    system's reason (disk full, read-only) when that fails, with nothing left behind."""
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    try:
        with open(tmp, "wb") as f:
            for chunk in chunks:
                f.write(chunk)
        os.replace(tmp, path)
    except OSError as exc:
        discard(tmp)
        raise storage_error(exc, path) from None


def write_json_atomic(path: Path, data: dict) -> None:
    """``data`` as JSON at ``path``; OSError as raised (callers may retry after freeing
    space), with nothing left behind."""
    tmp = path.with_suffix(".json.part")
    try:
        tmp.write_text(json.dumps(data, indent=2))
        os.replace(tmp, path)
    except BaseException:
        discard(tmp)
        raise
