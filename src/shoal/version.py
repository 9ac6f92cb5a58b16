"""The version of shoal (a leaf module: every layer may read it)."""

__version__ = "0.1.0"
