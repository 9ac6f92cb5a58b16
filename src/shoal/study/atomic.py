"""Atomic file writes: moved to :mod:`shoal.io.atomic` (the outputs' own); these names are kept for their callers."""

from shoal.io.atomic import TEMP_PREFIX, TEMP_SUFFIX, atomic_write_bytes, atomic_write_text, temp_name

__all__ = ["TEMP_PREFIX", "TEMP_SUFFIX", "atomic_write_bytes", "atomic_write_text", "temp_name"]
