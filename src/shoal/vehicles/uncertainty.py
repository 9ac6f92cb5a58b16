"""Bounded model uncertainty Delta f (thesis 2.2.2 and 3.7).

An uncertainty model returns, for every agent, the uncertainty vector and a
component-wise bound ``rho`` with ``|Delta f_i| <= rho_i`` that the DSC
nonlinear damping term ``S_2 o P / (2 epsilon)``, ``P = rho o rho`` uses
(eq. 2.3.19).

Frame.  Section 3.7 gives ``Delta f_eta`` of eq. (2.2.15), an earth-frame
*acceleration* (``z2_dot = u + Delta f_eta``); eq. (2.2.6) instead has a
body-frame *force* on the left-hand side.  Both are supported through
``frame``; the default follows 3.7 (see docs/thesis-notes.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord
from shoal.blocks.ports import BlockInfo, Signals
from shoal.math.components import stack
from shoal.math.expr import Expression
from shoal.models import uncertainty as models_uncertainty

FloatArray = NDArray[np.float64]

UncertaintyFrame = Literal["earth_acceleration", "body_force"]

STATE_VARIABLES = ("x", "y", "psi", "u", "v", "r")


class UncertaintyModel(Protocol):
    """Protocol of an uncertainty model."""

    @property
    def frame(self) -> UncertaintyFrame:
        """Frame in which Delta f acts."""
        ...

    def value(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        """Delta f for states of shape (..., N, 3)."""
        ...

    def bound(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        """The bound rho >= |Delta f| (same shape)."""
        ...


def uncertainty_info(name: str, frame: UncertaintyFrame, parameters: tuple[str, ...], signals: Signals) -> BlockInfo:
    """The ports of an uncertainty block: the true state in; ``delta_f`` and its bound ``rho`` out, in ``frame``.

    ``"earth_acceleration"`` gives earth-frame accelerations (eq. 2.2.15), ``"body_force"``
    body-frame forces (eq. 2.2.6).
    """
    if frame == "body_force":
        outs = (signals.force("delta_f", "uncertainty (body force)"), signals.force("rho", "bound of |delta_f|"))
    else:
        outs = (
            signals.pose_accel("delta_f", "uncertainty (earth acceleration)"),
            signals.pose_accel("rho", "bound of |delta_f|"),
        )
    ins = (signals.pose("eta", "true pose"), signals.velocity("nu", "true body velocity"))
    return BlockInfo(name, "uncertainty", parameters=parameters, inputs=ins, outputs=outs, description=f"frame {frame}")


@dataclass(frozen=True)
class NoUncertainty:
    """Delta f = 0 (the nominal model)."""

    frame: UncertaintyFrame = "earth_acceleration"

    def block_info(self, signals: Signals) -> BlockInfo:
        """Ports of :func:`uncertainty_info` (``delta_f = rho = 0``)."""
        return uncertainty_info("NoUncertainty", self.frame, ("frame",), signals)

    def value(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        return np.zeros_like(eta)

    def bound(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        return np.zeros_like(eta)

    def kernel_record(self) -> KernelRecord:
        """Feature ``"uncertainty.none"``: values ``frame``, ``scale`` (0)."""
        return KernelRecord("NoUncertainty", "uncertainty.none", {"frame": self.frame, "scale": 0.0})


@dataclass(frozen=True)
class ThesisUncertainty:
    """The uncertainty of thesis 3.7: ``[psi sin psi, psi cos(psi^2), 0]``.

    Bound ``rho = [|psi|, |psi|, 0]`` (the inequalities printed below the
    definition in 3.7).  ``scale`` multiplies both (1 reproduces the thesis).
    """

    frame: UncertaintyFrame = "earth_acceleration"
    scale: float = 1.0

    def block_info(self, signals: Signals) -> BlockInfo:
        """Ports of :func:`uncertainty_info`."""
        return uncertainty_info("ThesisUncertainty", self.frame, ("frame", "scale"), signals)

    def value(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        psi = eta[..., 2]
        return stack(*models_uncertainty.thesis_value(self.scale, psi, np.sin(psi), np.cos(psi * psi)))

    def bound(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        return stack(*models_uncertainty.thesis_bound(self.scale, eta[..., 2]))

    def kernel_record(self) -> KernelRecord:
        """Feature ``"uncertainty.thesis"`` (:func:`shoal.models.uncertainty.thesis_value`): values ``frame``, ``scale``."""
        return KernelRecord("ThesisUncertainty", "uncertainty.thesis", {"frame": self.frame, "scale": float(self.scale)})


@dataclass(frozen=True)
class ExpressionUncertainty:
    """A user-defined uncertainty given as three expressions of the state.

    Parameters
    ----------
    components
        Three expressions in ``x, y, psi, u, v, r`` (earth positions, body velocities).
    bounds
        Three expressions for rho; must dominate ``|components|`` (checked by
        ``shoal check`` on random states).
    """

    components: tuple[Expression, Expression, Expression]
    bounds: tuple[Expression, Expression, Expression]
    frame: UncertaintyFrame = "earth_acceleration"

    def block_info(self, signals: Signals) -> BlockInfo:
        """Ports of :func:`uncertainty_info`."""
        return uncertainty_info("ExpressionUncertainty", self.frame, ("components", "bounds", "frame"), signals)

    @staticmethod
    def from_text(
        components: tuple[str, str, str] | list[str],
        bounds: tuple[str, str, str] | list[str],
        frame: UncertaintyFrame = "earth_acceleration",
    ) -> ExpressionUncertainty:
        """Parse the six expressions safely."""
        c = tuple(Expression(s, STATE_VARIABLES) for s in components)
        b = tuple(Expression(s, STATE_VARIABLES) for s in bounds)
        return ExpressionUncertainty(c, b, frame)  # type: ignore[arg-type]

    def _env(self, eta: FloatArray, nu: FloatArray) -> dict[str, FloatArray]:
        return {
            "x": eta[..., 0],
            "y": eta[..., 1],
            "psi": eta[..., 2],
            "u": nu[..., 0],
            "v": nu[..., 1],
            "r": nu[..., 2],
        }

    def value(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        env = self._env(eta, nu)
        return np.stack([c.evaluate(**env) for c in self.components], axis=-1)

    def bound(self, eta: FloatArray, nu: FloatArray) -> FloatArray:
        env = self._env(eta, nu)
        return np.stack([b.evaluate(**env) for b in self.bounds], axis=-1)
