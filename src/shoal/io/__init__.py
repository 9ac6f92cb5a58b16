"""Writing run outputs: CSV tables, NetCDF time series, resolved scenario TOML."""

from shoal.io.outputs import write_csv, write_resolved_scenario, write_timeseries

__all__ = ["write_csv", "write_resolved_scenario", "write_timeseries"]
