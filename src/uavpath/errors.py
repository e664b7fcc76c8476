"""Typed errors.

Every error a user can cause derives from :class:`UavpathError`; the CLI turns it into one
line on stderr and exit code 2. :class:`NoPathError` (exit code 1) means the input was valid
but no collision-free path exists.
"""

from __future__ import annotations

__all__ = ["UavpathError", "MapError", "ParameterError", "NoPathError"]


class UavpathError(ValueError):
    """Bad input: a file, a box, a cell, a parameter. The message is one line for the user."""


class MapError(UavpathError):
    """A map file is missing, unreadable, corrupt, or describes no usable area."""


class ParameterError(UavpathError):
    """A parameter is outside its allowed range; the message names the range."""


class NoPathError(RuntimeError):
    """The input is valid but no collision-free path joins start and goal."""
