"""Lengths as users write them: ``"5m"``, ``"1e-4deg"``, ``"2"`` or ``"2cells"``."""

from __future__ import annotations

import math

from .errors import ParameterError

__all__ = ["parse_length"]


def parse_length(text: str | float, *, what: str, allow: tuple[str, ...]) -> tuple[float, str]:
    """Parse ``"5m"``, ``"1e-4deg"``, ``"2"`` (cells) into ``(value, unit)``.

    ``allow`` lists the accepted units among ``"m"``, ``"deg"``, ``"cells"``; a bare number
    takes the last unit in ``allow``.
    """
    if isinstance(text, int | float):
        value, unit = float(text), allow[-1]
    else:
        s = str(text).strip().lower()
        unit = allow[-1]
        for suffix, u in (("deg", "deg"), ("cells", "cells"), ("cell", "cells"), ("m", "m")):
            if s.endswith(suffix):
                s, unit = s[: -len(suffix)].strip(), u
                break
        try:
            value = float(s)
        except ValueError:
            raise ParameterError(
                f"{what} {text!r} is not a number with a unit ({', '.join(allow)})"
            ) from None
    if unit not in allow:
        raise ParameterError(f"{what} {text!r}: unit must be one of {', '.join(allow)}")
    if not math.isfinite(value):
        raise ParameterError(f"{what} {text!r} must be finite")
    return value, unit
