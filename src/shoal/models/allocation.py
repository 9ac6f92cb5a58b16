"""Thruster allocation: the configuration matrix from the thruster poses and a box-constrained solve.

A thruster ``i`` at ``r_i`` (body frame, from the coordinate origin CO) pushing ``f_i`` newton
along the unit direction ``d_i`` exerts the generalized force ``f_i [d_i; r_i x d_i]``
(Fossen 2021, section 11.2.1), so ``tau = B u`` with the configuration matrix
``B = [d_1 ... d_m; r_1 x d_1 ... r_m x d_m]`` (6 x m).

:func:`allocate` maps a desired ``tau`` to thrusts ``u`` within ``lower <= u <= upper``:

- if the minimum-norm solution ``u = B^+ tau`` (the pseudo-inverse) is within the limits it is
  returned: it produces ``tau`` exactly and is the smallest such ``u``;
- otherwise the box-constrained least-squares problem ``min ||B u - tau||`` over the box is
  solved by bounded-variable least squares (Stark and Parker's BVLS, ``scipy.optimize.lsq_linear``),
  an exact active-set method: the returned residual is the optimal one, no gap, to the solver's
  tolerance; where several ``u`` give the optimal residual (a redundant set) BVLS returns one of them.

The effectiveness ``k_i`` (1 healthy, 0 excluded, between: de-rated by the isolated loss of
effectiveness) replaces ``B`` by ``B diag(k)``; thrusters whose output is known and not
commandable (a float, lock-in-place or hard-over fault once isolated) are given as ``fixed``:
their force is taken from ``tau`` and the others are allocated to the rest (reallocation).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord
from shoal.blocks.ports import STEP, BlockInfo, Port, Signals

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

__all__ = ["Allocation", "ThrusterAllocation", "allocate", "configuration_matrix", "saturation_fraction"]

#: Tolerance (N) under which a thrust counts as at its limit.
LIMIT_TOL = 1e-9


def configuration_matrix(positions: FloatArray, directions: FloatArray) -> FloatArray:
    """``B`` (6, m) from thruster positions ``r_i`` (m, 3) and directions ``d_i`` (m, 3; normalised here).

    Column ``i`` is ``[d_i; r_i x d_i]``.
    """
    r = np.asarray(positions, dtype=float).reshape(-1, 3)
    d = np.asarray(directions, dtype=float).reshape(-1, 3)
    if r.shape != d.shape:
        raise ValueError(f"positions {r.shape} and directions {d.shape} must have the same shape (m, 3)")
    norm = np.linalg.norm(d, axis=1)
    if np.any(norm <= 0):
        raise ValueError("every thruster direction must be a nonzero vector")
    d = d / norm[:, None]
    return np.vstack([d.T, np.cross(r, d).T])


@dataclass(frozen=True)
class Allocation:
    """The result of :func:`allocate`.

    Attributes
    ----------
    u
        Thruster commands (m,) (a fixed thruster: its known output).
    achieved
        ``B diag(k) u``: the generalized force the commands produce (6,).
    residual
        ``tau - achieved`` (6,): zero where ``tau`` is feasible.
    saturated
        (m,) True where a commandable thruster is at a limit.
    method
        ``"pseudo-inverse"`` (within the limits) or ``"bvls"`` (the box-constrained solve).
    """

    u: FloatArray
    achieved: FloatArray
    residual: FloatArray
    saturated: BoolArray
    method: str

    @property
    def residual_norm(self) -> float:
        """``||tau - B u||``."""
        return float(np.linalg.norm(self.residual))


def allocate(
    b: FloatArray,
    tau: FloatArray,
    lower: FloatArray,
    upper: FloatArray,
    effectiveness: FloatArray | None = None,
    fixed: Mapping[int, float] | None = None,
    dof_weights: FloatArray | None = None,
    pinv: FloatArray | None = None,
) -> Allocation:
    """Thrusts ``u`` within ``[lower, upper]`` that produce ``tau`` (6,), or the least-squares closest.

    Parameters
    ----------
    b
        The configuration matrix (6, m) (:func:`configuration_matrix`).
    tau
        The desired generalized force (6,); rows of uncontrolled DOF may be given as they are.
    lower, upper
        Thrust limits (m,), ``lower <= upper``.
    effectiveness
        (m,) factor of each thruster's output as the allocation knows it (1 healthy; 0 excluded).
    fixed
        ``{thruster: output}`` of thrusters whose output is known and not commandable.
    dof_weights
        (6,) positive weights ``w`` of the residual's components in the saturated solve,
        ``min sum_j w_j (tau - B u)_j^2`` (default 1: newton and newton metre alike); a
        feasible ``tau`` is produced exactly whatever the weights.
    pinv
        The pseudo-inverse of the free thrusters' columns (:func:`free_pseudo_inverse` of the same
        ``b``, ``effectiveness`` and ``fixed``), where a caller keeps it between calls; None: computed here.
    """
    b = np.asarray(b, dtype=float)
    m = b.shape[1]
    k = np.ones(m) if effectiveness is None else np.asarray(effectiveness, dtype=float)
    lo, hi = np.asarray(lower, dtype=float).copy(), np.asarray(upper, dtype=float).copy()
    be = b * k[None, :]
    free = _free(k, fixed)
    u = np.zeros(m)
    for j, val in (fixed or {}).items():
        u[j] = float(val)
    target = np.asarray(tau, dtype=float) - be[:, ~free] @ u[~free]
    bf = be[:, free]
    uf, method = np.zeros(int(free.sum())), "pseudo-inverse"
    if bf.shape[1]:
        uf = (np.linalg.pinv(bf) if pinv is None else pinv) @ target
        if np.any(uf < lo[free] - LIMIT_TOL) or np.any(uf > hi[free] + LIMIT_TOL):
            method = "bvls"
            sw = np.ones(b.shape[0]) if dof_weights is None else np.sqrt(np.asarray(dof_weights, dtype=float))
            uf = _bvls(sw[:, None] * bf, sw * target, lo[free], hi[free])
        uf = np.clip(uf, lo[free], hi[free])
    u[free] = uf
    achieved = be @ u
    sat = free & ((u <= lo + LIMIT_TOL) | (u >= hi - LIMIT_TOL)) & (hi > lo)
    return Allocation(u, achieved, np.asarray(tau, dtype=float) - achieved, sat, method)


def free_pseudo_inverse(
    b: FloatArray, effectiveness: FloatArray | None = None, fixed: Mapping[int, float] | None = None
) -> FloatArray:
    """The pseudo-inverse :func:`allocate` computes of the free thrusters' columns of ``B diag(effectiveness)`` (the
    thrusters neither ``fixed`` nor of effectiveness 0): the same numbers, to keep between calls of one knowledge."""
    b = np.asarray(b, dtype=float)
    k = np.ones(b.shape[1]) if effectiveness is None else np.asarray(effectiveness, dtype=float)
    return np.asarray(np.linalg.pinv((b * k[None, :])[:, _free(k, fixed)]), dtype=float)


def _free(k: FloatArray, fixed: Mapping[int, float] | None) -> BoolArray:
    """The thrusters the allocation commands: neither ``fixed`` nor of effectiveness 0."""
    free = k > 0
    for j in fixed or {}:
        free[j] = False
    return free


def _bvls(a: FloatArray, y: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """``argmin ||a u - y||`` over ``lo <= u <= hi`` (BVLS; equal bounds pinned beforehand)."""
    from scipy.optimize import lsq_linear  # imported here: scipy.optimize costs every command's start-up

    pinned = hi - lo <= 0
    u = lo.copy()
    if np.all(pinned):
        return u
    rhs = y - a[:, pinned] @ lo[pinned]
    res = lsq_linear(a[:, ~pinned], rhs, bounds=(lo[~pinned], hi[~pinned]), method="bvls", tol=1e-12)
    u[~pinned] = res.x
    return u


def saturation_fraction(commands: FloatArray, lower: FloatArray, upper: FloatArray, tol: float = 1e-6) -> FloatArray:
    """Fraction of the samples (K, m) at which each actuator is at (or beyond) a limit, (m,).

    ``tol`` is relative to the actuator's range ``upper - lower``.
    """
    c = np.asarray(commands, dtype=float)
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    if c.ndim != 2 or c.shape[0] == 0:
        raise ValueError(f"commands must be (samples, actuators) with at least one sample, got {c.shape}")
    band = tol * (hi - lo)
    at = (c <= lo + band) | (c >= hi - band)
    return np.asarray(at.mean(axis=0), dtype=float)


@dataclass(frozen=True)
class ThrusterAllocation:
    """The allocation block: desired generalized force in, thrust commands and the residual out, once per step.

    ``effectiveness`` and ``fixed`` (what the diagnosis has isolated) are inputs of each call, so a
    reallocation needs no new block.
    """

    b: FloatArray
    lower: FloatArray
    upper: FloatArray
    dof_weights: FloatArray | None = None

    def __call__(
        self, tau: FloatArray, effectiveness: FloatArray | None = None, fixed: Mapping[int, float] | None = None
    ) -> Allocation:
        """:func:`allocate` with this block's matrix, limits and weights."""
        return allocate(self.b, tau, self.lower, self.upper, effectiveness, fixed, self.dof_weights)

    def block_info(self, signals: Signals) -> BlockInfo:
        """Ports: ``tau_d`` (the controller's body force), the isolated ``effectiveness`` (optional) in;
        ``u_cmd`` (m,) and ``residual`` (the force it could not produce) out."""
        m = int(np.asarray(self.b).shape[1])
        return BlockInfo(
            "ThrusterAllocation",
            "actuators",
            parameters=("b", "lower", "upper", "dof_weights"),
            inputs=(
                signals.force("tau_d", "desired body force"),
                Port("effectiveness", (m,), ("1",), optional=True, description="isolated effectiveness (1: healthy)"),
            ),
            outputs=(Port("u_cmd", (m,), ("N",), description="thrust commands"), signals.force("residual", "tau_d - B u")),
            period=STEP,
            features=frozenset({"allocation.bvls"}),
            description=f"{m} thrusters: pseudo-inverse within the limits, else bounded-variable least squares",
        )

    def kernel_record(self) -> KernelRecord:
        """Feature ``"allocation.bvls"``: values ``b`` (6, m), ``lower``, ``upper`` (m,), ``dof_weights`` (6,) or None."""
        return KernelRecord(
            "ThrusterAllocation",
            "allocation.bvls",
            {"b": np.asarray(self.b, dtype=float), "lower": np.asarray(self.lower, dtype=float),
             "upper": np.asarray(self.upper, dtype=float), "dof_weights": self.dof_weights},
        )  # fmt: skip
