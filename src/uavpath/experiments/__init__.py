"""Experiments: a TOML spec -> runs on any executor -> SQLite rows -> the paper's tables."""

from .spec import Spec, load_spec

__all__ = ["Spec", "load_spec"]
