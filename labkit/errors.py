"""The one error hierarchy of labkit.

Every error labkit raises on purpose is a :class:`LabkitError`. Errors about
arguments also derive from :class:`ValueError`, so ordinary ``except
ValueError`` code keeps working. The command-line interface turns any
``LabkitError`` into one line on stderr and exit status 2.
"""

from __future__ import annotations

__all__ = [
    "BagReadError",
    "BagWriteError",
    "BundleError",
    "CallError",
    "DatasetError",
    "InputError",
    "InputModified",
    "LabkitError",
    "LogFormatError",
    "MapFormatError",
    "MapMismatchError",
    "ScanFormatError",
    "StubFunctionError",
    "StudentCodeError",
    "TopicNotFoundError",
]


class LabkitError(Exception):
    """Base class of every error labkit raises on purpose."""


class InputError(LabkitError, ValueError):
    """An argument has the wrong shape, type or value."""


class ScanFormatError(InputError):
    """A laser scan is inconsistent (ranges do not match angles, bad limits)."""


class MapFormatError(LabkitError):
    """A map file (yaml, pgm, Wean ``.dat``) is missing, malformed or inconsistent."""


class BagReadError(LabkitError):
    """A ROS bag cannot be read: missing, truncated, corrupt or unsupported."""


class BagWriteError(LabkitError):
    """A ROS bag cannot be written (the partial output is removed)."""


class TopicNotFoundError(BagReadError):
    """A bag does not contain the requested topic."""


class LogFormatError(LabkitError):
    """A text log (CMU Wean Hall, CARMEN) is malformed."""


class DatasetError(LabkitError):
    """A shipped dataset is missing, unknown or fails its checksum."""


class MapMismatchError(LabkitError):
    """The scans do not fit the map even after localization: wrong map for this bag."""


class BundleError(LabkitError):
    """The student bundle cannot be built (no contract, nbgrader failed, a stub check failed)."""


class CallError(LabkitError):
    """A graded function's return value is not a plain numeric array."""


class InputModified(CallError):
    """A graded function changed an array it was given (the caller's data).

    ``argument`` names the argument (its parameter name, or ``"argument k"``);
    the message says what to do (:func:`labkit.checks.spec.modified_message`).
    """

    def __init__(self, argument: str, message: str) -> None:
        super().__init__(message)
        self.argument = argument


class StudentCodeError(LabkitError):
    """A student's notebook cannot be found, or its code does not load."""


class StubFunctionError(StudentCodeError):
    """A function the caller needs is missing from the student's notebook or still its stub."""
