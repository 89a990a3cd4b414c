"""Frames to disk on a thread of their own, frame by frame as the capture loop hands
them over, so that neither the capture (which must keep up with the projector) nor the
decode worker waits for storage.

The capture loop owns each view's stack; it says when a view starts (``begin``), when
each frame is in the stack (``frame``) and when the view is done (``end``). The writer
reads each frame straight from the stack (no copy), so the stack is reused only after
``wait(view)``. The first failed write is kept: it stops all later writing, the view it
hit keeps the frames written before it (sealed, readable), and ``check`` (and ``wait``
for a view it kept from the disk) raise it, so the scan stops at the first failed write."""

from __future__ import annotations

import queue
import threading

from .session import SessionWriter, ViewFrames
from .types import CaptureStack


def view_key(key: int | tuple[int, str]) -> tuple[int, str | None]:
    """(view, camera) of a writer's view key: a view number (the reference camera's
    frames), or (view, camera name) for a stereo rig's other camera."""
    return (key, None) if isinstance(key, int) else (int(key[0]), str(key[1]))


def _record(key: int | tuple[int, str], count: int) -> tuple[int, int, str | None]:
    view, camera = view_key(key)
    return view, count, camera


class FrameWriter:
    """Writes each view's frames into the session in its layout, on one thread. A view
    is named by its number, or by (number, camera name) for a stereo rig's other camera."""

    def __init__(self, session: SessionWriter) -> None:
        self.session = session
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._done: dict[int, threading.Event] = {}
        self._whole: set[int] = set()  # views whose every frame is on disk
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="frame-writer", daemon=True)
        self._thread.start()

    def begin(self, view: int, stack: CaptureStack) -> None:
        """``view``'s frames will arrive in ``stack``, in pattern order."""
        self._done[view] = threading.Event()
        self._queue.put(("begin", view, stack))

    def frame(self, view: int, index: int) -> None:
        """Frame ``index`` of ``view`` is in its stack."""
        self._queue.put(("frame", view, index))

    def end(self, view: int) -> None:
        """Every frame of ``view`` was handed over."""
        self._queue.put(("end", view, None))

    def check(self) -> None:
        """Raise the first failed write, if one failed."""
        if self._error is not None:
            raise self._error

    def wait(self, view: int, raise_error: bool = True) -> None:
        """Until ``view``'s frames are on disk, or writing stopped: then (``raise_error``)
        the failed write that kept them from it."""
        self._done[view].wait()
        if raise_error and view not in self._whole:
            self.check()
            raise RuntimeError(f"view {view}: its frames were not all handed over")

    def close(self) -> None:
        """Write everything handed over, seal any view left open (its frames so far) and
        stop the thread."""
        if self._thread.is_alive():
            self._queue.put(("stop", None, None))
            self._thread.join()

    def _run(self) -> None:
        open_views: dict[int, tuple[ViewFrames, CaptureStack]] = {}
        while True:
            op, view, arg = self._queue.get()
            if op == "stop":
                break
            try:
                if self._error is not None:
                    continue  # nothing more is written after a failure
                if op == "begin":
                    frames = arg.frames
                    number, camera = view_key(view)
                    open_views[view] = (self.session.open_frames(
                        number, frames.shape[0], frames.shape[1:], frames.dtype, camera), arg)
                elif op == "frame":
                    files, stack = open_views[view]
                    files.add(arg, stack.pattern_names[arg], stack.frames[arg])
                elif op == "end":
                    files, _ = open_views.pop(view)
                    self.session.record_frames(*_record(view, files.seal()))
                    self._whole.add(view)
            except BaseException as exc:  # noqa: BLE001 - handed to the scan's threads
                self._error = exc
                self._seal_all(open_views)
            finally:
                if op == "end":
                    self._done[view].set()
        self._seal_all(open_views)
        for event in self._done.values():
            event.set()

    def _seal_all(self, open_views: dict[int, tuple[ViewFrames, CaptureStack]]) -> None:
        """Keep what was written of every open view (a failure to is not the one to report)."""
        for view, (files, _) in list(open_views.items()):
            try:
                self.session.record_frames(*_record(view, files.seal()))
            except Exception:  # noqa: BLE001 - seal leaves nothing half-written behind
                files.discard()
            del open_views[view]
