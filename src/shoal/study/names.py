"""File names made from labels: moved to :mod:`shoal.io.names`; these names are kept for their callers."""

from shoal.io.names import case_tag, figure_name, safe_name

__all__ = ["case_tag", "figure_name", "safe_name"]
