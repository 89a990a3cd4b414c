"""One view's frames as one file: a standard NumPy ``.npy`` array (N, H, W) or
(N, H, W, 3), uint8 or uint16, C order, written frame by frame as the camera delivers
them (no encoding: a frame costs one ``write`` of its bytes, so storage keeps up with a
60 Hz camera) and readable by ``numpy.load`` (``mmap_mode="r"`` too).

The header has a fixed length (``HEADER_BYTES``), so it can be rewritten in place: the
file is written as ``NAME.part`` with the header giving the sequence's full count, and
renamed to ``NAME`` when sealed, its header then giving the frames it holds (fewer when
the capture stopped early: they stay readable). A file shorter than its header says
(a copy cut short, a damaged disk) is found by its size."""

from __future__ import annotations

import ast
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import storage_error
from .files import discard

HEADER_BYTES = 128  # magic, version, length, then the header dict padded with spaces
MAGIC = b"\x93NUMPY\x01\x00"


def _header(count: int, frame_shape: tuple[int, ...], dtype: np.dtype) -> bytes:
    """The .npy 1.0 header of an array of ``count`` frames, exactly HEADER_BYTES long."""
    text = repr({"descr": np.dtype(dtype).newbyteorder("<").str, "fortran_order": False,
                 "shape": (int(count), *map(int, frame_shape))})
    body = HEADER_BYTES - len(MAGIC) - 2
    if len(text) + 1 > body:
        raise ValueError(f"a frame file header for {count} x {frame_shape} does not fit in {HEADER_BYTES} bytes")
    return MAGIC + body.to_bytes(2, "little") + (text.ljust(body - 1) + "\n").encode("latin1")


@dataclass(frozen=True)
class FrameFileInfo:
    """What a frame file holds, from its header and its size."""

    count: int  # frames the header says
    frame_shape: tuple[int, ...]  # (H, W) or (H, W, 3)
    dtype: np.dtype
    size: int  # bytes on disk

    @property
    def frame_bytes(self) -> int:
        return int(np.prod(self.frame_shape)) * self.dtype.itemsize

    @property
    def whole(self) -> int:
        """Frames wholly in the file (fewer than ``count`` when it is cut short)."""
        return min(self.count, max(0, self.size - HEADER_BYTES) // self.frame_bytes)

    @property
    def extra_bytes(self) -> int:
        """Bytes beyond the last whole frame: part of a torn frame, or more than the header says."""
        return self.size - HEADER_BYTES - self.whole * self.frame_bytes


def read_info(path: Path) -> FrameFileInfo:
    """The header and size of a frame file; ValueError saying why when it is not one,
    OSError as raised when it cannot be read."""
    with open(path, "rb") as f:
        head = f.read(HEADER_BYTES)
        size = os.fstat(f.fileno()).st_size
    if len(head) < HEADER_BYTES or head[: len(MAGIC)] != MAGIC:
        raise ValueError("not a frame stack (.npy 1.0) file")
    try:
        meta = ast.literal_eval(head[len(MAGIC) + 2:].decode("latin1").strip())
        dtype = np.dtype(meta["descr"])
        shape = tuple(int(s) for s in meta["shape"])
        ok = isinstance(meta, dict) and meta["fortran_order"] is False
    except (ValueError, SyntaxError, KeyError, TypeError, MemoryError, RecursionError):
        raise ValueError("its header is damaged") from None
    frame_ok = len(shape) in (3, 4) and shape[0] >= 0 and min(shape[1:]) >= 1 \
        and (len(shape) == 3 or shape[3] == 3)
    if not ok or not frame_ok or dtype not in (np.dtype("<u1"), np.dtype("<u2")):
        raise ValueError(f"its header describes no frame stack ({meta!r:.80})")
    return FrameFileInfo(shape[0], shape[1:], dtype, size)


def read_frames(path: Path, info: FrameFileInfo, out: np.ndarray) -> None:
    """The first ``len(out)`` frames of the file into ``out`` (shaped and typed as the
    header says; the caller has checked ``info``)."""
    with open(path, "rb") as f:
        f.seek(HEADER_BYTES)
        want = out.nbytes
        got = f.readinto(memoryview(out.reshape(-1)).cast("B"))
    if got != want:
        raise ValueError(f"ends {want - got} bytes early")


class FrameFileWriter:
    """Appends frames to ``PATH.part``; ``seal()`` makes it ``PATH`` with the frames it
    holds. Every OSError becomes a StorageError naming ``path``. Not thread-safe: one
    writer thread owns it."""

    def __init__(self, path: Path, count: int, frame_shape: tuple[int, ...], dtype: np.dtype) -> None:
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.frame_shape, self.dtype = tuple(frame_shape), np.dtype(dtype)
        self.count, self.written = int(count), 0
        self.frame_bytes = int(np.prod(self.frame_shape)) * self.dtype.itemsize
        self._f = None
        try:
            self._f = open(self.part, "wb", buffering=0)
            self._f.write(_header(self.count, self.frame_shape, self.dtype))
        except OSError as exc:
            self.discard()
            raise storage_error(exc, self.path) from None

    def append(self, image: np.ndarray) -> None:
        """One more frame (of the file's shape and type), written straight from its buffer."""
        if image.shape != self.frame_shape or image.dtype != self.dtype:
            raise ValueError(f"{self.path}: a {image.shape} {image.dtype} frame in a file of "
                             f"{self.frame_shape} {self.dtype}")
        if self.written >= self.count:
            raise ValueError(f"{self.path}: all {self.count} frames are written")
        data = memoryview(np.ascontiguousarray(image).reshape(-1)).cast("B")
        try:
            done = 0
            while done < len(data):  # a raw file may write less than asked
                done += self._f.write(data[done:])
        except OSError as exc:
            raise storage_error(exc, self.path) from None
        self.written += 1

    def seal(self) -> int:
        """Close the file under its final name holding the frames written (a torn last
        frame cut off, the header saying how many); the count. On failure nothing is
        left and the StorageError is raised."""
        try:
            end = HEADER_BYTES + self.written * self.frame_bytes
            if self.written < self.count:
                self._f.truncate(end)
                self._f.seek(0)
                self._f.write(_header(self.written, self.frame_shape, self.dtype))
            self._f.close()
            os.replace(self.part, self.path)
        except OSError as exc:
            self.discard()
            raise storage_error(exc, self.path) from None
        return self.written

    def discard(self) -> None:
        """Close and remove the unfinished file."""
        if self._f is not None:
            try:
                self._f.close()
            except OSError:
                pass
        discard(self.part)
