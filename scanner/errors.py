"""One small exception hierarchy; the CLI maps each class to an exit status."""

from __future__ import annotations


class ScannerError(Exception):
    """Base of every error the scanner raises on purpose."""

    exit_code = 1


class ConfigError(ScannerError):
    """A rig file, calibration file or command-line value is wrong."""

    exit_code = 2


class SessionError(ScannerError):
    """A saved session folder is incomplete or unreadable."""

    exit_code = 2


class DeviceError(ScannerError):
    """A device failed to open, answer or deliver data."""

    exit_code = 3


class DeviceTimeoutError(DeviceError, TimeoutError):
    """A blocking device call did not finish within its timeout."""


class ScanAborted(ScannerError):
    """The user stopped the scan (Esc in the projector window)."""

    exit_code = 130


class CalibrationError(ScannerError):
    """Calibration data is missing, inconsistent or does not converge."""

    exit_code = 4
