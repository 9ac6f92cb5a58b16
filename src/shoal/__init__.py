"""shoal: cooperative control and fault recovery of fleets of heterogeneous AUVs."""

__version__ = "0.1.0"
