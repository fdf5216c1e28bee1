"""The project's error types. Every user-facing failure is one of these, so the CLI can print a
one-line message and exit with code 2 instead of a traceback."""

from __future__ import annotations

from pathlib import Path


class MotionManifoldError(Exception):
    """Base class of all errors that are the user's input, not a bug."""


class MocapFormatError(MotionManifoldError):
    """A mocap file that cannot be parsed; the message names the file and, where known, the line."""

    def __init__(self, path: str | Path | None, line: int | None, message: str) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.reason = message
        where = self.path if self.path is not None else "<input>"
        if line is not None:
            where = f"{where}:{line}"
        super().__init__(f"{where}: {message}")


class SkeletonMismatchError(MotionManifoldError):
    """A motion that does not fit the skeleton it is read or combined with."""


class DatasetError(MotionManifoldError):
    """A data folder that is missing, empty or inconsistent."""


class DownloadError(MotionManifoldError):
    """Fetching data failed (offline, unknown subject or trial, bad response)."""
