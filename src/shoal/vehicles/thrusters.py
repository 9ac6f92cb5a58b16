"""Fully actuated thruster vehicles: a 6-DOF hull and a set of thrusters given by their poses.

A vehicle file of ``kind = "thrusters"`` gives the hull explicitly (mass, inertia, centres of
gravity and buoyancy, added mass, linear and quadratic damping: Fossen's 6-DOF model of
:mod:`shoal.models.fossen6` without the cross-flow and lift terms of a slender hull) and the
thrusters as an array of tables, each a pose and a thrust curve::

    [[vehicle.NAME.thruster]]
    position = [0.156, 0.111, 0.085]     # r_i in the body frame (m, from CO)
    direction = [0.707, -0.707, 0.0]     # d_i (normalised)
    min_thrust = -40.0                   # N (<= 0; 0 for a one-way thruster)
    max_thrust = 50.0                    # N (> 0)
    time_constant = 0.1                  # s, first-order response (0: none)
    rate_limit = 500.0                   # N/s, on the commanded thrust

The configuration matrix ``B = [d_i; r_i x d_i]`` is built from the poses
(:func:`shoal.models.allocation.configuration_matrix`); the file is refused in one line naming
the key when ``B`` cannot produce every direction of ``controlled_dof`` (default all six: its rank,
and within the limits both signs of each alone), when a limit has the wrong sign, when the mass
matrix is not positive definite or when the vehicle is unstable at rest.  The bundled
``thrusters_example.toml`` is a generic example, not a real craft.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import PlantSpec, evaluate_plant
from shoal.errors import ModelError
from shoal.models import fossen6 as f6
from shoal.models.allocation import configuration_matrix
from shoal.vehicles.six_dof import _check_mass, _Reader, _skew, mat6

FloatArray = NDArray[np.float64]

__all__ = [
    "DOF_NAMES",
    "Thruster",
    "ThrusterVehicle",
    "bundled_thruster_vehicles",
    "example_thruster_vehicle",
    "get_thruster_vehicle",
    "is_thruster_file",
    "pure_capacity",
    "thruster_vehicle_from_mapping",
    "thruster_vehicles_from_file",
]

#: The names of the 6 DOF, in the order of ``tau``.
DOF_NAMES = ("surge", "sway", "heave", "roll", "pitch", "yaw")

_EXAMPLE = "thrusters_example.toml"


@dataclass(frozen=True)
class Thruster:
    """One thruster: its pose in the body frame and its thrust curve.

    Attributes
    ----------
    position, direction
        ``r_i`` (m, from CO) and the unit direction ``d_i`` (3,).
    min_thrust, max_thrust
        Thrust limits (N), ``min_thrust <= 0 < max_thrust``.
    time_constant
        First-order time constant (s) of the delivered thrust (0: it follows at once).
    rate_limit
        Largest rate of the commanded thrust (N/s; ``inf``: none).
    """

    position: FloatArray
    direction: FloatArray
    min_thrust: float
    max_thrust: float
    time_constant: float
    rate_limit: float


@dataclass(frozen=True)
class ThrusterVehicle:
    """A thruster-driven 6-DOF vehicle: hull, thrusters, configuration matrix and the DOF it controls."""

    name: str
    description: str
    provenance: str
    hull: f6.Hull6
    mass: float
    thrusters: tuple[Thruster, ...]
    controlled_dof: tuple[int, ...]
    length_m: float | None = None
    length_provenance: str = ""

    @property
    def n_thrusters(self) -> int:
        """Number of thrusters m."""
        return len(self.thrusters)

    @property
    def b(self) -> FloatArray:
        """The configuration matrix (6, m)."""
        return configuration_matrix(
            np.array([t.position for t in self.thrusters]), np.array([t.direction for t in self.thrusters])
        )

    @property
    def lower(self) -> FloatArray:
        """Lower thrust limits (m,)."""
        return np.array([t.min_thrust for t in self.thrusters])

    @property
    def upper(self) -> FloatArray:
        """Upper thrust limits (m,)."""
        return np.array([t.max_thrust for t in self.thrusters])

    @property
    def time_constants(self) -> FloatArray:
        """First-order time constants (m,)."""
        return np.array([t.time_constant for t in self.thrusters])

    @property
    def rate_limits(self) -> FloatArray:
        """Rate limits (m,) (N/s)."""
        return np.array([t.rate_limit for t in self.thrusters])

    def plant_spec(self) -> PlantSpec:
        """The hull as a 6-DOF :class:`PlantSpec` driven by a generalized force (heading: yaw)."""
        return PlantSpec(f6.hull_derivatives, self.hull, dof=f6.DOF, heading=5)

    def derivatives(self, eta: FloatArray, nu: FloatArray, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(eta_dot, nu_dot)`` of every agent, (N, 6) each."""
        return evaluate_plant(self.plant_spec(), eta, nu, tau)


# ---------------------------------------------------------------- reading a file
def _thruster(rd: _Reader) -> Thruster:
    pos, d = rd.vector("position", 3), rd.vector("direction", 3)
    norm = float(np.linalg.norm(d))
    if not norm > 1e-9:
        raise rd.fail("direction", "must be a nonzero vector (the thrust's line of action)")
    lo, hi = rd.number("min_thrust"), rd.number("max_thrust")
    if not hi > 0:
        raise rd.fail("max_thrust", f"must be positive (the thrust along direction), got {hi:g}; reverse direction instead")
    if not lo <= 0:
        raise rd.fail("min_thrust", f"must be zero or negative (reverse thrust), got {lo:g}")
    tc = rd.number("time_constant", nonnegative=True) if "time_constant" in rd.table else 0.0
    rate = rd.number("rate_limit", positive=True) if "rate_limit" in rd.table else math.inf
    return Thruster(pos, d / norm, lo, hi, tc, rate)


def _thrusters(name: str, entry: Mapping[str, Any]) -> tuple[Thruster, ...]:
    items = entry.get("thruster")
    if not isinstance(items, list) or not items or not all(isinstance(t, Mapping) for t in items):
        raise ModelError(f"vehicle {name!r}: thruster is missing: give one [[vehicle.{name}.thruster]] table per thruster")
    return tuple(_thruster(_Reader(name, t, f"thruster[{i}].")) for i, t in enumerate(items))


def _controlled(rd: _Reader) -> tuple[int, ...]:
    v = rd.table.get("controlled_dof", list(DOF_NAMES))
    if not isinstance(v, list) or not v or any(x not in DOF_NAMES for x in v) or len(set(v)) != len(v):
        raise rd.fail("controlled_dof", f"must be a list of distinct names among {', '.join(DOF_NAMES)}, got {v!r}")
    return tuple(sorted(DOF_NAMES.index(x) for x in v))


def _check_rank(rd: _Reader, b: FloatArray, dof: tuple[int, ...]) -> None:
    rows = b[list(dof), :]
    rank = int(np.linalg.matrix_rank(rows, tol=1e-9 * max(1.0, float(np.abs(rows).max()))))
    if rank < len(dof):
        # name a direction the thrusters cannot produce: a left null vector of B's controlled rows
        _, _, vt = np.linalg.svd(rows.T)
        w = vt[-1]
        lost = ", ".join(f"{w[i]:+.2f} {DOF_NAMES[d]}" for i, d in enumerate(dof) if abs(w[i]) > 1e-6)
        raise rd.fail(
            "thruster",
            f"poses give a configuration matrix of rank {rank} over controlled_dof ({len(dof)} DOF): no thrust produces "
            f"the direction ({lost}); add or turn thrusters, or drop that DOF from controlled_dof",
        )


def pure_capacity(b: FloatArray, lower: FloatArray, upper: FloatArray, dof: tuple[int, ...]) -> FloatArray:
    """The largest pure force or moment along ``+e_i`` and ``-e_i`` of each controlled DOF (2, k).

    Row 0: ``max (B u)_i``, row 1: ``max -(B u)_i``, over ``lower <= u <= upper`` with the other
    controlled components of ``B u`` zero (a linear programme each).  All positive means the
    attainable set holds the origin in its interior: every direction can be produced.
    """
    from scipy.optimize import linprog

    rows = b[list(dof), :]
    bounds = list(zip(lower.tolist(), upper.tolist(), strict=True))
    out = np.zeros((2, len(dof)))
    for i in range(len(dof)):
        others = np.delete(rows, i, axis=0)
        for k, sign in enumerate((1.0, -1.0)):
            res = linprog(-sign * rows[i], A_eq=others if len(others) else None,
                          b_eq=np.zeros(len(others)) if len(others) else None, bounds=bounds, method="highs")  # fmt: skip
            out[k, i] = -float(res.fun) if res.status == 0 else 0.0
    return out


def _check_capacity(rd: _Reader, b: FloatArray, lo: FloatArray, hi: FloatArray, dof: tuple[int, ...]) -> None:
    cap = pure_capacity(b, lo, hi, dof)
    scale = 1e-9 * max(1.0, float(np.abs(b).max() * np.abs(np.concatenate([lo, hi])).max()))
    for k, sign in enumerate("+-"):
        for i, d in enumerate(dof):
            if not cap[k, i] > scale:
                raise rd.fail(
                    "thruster",
                    f"limits and directions cannot produce {sign}{DOF_NAMES[d]} alone (the largest is {cap[k, i]:.3g}): "
                    "allow reverse thrust (min_thrust < 0), add or turn a thruster, or drop it from controlled_dof",
                )


def _rigid_body(rd: _Reader) -> tuple[float, FloatArray, FloatArray]:
    m = rd.number("mass", positive=True)
    inertia = rd.vector("inertia", 3)
    if np.any(inertia <= 0):
        raise rd.fail("inertia", f"must be three positive moments (Ix, Iy, Iz) about CG, got {inertia.tolist()}")
    rg = rd.vector("cg", 3)
    h = np.eye(6)
    h[0:3, 3:6] = _skew(rg).T
    mrb = h.T @ np.diag([m, m, m, *inertia]) @ h
    return m, mrb, rg


def _thruster_hull(rd: _Reader) -> tuple[f6.Hull6, float]:
    m, mrb, rg = _rigid_body(rd)
    ma = np.diag(rd.vector("added_mass", 6))
    mm = _check_mass(rd, mrb, ma)
    g, rho = rd.number("gravity", positive=True), rd.number("rho", positive=True)
    w = m * g
    buoy = rd.number("buoyancy", positive=True) if "buoyancy" in rd.table else w
    rb = rd.vector("cb", 3)
    if not rg[2] - rb[2] > 0 and rd.table.get("unstable_at_rest") is not True:
        raise rd.fail("cg", f"is not below the centre of buoyancy cb (z_g - z_b = {rg[2] - rb[2]:g} m): unstable in roll "
                      "and pitch at rest; lower cg, or set unstable_at_rest = true if intended")  # fmt: skip
    lin, quad = rd.vector("linear_damping", 6), rd.vector("quadratic_damping", 6)
    for key, arr in (("linear_damping", lin), ("quadratic_damping", quad)):
        if np.any(arr < 0):
            raise rd.fail(key, f"must be zero or positive (dissipative), got {arr.tolist()}")
    z = 0.0
    hull = f6.Hull6(
        M=mat6(mm), Minv=mat6(np.linalg.inv(mm)), MRB=mat6(0.5 * (mrb + mrb.T)), MA=mat6(ma), ca_mask=mat6(np.ones((6, 6))),
        d0=float(lin[0]), d1=float(lin[1]), d2=float(lin[2]), d3=float(lin[3]), d4=float(lin[4]), d5=float(lin[5]), fade=z,
        q0=float(quad[0]), q1=float(quad[1]), q2=float(quad[2]), q3=float(quad[3]), q4=float(quad[4]), q5=float(quad[5]),
        W=w, B=buoy, xg=float(rg[0]), yg=float(rg[1]), zg=float(rg[2]), xb=float(rb[0]), yb=float(rb[1]), zb=float(rb[2]),
        rho=rho, cf_len=1.0, cf_draft=z, cf_cd=z, ld_span=1.0, ld_area=z, ld_cd0=z, vc=z, beta_c=z,
    )  # fmt: skip
    return hull, m


def thruster_vehicle_from_mapping(name: str, entry: Mapping[str, Any]) -> ThrusterVehicle:
    """Build and check a thruster vehicle from its table (``kind = "thrusters"``); a :class:`ModelError` names the key."""
    if entry.get("kind") != "thrusters":
        raise ModelError(f"vehicle {name!r}: kind must be 'thrusters' for a thruster vehicle, got {entry.get('kind')!r}")
    rd = _Reader(name, entry)
    hull, m = _thruster_hull(rd)
    thrusters = _thrusters(name, entry)
    dof = _controlled(rd)
    b = configuration_matrix(np.array([t.position for t in thrusters]), np.array([t.direction for t in thrusters]))
    _check_rank(rd, b, dof)
    _check_capacity(rd, b, np.array([t.min_thrust for t in thrusters]), np.array([t.max_thrust for t in thrusters]), dof)
    prov = " ".join(str(entry.get("provenance", "")).split())
    length = entry.get("length_m")
    if length is not None and (
        isinstance(length, bool) or not isinstance(length, (int, float)) or not math.isfinite(length) or not length > 0
    ):
        raise ModelError(f"vehicle {name!r}: length_m must be a length > 0 (m), got {length!r}")
    why = " ".join(str(entry.get("length_provenance", "")).split())
    return ThrusterVehicle(name, str(entry.get("description", "")), prov, hull, m, thrusters, dof,
                           None if length is None else float(length), why)  # fmt: skip


def _vehicles(text: str, where: str) -> dict[str, ThrusterVehicle]:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ModelError(f"cannot read vehicle file {where!r}: {exc}") from None
    tables = data.get("vehicle")
    if not isinstance(tables, dict) or not tables:
        raise ModelError(f"vehicle file {where!r} has no [vehicle.NAME] table")
    return {name: thruster_vehicle_from_mapping(name, entry) for name, entry in tables.items()}


def thruster_vehicles_from_file(path: str | Path) -> dict[str, ThrusterVehicle]:
    """The thruster vehicles of a file (``[vehicle.NAME]`` tables of ``kind = "thrusters"``), each checked."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ModelError(f"cannot read vehicle file {str(path)!r}: {exc}") from None
    return _vehicles(text, str(path))


def example_thruster_vehicle() -> ThrusterVehicle:
    """The bundled generic 8-thruster vectored example (``thrusters_example.toml``; not a real craft)."""
    text = resources.files("shoal.vehicles").joinpath(_EXAMPLE).read_text(encoding="utf-8")
    return next(iter(_vehicles(text, _EXAMPLE).values()))


def is_thruster_file(path: str | Path) -> bool:
    """Whether a vehicle file holds a ``kind = "thrusters"`` table (False if it cannot be read: the reader says why)."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError):
        return False
    tables = data.get("vehicle")
    return isinstance(tables, dict) and any(isinstance(t, Mapping) and t.get("kind") == "thrusters" for t in tables.values())


_BUNDLED = "thruster_vehicles.toml"


def bundled_thruster_vehicles() -> dict[str, ThrusterVehicle]:
    """The bundled thruster vehicles by name: the generic example ``vectored8`` and those with published
    parameters (``thruster_vehicles.toml``: ``bluerov2_heavy``), each checked as a vehicle file is."""
    out = {v.name: v for v in (example_thruster_vehicle(),)}
    text = resources.files("shoal.vehicles").joinpath(_BUNDLED).read_text(encoding="utf-8")
    out.update(_vehicles(text, _BUNDLED))
    return out


def get_thruster_vehicle(name: str) -> ThrusterVehicle:
    """A bundled thruster vehicle by name (:func:`bundled_thruster_vehicles`); a :class:`ModelError` lists the names."""
    vehicles = bundled_thruster_vehicles()
    if name not in vehicles:
        raise ModelError(f"unknown thruster vehicle {name!r}; the bundled ones are {', '.join(sorted(vehicles))}")
    return vehicles[name]
