"""Formations and virtual-leader references."""

from shoal.formation.offsets import Formation, regular_polygon, thesis_formation
from shoal.formation.reference import LeaderSamples, Reference

__all__ = ["Formation", "LeaderSamples", "Reference", "regular_polygon", "thesis_formation"]
