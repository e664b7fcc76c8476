"""Typed errors.

Every error a user can cause derives from :class:`UavpathError`; the CLI turns it into one
line on stderr and exit code 2. A valid query without a collision-free path is not an error:
planners report it as ``PlanStatus.NO_PATH`` (the CLI exits 1).
"""

from __future__ import annotations

__all__ = [
    "UavpathError",
    "MapError",
    "ParameterError",
    "MissionError",
    "ResourceError",
    "SpecError",
    "DatabaseMismatch",
]


class UavpathError(ValueError):
    """Bad input: a file, a box, a cell, a parameter. The message is one line for the user."""


class MapError(UavpathError):
    """A map file is missing, unreadable, corrupt, or describes no usable area."""


class ParameterError(UavpathError):
    """A parameter is outside its allowed range; the message names the range.

    Attributes
    ----------
    param : str or None
        The parameter the error is about, by its Python name (``"altitude"``,
        ``"risk_weight"``), when one is; a front end says it in its own words (the CLI:
        ``--altitude``). The message starts with that name when it can.
    """

    def __init__(self, message: str, *, param: str | None = None) -> None:
        super().__init__(message)
        self.param = param


class MissionError(UavpathError):
    """A mission file is missing, unreadable, or uses something uavpath cannot fly or check."""


class ResourceError(UavpathError):
    """The machine cannot do what was asked (not enough memory for the grid): the CLI exits 3,
    the code for a system failure, not 2."""


class SpecError(UavpathError):
    """A spec is malformed: the message names the key and what it allows."""


class DatabaseMismatch(UavpathError):
    """A results database holds the runs of another spec than the one being run.

    The message says only what is wrong (``<db> holds runs of another spec (<hash>)``); a
    front end adds how to proceed (the CLI: another ``--db``, or ``--force``; the library:
    ``force=True``).

    Attributes
    ----------
    path : str
        The database file.
    other : str
        The hash of the most recent other spec in it.
    """

    def __init__(self, path: object, other: str) -> None:
        super().__init__(f"{path} holds runs of another spec ({other})")
        self.path = str(path)
        self.other = other

    def __reduce__(self) -> tuple[type[DatabaseMismatch], tuple[str, str]]:
        # The default pickling calls cls(*args) with the one message argument; rebuild from
        # the attributes instead, so the error survives a trip through a process pool.
        return (type(self), (self.path, self.other))
