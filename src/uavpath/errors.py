"""Typed errors.

Every error a user can cause derives from :class:`UavpathError`; the CLI turns it into one
line on stderr and exit code 2. A valid query without a collision-free path is not an error:
planners report it as ``PlanStatus.NO_PATH`` (the CLI exits 1).
"""

from __future__ import annotations

__all__ = ["UavpathError", "MapError", "ParameterError", "MissionError"]


class UavpathError(ValueError):
    """Bad input: a file, a box, a cell, a parameter. The message is one line for the user."""


class MapError(UavpathError):
    """A map file is missing, unreadable, corrupt, or describes no usable area."""


class ParameterError(UavpathError):
    """A parameter is outside its allowed range; the message names the range."""


class MissionError(UavpathError):
    """A mission file is missing, unreadable, or uses something uavpath cannot fly or check."""
