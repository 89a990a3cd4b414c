"""DeviceThread: one daemon thread that owns a device handle whose calls may block for
ever (a hung V4L2 camera), so that every call on it can be given a timeout.

Every call on the handle runs on the thread, in order; the caller waits at most its
timeout. A call that does not finish in time raises DeviceTimeoutError, and the thread
is then known to be blocked: further calls fail at once (no thread per frame, no queue
of calls behind the hung one) until it returns. ``stop`` is bounded too: it queues the
handle's cleanup and waits a limited time; a blocked thread runs the cleanup and ends
when the hung call returns, and a new DeviceThread (a reopen) never waits for it."""

from __future__ import annotations

import queue
import threading
from typing import Any, Callable, TypeVar

from scanner.errors import DeviceError, DeviceTimeoutError

T = TypeVar("T")


class _Job:
    def __init__(self, fn: Callable[[], Any], action: str) -> None:
        self.fn, self.action = fn, action
        self.done = threading.Event()
        self.result: Any = None
        self.error: BaseException | None = None


class DeviceThread:
    """A worker thread for one opened device; ``handle`` is whatever the jobs keep there
    (set it from a job, so the thread owns it)."""

    def __init__(self, what: str) -> None:
        self.what = what  # names the device in every message
        self.handle: Any = None
        self._jobs: queue.Queue[_Job | None] = queue.Queue()
        self._late: _Job | None = None  # the call a caller gave up waiting for
        self._thread = threading.Thread(target=self._run, name=f"device {what}", daemon=True)
        self._thread.start()

    @property
    def blocked(self) -> bool:
        """Whether a call that timed out is still running."""
        return self._late is not None and not self._late.done.is_set()

    def call(self, fn: Callable[[], T], timeout_s: float, action: str) -> T:
        """``fn()`` run on the thread; DeviceTimeoutError naming the device, ``action`` and
        the timeout when it does not return within ``timeout_s``."""
        if self.blocked:
            raise DeviceError(f"{self.what}: still blocked in {self._late.action} (the device "
                              "stopped answering); close it and open it again")
        if not self._thread.is_alive():
            raise DeviceError(f"{self.what}: the device thread has stopped; open it again")
        job = _Job(fn, action)
        self._jobs.put(job)
        if not job.done.wait(max(0.0, timeout_s)):
            self._late = job
            raise DeviceTimeoutError(f"{self.what}: {action} did not finish within {timeout_s:.3g} s "
                                     "(the device stopped answering)")
        if job.error is not None:
            raise job.error
        return job.result

    def stop(self, cleanup: Callable[[Any], None], timeout_s: float) -> bool:
        """Run ``cleanup(handle)`` on the thread and end it; False when that did not happen
        within ``timeout_s`` (the thread does it, and ends, once its hung call returns)."""
        def last() -> None:
            handle, self.handle = self.handle, None
            if handle is not None:
                cleanup(handle)

        job = _Job(last, "closing")
        self._jobs.put(job)
        self._jobs.put(None)
        finished = job.done.wait(timeout_s)
        if finished and job.error is not None:
            raise job.error
        return finished

    def join(self, timeout_s: float) -> bool:
        """Wait for the thread to end; whether it has."""
        self._thread.join(timeout_s)
        return not self._thread.is_alive()

    def _run(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            try:
                job.result = job.fn()
            except BaseException as exc:  # noqa: BLE001 - handed to the caller
                job.error = exc
            job.done.set()
