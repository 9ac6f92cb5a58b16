"""A computed FDI: residuals, thresholds, decisions and severity estimates per agent and actuator.

The thesis' FDI *model* (:mod:`shoal.faults.fdi`) is told the detection time, the severity
and the faulty agent.  This package computes them from the same signals a vehicle has:

* :mod:`shoal.diagnosis.observer` -- a generalised-momentum observer on the body-frame
  dynamics whose residual is a low-passed estimate of the force discrepancy
  ``tau_applied - tau_cmd`` per actuator, a confirmation counter, and a recursive
  least-squares estimate of each actuator's effectiveness ``k_j``;
* :mod:`shoal.diagnosis.thresholds` -- the threshold, derived from the uncertainty bound
  ``rho``, the current and the sensor noise, and the detection time it implies.

See docs/fdi.md for the derivation and for what it detects of each fault type of Table 2.2.
"""

from shoal.diagnosis.observer import FdiParams, FdiState, FdiSummary, fdi_init, fdi_step, summarize
from shoal.diagnosis.thresholds import (
    current_bound_body,
    discretisation_bound,
    hessian_bound,
    implied_detection_time,
    jacobian_bound,
    noise_sigma,
    uncertainty_bound_body,
)

__all__ = [
    "FdiParams",
    "FdiState",
    "FdiSummary",
    "current_bound_body",
    "discretisation_bound",
    "fdi_init",
    "fdi_step",
    "hessian_bound",
    "implied_detection_time",
    "jacobian_bound",
    "noise_sigma",
    "summarize",
    "uncertainty_bound_body",
]
