"""The results store of a sweep: moved to :mod:`shoal.io.store` (the outputs'); these names are kept for their callers."""

from shoal.io.store import (
    MANIFEST,
    RESULT_COLUMNS,
    RUN_COLUMNS,
    SCHEMA_VERSION,
    STORE_FORMAT,
    Coded,
    StoreError,
    SweepStore,
    arrow_type,
    column_value,
    columns_table,
    results_schema,
    runs_schema,
)

__all__ = [
    "MANIFEST",
    "RESULT_COLUMNS",
    "RUN_COLUMNS",
    "SCHEMA_VERSION",
    "STORE_FORMAT",
    "Coded",
    "StoreError",
    "SweepStore",
    "arrow_type",
    "column_value",
    "columns_table",
    "results_schema",
    "runs_schema",
]
