"""Output arrays for one view's one-pass cloud (``kernels.gray_points``), mapped ahead.

A fresh array's pages are mapped and zeroed by the kernel on first write: for the 27
bytes a point of a 1280x1024 view (35 MB) that is about 6 ms of CPU inside the pass.
In a scan the worker is idle while the next view's frames come in (44 frames at 60 Hz
take 0.73 s), so ``OutputPool`` prepares the next view's arrays then, in a background
thread, and hands each prepared set over once: every view still owns its own arrays
(the pass trims them in place to its point count, giving back the tail).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

PAGE = 4096  # bytes: one write a page maps it (a huge page maps on its first write too)


@dataclass(frozen=True)
class PointBuffers:
    """Arrays for up to ``size`` points: (size, 3) float32 points, (size, 3) uint8
    colours, int32 pixels, float32 gaps and confidences (what ``gray_points`` fills)."""

    points: np.ndarray
    colors: np.ndarray
    pixels: np.ndarray
    gaps: np.ndarray
    confidence: np.ndarray

    def __post_init__(self) -> None:
        n = self.pixels.shape[0]
        want = ((self.points, (n, 3), np.float32), (self.colors, (n, 3), np.uint8),
                (self.pixels, (n,), np.int32), (self.gaps, (n,), np.float32),
                (self.confidence, (n,), np.float32))
        for a, shape, dtype in want:  # the pass writes them unchecked, then trims them in place
            if a.shape != shape or a.dtype != dtype or not a.flags.c_contiguous or not a.flags.owndata:
                raise ValueError(f"PointBuffers: expected {shape} {np.dtype(dtype)} arrays owning "
                                 f"their data, got {a.shape} {a.dtype}")

    @property
    def size(self) -> int:
        return int(self.pixels.shape[0])

    def arrays(self) -> tuple[np.ndarray, ...]:
        return self.points, self.colors, self.pixels, self.gaps, self.confidence

    @classmethod
    def empty(cls, size: int) -> "PointBuffers":
        """Fresh arrays, their pages not yet mapped."""
        return cls(np.empty((size, 3), np.float32), np.empty((size, 3), np.uint8),
                   np.empty(size, np.int32), np.empty(size, np.float32),
                   np.empty(size, np.float32))

    @classmethod
    def mapped(cls, size: int) -> "PointBuffers":
        """Fresh arrays with every page written once (mapped and zeroed now, not by the
        pass that fills them)."""
        out = cls.empty(size)
        for a in out.arrays():
            flat = a.reshape(-1).view(np.uint8)
            flat[::PAGE] = 0  # one byte in every page (numpy lets the GIL go meanwhile)
            flat[-1:] = 0  # and the last page, where the array ends past the last stride
        return out


class OutputPool:
    """At most one prepared ``PointBuffers`` set, for one camera size: ``prepare`` maps
    it in a background thread (off the pass's path), ``take`` hands it over once (waiting
    for a preparation still running) or gives None (none for that size: the pass then
    allocates fresh arrays), ``release`` drops it."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._ready: PointBuffers | None = None
        self._thread: threading.Thread | None = None
        self._pending = 0  # the size being mapped

    def prepare(self, size: int) -> None:
        """Start mapping a set for ``size`` points unless one is ready or on its way (a
        set of another size under way is waited for, then replaced)."""
        if self._thread is not None and self._pending != size:
            self.wait()
        with self._lock:
            if self._thread is not None or (self._ready is not None and self._ready.size == size):
                return
            self._ready = None
            self._pending = size
            self._thread = threading.Thread(target=self._fill, args=(size,), daemon=True,
                                            name="point-buffers")
            self._thread.start()

    def _fill(self, size: int) -> None:
        buffers = None
        try:
            buffers = PointBuffers.mapped(size)
        except MemoryError:  # nothing prepared: the pass allocates its own arrays
            pass
        finally:
            with self._lock:
                self._ready = buffers
                self._thread = None

    def wait(self) -> None:
        """Until a preparation under way is done."""
        thread = self._thread
        if thread is not None:
            thread.join()

    def take(self, size: int) -> PointBuffers | None:
        """The prepared set for ``size`` points (no other caller gets it), or None."""
        self.wait()
        with self._lock:
            ready, self._ready = self._ready, None
        return ready if ready is not None and ready.size == size else None

    def release(self) -> None:
        """Drop the prepared set (a scan's last view is done: its memory goes back)."""
        self.wait()
        with self._lock:
            self._ready = None


POOL = OutputPool()  # the process's: ScanPipeline.decode_view prepares, the Gray decoder takes
