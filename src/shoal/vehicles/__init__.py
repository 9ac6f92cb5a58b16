"""Vehicle models: the 3-DOF Fossen model, uncertainty models and the catalog."""

from shoal.vehicles.catalog import get_vehicle, list_vehicles
from shoal.vehicles.model import FleetModel, VehicleModel, from_hydrodynamic_derivatives
from shoal.vehicles.uncertainty import (
    ExpressionUncertainty,
    NoUncertainty,
    ThesisUncertainty,
    UncertaintyModel,
)

__all__ = [
    "ExpressionUncertainty",
    "FleetModel",
    "NoUncertainty",
    "ThesisUncertainty",
    "UncertaintyModel",
    "VehicleModel",
    "from_hydrodynamic_derivatives",
    "get_vehicle",
    "list_vehicles",
]
