"""Running whole scenarios (all cases x schemes) and tabulating their metrics."""

from shoal.study.runner import RunOutcome, run_built, run_scenario
from shoal.study.tables import metrics_rows, run_rows

__all__ = ["RunOutcome", "metrics_rows", "run_built", "run_rows", "run_scenario"]
