"""A bounded cache of projector emissions by pattern content.

The emission of a pattern (gamma, black level, colour mixing, projector blur) depends
only on the pattern's pixels and the projector's settings, and scans show the same
patterns again and again (every view of a turntable scan, every board pose of the
calibration wizard, every test scanning the same rig). One cache per process, shared by
every SimWorld, keyed by the settings and a digest of the pixels, least recently used
out first once over its byte budget. The arrays it hands out are read-only.
"""

from __future__ import annotations

import hashlib
import threading
from collections import OrderedDict
from typing import Callable, Hashable

import numpy as np

BUDGET_BYTES = 256 << 20  # 64 grey emissions of a 1280x800 projector

_lock = threading.Lock()
_entries: "OrderedDict[tuple, np.ndarray]" = OrderedDict()
_bytes = 0


def pattern_key(settings: Hashable, pattern: np.ndarray) -> tuple:
    """The cache key of a pattern under the projector ``settings``."""
    p = np.ascontiguousarray(pattern)
    return settings, p.shape, p.dtype.str, hashlib.sha1(p.data).digest()


def cached(key: tuple, make: Callable[[], np.ndarray]) -> np.ndarray:
    """The emission stored under ``key``, else ``make()``'s, stored (read-only)."""
    global _bytes
    with _lock:
        hit = _entries.get(key)
        if hit is not None:
            _entries.move_to_end(key)
            return hit
    out = make()
    out.flags.writeable = False
    with _lock:
        if key not in _entries and out.nbytes <= BUDGET_BYTES:
            _entries[key] = out
            _bytes += out.nbytes
            while _bytes > BUDGET_BYTES:
                _, old = _entries.popitem(last=False)
                _bytes -= old.nbytes
    return out


def clear() -> None:
    """Forget every emission."""
    global _bytes
    with _lock:
        _entries.clear()
        _bytes = 0
