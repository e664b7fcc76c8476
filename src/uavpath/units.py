"""Lengths as users write them: ``"5m"``, ``"1e-4deg"``, ``"2"`` or ``"2cells"``."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

from .errors import ParameterError

__all__ = ["parse_length", "DECIMAL"]

#: A plain ASCII decimal (nan and inf are read, then refused as not finite).
DECIMAL = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:nan|inf)", re.ASCII)


def parse_length(text: Any, *, what: str, allow: tuple[str, ...]) -> tuple[float, str]:
    """Parse ``"5m"``, ``"1e-4deg"``, ``"2"`` (cells) into ``(value, unit)``.

    ``allow`` lists the accepted units among ``"m"``, ``"deg"``, ``"cells"``; a bare number
    takes the last unit in ``allow``. Only plain ASCII decimals are numbers: ``float`` also
    takes ``"5_0"`` (50) and non-ASCII digits, which no user means as a length.

    Raises
    ------
    ParameterError
        Not a number with an allowed unit, or not finite; its ``param`` is ``what``.
    """
    if isinstance(text, bool) or not isinstance(text, str | int | float | np.integer | np.floating):
        raise ParameterError(
            f"{what} must be a number with a unit ({', '.join(allow)}), got {text!r}", param=what
        )
    if not isinstance(text, str):
        value, unit = float(text), allow[-1]
    else:
        s = text.strip().lower()
        unit = allow[-1]
        for suffix, u in (("deg", "deg"), ("cells", "cells"), ("cell", "cells"), ("m", "m")):
            if s.endswith(suffix):
                s, unit = s[: -len(suffix)].strip(), u
                break
        if not DECIMAL.fullmatch(s):
            raise ParameterError(
                f"{what} {text!r} is not a number with a unit ({', '.join(allow)})", param=what
            )
        value = float(s)
    if unit not in allow:
        raise ParameterError(f"{what} {text!r}: unit must be one of {', '.join(allow)}", param=what)
    if not math.isfinite(value):
        raise ParameterError(f"{what} {text!r} must be finite", param=what)
    return value, unit
