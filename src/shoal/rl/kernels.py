"""The learning task's observation and reward, compiled: one call per env step for every environment.

:func:`observe_reward` fills the observation (B, N, obs_dim) and the reward (B, N) of a batch of
environments in one numba loop over (environments, agents), from the signals the step function
returned.  It computes what :meth:`shoal.rl.fleets.Fleets.observe_numpy` and
:meth:`~shoal.rl.fleets.Fleets.reward_numpy` compute (the numpy reference, equal to about 1e-12:
tested), item by item: the state or its estimate, the errors to the desired trajectory, the formation
error, the neighbours' (received) poses relative to the own one with their age, and the time; the
reward's formation error, effort, collision and divergence terms.  Non-finite numbers of the
observation become 0, as ``numpy.nan_to_num`` makes them.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from typing import Any

import numpy as np

from shoal.sim.engines.kernel_cache import drop_if_models_changed

__all__ = ["ITEMS", "earth_rate", "item_codes", "observe_reward"]

#: The observation items, by the code the kernel reads.
ITEMS = ("state", "estimate", "error", "formation_error", "neighbours", "time")
_STATE, _ESTIMATE, _ERROR, _FORMATION, _NEIGHBOURS, _TIME = range(len(ITEMS))

_BIG = float(np.finfo(np.float64).max)
_KERNEL: Callable[..., Any] | None = None
#: The environments' loop: ``range`` in Python, numba's ``prange`` once compiled (the environments on the cores).
_prange = range
_LOCK = threading.Lock()


def item_codes(items: list[str] | tuple[str, ...]) -> np.ndarray:
    """The kernel's codes of the observation ``items`` (names of :data:`ITEMS`)."""
    return np.array([ITEMS.index(i) for i in items], dtype=np.int64)


def _k_wrap(x: Any) -> Any:
    """An angle wrapped to [-pi, pi) (``shoal.rl.shared.wrap``: Python's float modulo)."""
    return (x + math.pi) % (2 * math.pi) - math.pi


def _k_put(obs: Any, b: Any, i: Any, col: Any, v: Any) -> None:
    """obs[b, i, col] = v, 0 where v is not finite (``numpy.nan_to_num``)."""
    obs[b, i, col] = v if math.isfinite(v) else 0.0


def _k_pose(obs: Any, b: Any, i: Any, col: Any, e: Any, nu: Any, d: Any, wrap: Any) -> None:
    """The pose ``e[b, i]`` (its heading wrapped with ``wrap``) and the velocity ``nu[b, i]`` at ``col``."""
    for m in range(d):
        v = e[b, i, m]
        _k_put(obs, b, i, col + m, _k_wrap(v) if wrap and m == 2 else v)
        _k_put(obs, b, i, col + d + m, nu[b, i, m])


def _k_error(obs: Any, b: Any, i: Any, col: Any, eta: Any, rate: Any, z1d: Any, z1d_dot: Any, d: Any, wrap: Any) -> None:
    """The error to the desired trajectory: pose (heading wrapped) and earth-frame rate (``rate``: :func:`earth_rate`)."""
    for m in range(d):
        v = eta[b, i, m] - z1d[b, i, m]
        _k_put(obs, b, i, col + m, _k_wrap(v) if wrap and m == 2 else v)
        _k_put(obs, b, i, col + d + m, rate[b, i, m] - z1d_dot[b, i, m])


def _k_neighbours(obs: Any, b: Any, i: Any, col: Any, eta: Any, nb: Any, held: Any, msg: Any, age: Any, d: Any,
                  wrap: Any) -> None:  # fmt: skip
    """Every in-neighbour's pose (its last received message where ``held[b] >= 0``) relative to the own, and its age."""
    h = held[b]
    for q in range(nb.shape[1]):
        j = nb[i, q]
        o = col + q * (d + 1)
        if j < 0:
            for m in range(d + 1):
                obs[b, i, o + m] = 0.0
            continue
        for m in range(d):
            v = (msg[h, i, q, m] if h >= 0 else eta[b, j, m]) - eta[b, i, m]
            _k_put(obs, b, i, o + m, _k_wrap(v) if wrap and m == 2 else v)
        _k_put(obs, b, i, o + d, age[h, i, q] if h >= 0 else 0.0)


def _k_nan_to_num(v: Any) -> Any:
    """``numpy.nan_to_num(v, nan=0.0)``: NaN -> 0, +-inf -> the largest finite number of its sign."""
    if math.isnan(v):
        return 0.0
    if math.isinf(v):
        return _BIG if v > 0 else -_BIG
    return v


def _k_reward(eta: Any, tau: Any, leader: Any, sigma: Any, radius: Any, w: Any, diverged: Any, b: Any, i: Any) -> Any:
    """The reward of agent i of environment b: - formation error - effort - collision - divergence, weighted by ``w``."""
    n, d = eta.shape[1], eta.shape[2]
    f0 = (eta[b, i, 0] - leader[b, 0]) - sigma[i, 0]
    f1 = (eta[b, i, 1] - leader[b, 1]) - sigma[i, 1]
    err = _k_nan_to_num(math.sqrt(f0 * f0 + f1 * f1))
    effort = 0.0
    for m in range(d):
        t = _k_nan_to_num(tau[b, i, m])
        effort += t * t
    hit = 0.0
    for j in range(n):
        if j != i:
            dx = eta[b, i, 0] - eta[b, j, 0]
            dy = eta[b, i, 1] - eta[b, j, 1]
            reach = radius[i] + radius[j]
            if dx * dx + dy * dy < reach * reach:
                hit = 1.0
    r = -w[0] * err - w[1] * effort
    r -= w[3] * hit
    r -= w[2] * (1.0 if diverged[b] else 0.0)
    return r


def _k_observe_reward(
    eta: Any, nu: Any, rate: Any, est_eta: Any, est_nu: Any, z1d: Any, z1d_dot: Any, tau: Any, leader: Any, sigma: Any,
    time: Any, items: Any, nb: Any, held: Any, msg: Any, age: Any, radius: Any, w: Any, diverged: Any, obs: Any,
    rew: Any,
) -> None:  # fmt: skip
    B, n, d = eta.shape
    wrap = d == 3
    for b in _prange(B):
        for i in range(n):
            col = 0
            for it in items:
                if it == _STATE or it == _ESTIMATE:
                    if it == _STATE:
                        _k_pose(obs, b, i, col, eta, nu, d, wrap)
                    else:
                        _k_pose(obs, b, i, col, est_eta, est_nu, d, wrap)
                    col += 2 * d
                elif it == _ERROR:
                    _k_error(obs, b, i, col, eta, rate, z1d, z1d_dot, d, wrap)
                    col += 2 * d
                elif it == _FORMATION:
                    for m in range(d):
                        v = (eta[b, i, m] - leader[b, m]) - sigma[i, m]
                        _k_put(obs, b, i, col + m, _k_wrap(v) if wrap and m == 2 else v)
                    col += d
                elif it == _NEIGHBOURS:
                    _k_neighbours(obs, b, i, col, eta, nb, held, msg, age, d, wrap)
                    col += nb.shape[1] * (d + 1)
                else:
                    _k_put(obs, b, i, col, time[b])
                    col += 1
            rew[b, i] = _k_reward(eta, tau, leader, sigma, radius, w, diverged, b, i)


def _build() -> Callable[..., Any]:
    global _KERNEL
    with _LOCK:
        if _KERNEL is None:
            import numba

            g = globals()
            drop_if_models_changed(_k_observe_reward)
            # plain njit helpers (LLVM inlines them): numba's IR inlining (inline="always") made the loop 2-3x slower
            for name in ("_k_wrap", "_k_put", "_k_nan_to_num", "_k_pose", "_k_error", "_k_neighbours", "_k_reward"):
                g[name] = numba.njit(cache=True)(g[name])
            g["_prange"] = numba.prange
            _KERNEL = numba.njit(cache=True, nogil=True, parallel=True)(g["_k_observe_reward"])
        return _KERNEL


def observe_reward(
    signals: dict[str, np.ndarray],
    estimate: tuple[np.ndarray, np.ndarray],
    sigma: np.ndarray,
    time: np.ndarray,
    items: np.ndarray,
    neighbours: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    radius: np.ndarray,
    weights: np.ndarray,
    diverged: np.ndarray,
    obs_dim: int,
) -> tuple[np.ndarray, np.ndarray]:
    """The observation (B, N, obs_dim) and reward (B, N) of every environment in one compiled call.

    ``signals``: ``eta``, ``nu``, ``z1d``, ``z1d_dot``, ``tau`` (B, N, DOF) and ``leader`` (B, DOF);
    ``estimate`` the navigation's (eta, nu) (the true ones without sensing); ``time`` (B,) the episode's
    fraction done; ``items`` :func:`item_codes`; ``neighbours`` (in-neighbours (N, K), the row of every
    environment's received messages or -1 (B,), messages (M, N, K, DOF), ages (M, N, K)); ``weights``
    (formation, effort, divergence, collision).
    """
    kernel = _build()
    B, n, _ = signals["eta"].shape
    obs = np.empty((B, n, obs_dim))
    rew = np.empty((B, n))
    nb, held, msg, age = neighbours
    eta, nu = signals["eta"], signals["nu"]
    rate = earth_rate(eta, nu) if _ERROR in items else nu
    kernel(eta, nu, rate, estimate[0], estimate[1], signals["z1d"], signals["z1d_dot"], signals["tau"],
           signals["leader"], sigma, time, items, nb, held, msg, age, radius, weights, diverged, obs, rew)  # fmt: skip
    return obs, rew


def earth_rate(eta: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """``eta_dot = R(psi) nu`` of 3-DOF vehicles (``nu`` itself otherwise), in numpy (the kernel reads it: the same
    numbers as the numpy reference's)."""
    if eta.shape[-1] != 3:
        return nu
    c, s = np.cos(eta[..., 2]), np.sin(eta[..., 2])
    out = np.empty_like(nu)
    out[..., 0] = c * nu[..., 0] - s * nu[..., 1]
    out[..., 1] = s * nu[..., 0] + c * nu[..., 1]
    out[..., 2] = nu[..., 2]
    return out
