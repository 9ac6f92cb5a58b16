"""The ``shoal`` command line (typer + rich); it orchestrates and owns no logic."""
