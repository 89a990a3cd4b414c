"""One small exception hierarchy; the CLI maps each class to an exit status."""

from __future__ import annotations


class ScannerError(Exception):
    """Base of every error the scanner raises on purpose."""

    exit_code = 1


def add_note(exc: BaseException, note: str) -> None:
    """Attach what else went wrong while ``exc`` was on its way out (a device that then
    failed to close): the CLI reports ``exc`` first, then these."""
    notes = getattr(exc, "scanner_notes", None)
    if notes is None:
        notes = []
        try:
            exc.scanner_notes = notes  # type: ignore[attr-defined]
        except AttributeError:
            return
    notes.append(note)


def notes_of(exc: BaseException) -> list[str]:
    return list(getattr(exc, "scanner_notes", ()))


class Terminated(KeyboardInterrupt):
    """The process was asked to stop (SIGTERM, SIGHUP): handled like Ctrl-C, so devices
    are closed and what was captured is kept, then the exit status is 128 + signal."""

    def __init__(self, signal_name: str, signal_number: int) -> None:
        super().__init__(signal_name)
        self.signal_name = signal_name
        self.exit_code = 128 + signal_number


class ConfigError(ScannerError):
    """A rig file, calibration file or command-line value is wrong."""

    exit_code = 2


class SessionError(ScannerError):
    """A saved session folder is incomplete or unreadable."""

    exit_code = 2


class StorageError(ScannerError):
    """A file or folder could not be written or read (full disk, read-only, not a folder)."""

    exit_code = 3


def storage_error(exc: OSError, path: object = None) -> StorageError:
    """One line for a failed file operation: the path and the system's reason."""
    where = exc.filename if exc.filename is not None else path
    reason = exc.strerror or str(exc) or type(exc).__name__
    return StorageError(f"{where}: {reason}" if where is not None else reason)


class DeviceError(ScannerError):
    """A device failed to open, answer or deliver data."""

    exit_code = 3


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A blocking device call did not finish within its timeout."""


class ScanAborted(ScannerError):
    """The user stopped the scan (Esc in the projector window)."""

    exit_code = 130


class SceneMotionError(ScannerError):
    """A view's frames show the scene moving during a multi-frame code: its cloud would
    be wrong, so none is made (the frames are kept)."""

    exit_code = 5


class CalibrationError(ScannerError):
    """Calibration data is missing, inconsistent or does not converge."""

    exit_code = 4


class RegistrationError(ScannerError):
    """Views that cannot be registered (too few points, too little overlap)."""

    exit_code = 2
