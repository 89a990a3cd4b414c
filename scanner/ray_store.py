"""Ray tables kept on disk between processes, keyed by what determines them.

Building a calibration's ray tables costs most of a second (every camera and projector
pixel's ray, each projector column's plane); every ``scanner process`` or ``capture``
would pay it again. They are stored under the user's cache folder
(``$SCANNER_CACHE_DIR``, else ``$XDG_CACHE_HOME/scanner``, else ``~/.cache/scanner``;
``SCANNER_CACHE_DIR=off`` turns it off), one uncompressed ``.npz`` per calibration named
by a hash of its key, the ``KEEP`` most recently used kept. It is only a cache: a file
that cannot be read, or does not hold what the key says, is rebuilt; a folder that
cannot be written is skipped (the tables are then built in each process, as without it).
"""

from __future__ import annotations

import hashlib
import io
import os
from pathlib import Path

import numpy as np

from .errors import StorageError
from .files import write_file_atomic

FORMAT = 2  # bump when the tables' layout or meaning changes
KEEP = 4  # calibrations kept on disk (about 24 MB each at 1280x1024 + 1280x800)


def cache_dir() -> Path | None:
    """The folder of the ray tables, or None when the cache is turned off."""
    env = os.environ.get("SCANNER_CACHE_DIR")
    if env is not None:
        return None if env.strip().lower() in ("", "off", "0", "none") else Path(env) / "rays"
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "scanner" / "rays"


def entry_path(key: tuple[str, ...]) -> Path | None:
    """Where the tables of ``key`` live (None: cache off)."""
    folder = cache_dir()
    if folder is None:
        return None
    digest = hashlib.sha256("\n".join((f"format {FORMAT}", *key)).encode()).hexdigest()[:32]
    return folder / f"{digest}.npz"


def load(key: tuple[str, ...], expected: dict[str, tuple[tuple[int, ...], str]]) -> dict[str, np.ndarray] | None:
    """The arrays stored for ``key`` if there are any and each has the shape and dtype
    ``expected`` names; else None."""
    path = entry_path(key)
    if path is None or not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            if set(data.files) != set(expected):
                return None
            arrays = {name: data[name] for name in data.files}
    except Exception:  # noqa: BLE001 - a damaged or foreign file of any kind: rebuild it
        return None
    for name, (shape, dtype) in expected.items():
        a = arrays[name]
        if a.shape != tuple(shape) or a.dtype != np.dtype(dtype):
            return None
    try:
        os.utime(path)  # most recently used
    except OSError:
        pass
    return arrays


def save(key: tuple[str, ...], arrays: dict[str, np.ndarray]) -> Path | None:
    """Store ``arrays`` for ``key`` (atomically) and prune to the ``KEEP`` newest; the
    path, or None when the cache is off or its folder cannot be written."""
    path = entry_path(key)
    if path is None:
        return None
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_file_atomic(path, buffer.getbuffer())
    except (OSError, StorageError):
        return None
    _prune(path.parent)
    return path


def _prune(folder: Path) -> None:
    try:
        entries = sorted(folder.glob("*.npz"), key=lambda p: p.stat().st_mtime, reverse=True)
        for old in entries[KEEP:]:
            old.unlink()
    except OSError:
        pass
