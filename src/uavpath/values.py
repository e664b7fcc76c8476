"""Numbers as the library hands them out: JSON-ready floats and 63-bit seeds.

A small module of its own, importing only numpy, so that the result types, the reports and
the experiment specs can share these without importing one another.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["finite_or_none", "json_value", "seed_of"]


def finite_or_none(v: float | None, digits: int | None = None) -> float | None:
    """``v`` as a JSON-ready float: None when it is None, NaN or infinite (JSON has no
    such numbers), else ``float(v)``, rounded to ``digits`` decimals when given."""
    if v is None:
        return None
    f = float(v)
    if not math.isfinite(f):
        return None
    return f if digits is None else round(f, digits)


def json_value(v: Any) -> Any:
    """JSON-ready: a float that is not finite becomes None; anything else is returned as it
    is (unlike :func:`finite_or_none`, ints, strings and lists pass through)."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def seed_of(seq: np.random.SeedSequence) -> int:
    """The integer seed a run reports for ``seq``: its first 64-bit word, shifted right by
    one bit so that it fits a signed 64-bit integer (SQLite's, JSON readers')."""
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> 1)
