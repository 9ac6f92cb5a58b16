"""Planar rotation R(psi) between the body frame {B} and the earth frame {U}.

Thesis eq. (2.2.8): ``eta_dot = R(psi) nu`` with

    R(psi) = [[cos psi, -sin psi, 0],
              [sin psi,  cos psi, 0],
              [0,        0,       1]].

All functions broadcast over leading dimensions: ``psi`` of shape ``(...)``
gives matrices of shape ``(..., 3, 3)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def rotation(psi: ArrayLike) -> FloatArray:
    """Return R(psi) of eq. (2.2.8), shape ``psi.shape + (3, 3)``."""
    p = np.asarray(psi, dtype=float)
    c, s = np.cos(p), np.sin(p)
    out = np.zeros((*p.shape, 3, 3))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    out[..., 2, 2] = 1.0
    return out


def rotation_dot(psi: ArrayLike, r: ArrayLike) -> FloatArray:
    """Return dR/dt = r * dR/dpsi for yaw rate ``r`` (rad/s)."""
    p = np.asarray(psi, dtype=float)
    rr = np.asarray(r, dtype=float)
    c, s = np.cos(p), np.sin(p)
    out = np.zeros((*np.broadcast(p, rr).shape, 3, 3))
    out[..., 0, 0] = -s * rr
    out[..., 0, 1] = -c * rr
    out[..., 1, 0] = c * rr
    out[..., 1, 1] = -s * rr
    return out


def body_to_earth(psi: FloatArray, vec: FloatArray) -> FloatArray:
    """Rotate body-frame 3-vectors ``vec[..., 3]`` into the earth frame (R vec)."""
    c, s = np.cos(psi), np.sin(psi)
    out = np.empty_like(vec)
    out[..., 0] = c * vec[..., 0] - s * vec[..., 1]
    out[..., 1] = s * vec[..., 0] + c * vec[..., 1]
    out[..., 2] = vec[..., 2]
    return out


def earth_to_body(psi: FloatArray, vec: FloatArray) -> FloatArray:
    """Rotate earth-frame 3-vectors into the body frame (R^T vec)."""
    c, s = np.cos(psi), np.sin(psi)
    out = np.empty_like(vec)
    out[..., 0] = c * vec[..., 0] + s * vec[..., 1]
    out[..., 1] = -s * vec[..., 0] + c * vec[..., 1]
    out[..., 2] = vec[..., 2]
    return out


def wrap_angle(angle: ArrayLike) -> FloatArray:
    """Wrap angles to the interval [-pi, pi)."""
    a = np.asarray(angle, dtype=float)
    return (a + np.pi) % (2.0 * np.pi) - np.pi
