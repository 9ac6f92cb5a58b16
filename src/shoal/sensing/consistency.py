"""The navigation filter's consistency on a run: NEES of each agent's estimate against the truth.

The normalised estimation error squared ``e^T P^-1 e`` of a consistent filter is chi-square
distributed with as many degrees of freedom as the filter estimates states (Bar-Shalom, Li &
Kirubarajan, "Estimation with Applications to Tracking and Navigation", 2001, sec. 5.4).
The states counted are those with a positive variance: a bias the sensor does not have (no
walk, known start) is not estimated.

:func:`probe` wraps a run's sensors and filter in objects that keep, at every step, the
truth the sensors saw (pose, velocity and the biases of this step's measurements) and the
filter's posterior; they implement the engines' protocols (``SensorsLike``,
``EstimatorLike``), so the numpy engine runs them in place of the originals (the compiled
kernel runs its own tables and is not probed).  :func:`nees` turns the trace into the NEES
per step and agent, :func:`band_fraction` into the share of steps inside the two-sided 95 %
band of that dimension.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.models.navigation import wrap

FloatArray = NDArray[np.float64]


@dataclass
class Trace:
    """What a probed run saw: truth (K, N, 8) and the filter's posterior ``x`` (K, N, 8) and ``P`` (K, N, 8, 8)."""

    truth: list[FloatArray] = field(default_factory=list)
    x: list[FloatArray] = field(default_factory=list)
    P: list[FloatArray] = field(default_factory=list)
    #: per step (N, 2): a fix arrived, the DVL measured
    arrived: list[NDArray[np.bool_]] = field(default_factory=list)


@dataclass(frozen=True)
class _ProbedSensors:
    inner: Any
    trace: Trace

    def block_info(self, signals: Any) -> Any:
        return self.inner.block_info(signals)

    def draw(self, seed: int, n_steps: int, n_agents: int) -> Any:
        return self.inner.draw(seed, n_steps, n_agents)

    def init(self, n_agents: int) -> Any:
        return self.inner.init(n_agents)

    def sense(self, state: Any, draws: Any, k: int, dt: float, eta: FloatArray, nu: FloatArray) -> Any:
        biases = np.stack([np.asarray(state.heading_bias, dtype=float), np.asarray(state.rate_bias, dtype=float)], axis=1)
        self.trace.truth.append(np.concatenate([eta, nu, biases], axis=1))
        new_state, meas = self.inner.sense(state, draws, k, dt, eta, nu)
        self.trace.arrived.append(np.stack([meas.position_valid, meas.velocity_valid], axis=1))
        return new_state, meas

    def velocity_sigma(self) -> FloatArray:
        out: FloatArray = self.inner.velocity_sigma()
        return out


@dataclass(frozen=True)
class _ProbedFilter:
    inner: Any
    trace: Trace

    def block_info(self, signals: Any) -> Any:
        return self.inner.block_info(signals)

    def init(self, x0: FloatArray, sigma0: FloatArray) -> tuple[FloatArray, FloatArray]:
        out: tuple[FloatArray, FloatArray] = self.inner.init(x0, sigma0)
        return out

    def step(self, x: FloatArray, P: FloatArray, measurement: Any, dt: float, accel: FloatArray | None = None) -> Any:
        x1, P1, diag = self.inner.step(x, P, measurement, dt, accel)
        self.trace.x.append(np.array(x1))
        self.trace.P.append(np.array(P1))
        return x1, P1, diag


def probe(problem: Any) -> tuple[Any, Trace]:
    """``problem`` with its sensors and filter probed (numpy engine), and the trace they fill while it runs."""
    onboard = problem.onboard
    if onboard is None or onboard.sensing is None:
        raise ValueError("the problem has no sensors to probe ([sensing] enabled = true)")
    trace = Trace()
    sens = onboard.sensing
    probed = dataclasses.replace(sens, suite=_ProbedSensors(sens.suite, trace), ekf=_ProbedFilter(sens.ekf, trace))
    return dataclasses.replace(problem, onboard=dataclasses.replace(onboard, sensing=probed)), trace


def nees(trace: Trace) -> tuple[FloatArray, int]:
    """The NEES (K, N) of every step and agent, and its dimension (the states of positive variance at the last step)."""
    truth = np.asarray(trace.truth)
    x = np.asarray(trace.x)
    P = np.asarray(trace.P)
    e = x - truth
    e[..., 2] = wrap(e[..., 2])
    keep = np.diagonal(P[-1], axis1=-2, axis2=-1).min(axis=0) > 0.0
    e = e[..., keep]
    Pk = P[..., keep][..., keep, :]
    y = np.linalg.solve(Pk, e[..., None])[..., 0]
    return np.einsum("kni,kni->kn", e, y), int(keep.sum())


def band_fraction(values: FloatArray, dim: int, level: float = 0.95) -> float:
    """The share of ``values`` inside the two-sided ``level`` band of a chi-square of ``dim`` degrees of freedom."""
    from shoal.math import chi2  # scipy.stats.chi2's numbers without importing scipy.stats (~0.6 s)

    lo, hi = chi2.band(level, dim)
    v = np.asarray(values)
    return float(np.mean((v >= lo) & (v <= hi)))


def rms_estimation_error(result: Any) -> FloatArray:
    """RMS over time of the navigation estimate's error against the truth, per agent and pose / velocity component
    (N, 6: x, y, psi, u, v, r; the heading's wrapped), from a run's recorded ``Result.navigation``."""
    nav = result.navigation
    if nav is None:
        raise ValueError("the run recorded no navigation estimate ([sensing] enabled = true)")
    d = result.eta.shape[-1]
    e = nav["mean"][..., : 2 * d] - np.concatenate([result.eta, result.nu], axis=-1)
    e[..., 2] = wrap(e[..., 2])
    out: FloatArray = np.sqrt(np.mean(e[1:] ** 2, axis=0))
    return out


def nees_consistency(result: Any, dim: int | None = None, level: float = 0.95) -> FloatArray:
    """Per agent (N,), the share of a run's recorded samples whose NEES lies in the two-sided ``level`` chi-square band
    of ``dim`` degrees of freedom (default: the states of positive variance at the last sample)."""
    nav = result.navigation
    if nav is None:
        raise ValueError("the run recorded no navigation estimate ([sensing] enabled = true)")
    if dim is None:
        dim = int((nav["std"][-1] > 0.0).sum(axis=-1).max())
    return np.array([band_fraction(nav["nees"][1:, i], dim, level) for i in range(nav["nees"].shape[1])])
