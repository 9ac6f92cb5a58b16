"""Virtual-leader reference trajectories ``eta_ref(t) = [x0(t), y0(t), psi0(t)]``.

Each component is a safe expression of ``t`` (see :mod:`shoal.math.expr`);
velocity and acceleration are exact (jets), so the DSC law receives the
true first and second derivatives of the reference.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shoal.blocks.ports import BlockInfo, Signals
from shoal.math.expr import Expression

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class LeaderSamples:
    """Leader position, velocity and acceleration at a set of times, each (T, 3)."""

    t: FloatArray
    p: FloatArray
    v: FloatArray
    a: FloatArray


@dataclass(frozen=True)
class Reference:
    """A virtual leader moving along ``[x(t), y(t), psi(t)]``.

    Examples
    --------
    >>> ref = Reference.from_text("15*sin(t/8)", "t/3", "pi/6")
    >>> s = ref.sample([0.0])
    >>> [round(float(x), 4) for x in s.v[0]]
    [1.875, 0.3333, 0.0]
    """

    x: Expression
    y: Expression
    psi: Expression

    def block_info(self, signals: Signals) -> BlockInfo:
        """The leader block (shared by every agent): no inputs; position ``p``, velocity ``v``, acceleration ``a`` out."""
        return BlockInfo(
            "Reference",
            "reference",
            parameters=("x", "y", "psi"),
            outputs=(
                signals.pose("p", "leader position"),
                signals.pose_rate("v", "leader velocity"),
                signals.pose_accel("a", "leader acceleration"),
            ),
            description="virtual leader [" + ", ".join(c.text for c in (self.x, self.y, self.psi)) + "]",
        )

    @staticmethod
    def from_text(x: str, y: str, psi: str) -> Reference:
        """Parse the three component expressions."""
        return Reference(Expression(str(x)), Expression(str(y)), Expression(str(psi)))

    @property
    def texts(self) -> tuple[str, str, str]:
        """The three expressions as written."""
        return (self.x.text, self.y.text, self.psi.text)

    def sample(self, t: ArrayLike) -> LeaderSamples:
        """Evaluate position, velocity and acceleration at times ``t``."""
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        jets = [c.jet(tt) for c in (self.x, self.y, self.psi)]
        p = np.stack([j.v for j in jets], axis=-1)
        v = np.stack([j.d1 for j in jets], axis=-1)
        a = np.stack([j.d2 for j in jets], axis=-1)
        return LeaderSamples(tt, p, v, a)
