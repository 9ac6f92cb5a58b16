"""Reproduction of the thesis: its published tables as data, and the comparison with shoal."""

from shoal.reproduce.compare import ComparisonRow, ThesisValue, compare_scenario, load_thesis_tables, summarize

__all__ = ["ComparisonRow", "ThesisValue", "compare_scenario", "load_thesis_tables", "summarize"]
