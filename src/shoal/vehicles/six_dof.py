"""6-DOF vehicles: the catalog of ``vehicles6.toml``, the plant block and the open-loop run.

A 6-DOF vehicle is the hull of :mod:`shoal.models.fossen6` (inertia with added mass,
Coriolis, damping, cross-flow drag, hull lift and drag, restoring forces, a current) and its
actuators (the REMUS 100: propeller, tail rudder and stern planes with first-order dynamics
and limits).  :class:`SixDofPlant` declares the hull as a :class:`~shoal.blocks.contract.PlantSpec`
(pose, velocity and generalized force of 6 components), so it runs on the numpy engine and on
the generated loop of any DOF; :func:`open_loop` drives the vehicle with actuator commands given
as expressions of time, with Fossen's own integration scheme or RK4 (``docs/six-dof.md``).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import PlantSpec, evaluate_plant
from shoal.errors import ModelError
from shoal.models import fossen6 as f6

FloatArray = NDArray[np.float64]

__all__ = [
    "OPEN_LOOP_COMMANDS",
    "SixDofFleet",
    "SixDofPlant",
    "SixDofVehicle",
    "get_six_dof_vehicle",
    "list_six_dof_vehicles",
    "mat6",
    "six_dof_vehicle_from_mapping",
    "six_dof_vehicles_from_file",
]

#: The open-loop command names of a REMUS-kind vehicle, in the order of its actuators.
OPEN_LOOP_COMMANDS = ("rudder_deg", "stern_plane_deg", "propeller_rpm")


@dataclass(frozen=True)
class SixDofVehicle:
    """A 6-DOF vehicle: its model parameters and what the catalog says of it.

    Attributes
    ----------
    name, description, provenance
        Catalog name, one line, and where the numbers come from.
    params
        The :class:`shoal.models.fossen6.Remus6` record (hull and actuators).
    mass
        Rigid-body mass (kg).
    length_m
        Length over all (m): the hull spheroid's length of the vehicle file (only a collision check uses it).
    """

    name: str
    description: str
    provenance: str
    params: f6.Remus6
    mass: float
    length_m: float | None = None

    def matrix(self, which: Literal["M", "Minv", "MRB", "MA"]) -> FloatArray:
        """One of the hull's 6x6 matrices as an array."""
        return np.array([[float(x) for x in row] for row in getattr(self.params.hull, which)])

    def with_current(self, speed: float, direction_deg: float) -> SixDofVehicle:
        """The same vehicle in a constant horizontal current (speed m/s, direction deg from north)."""
        hull = self.params.hull._replace(vc=float(speed), beta_c=math.radians(direction_deg))
        return dataclasses.replace(self, params=self.params._replace(hull=hull))


def mat6(a: Any) -> f6.Mat6:
    """A :class:`~shoal.models.fossen6.Mat6` of floats from a 6x6 array."""
    arr = np.asarray(a, dtype=float)
    return f6.Mat6(*(f6.Row6(*(float(x) for x in row)) for row in arr))


# ---------------------------------------------------------------- catalog
@cache
def _catalog() -> dict[str, dict[str, Any]]:
    text = resources.files("shoal.vehicles").joinpath("vehicles6.toml").read_text(encoding="utf-8")
    return dict(tomllib.loads(text)["vehicle"])


def list_six_dof_vehicles() -> dict[str, str]:
    """``{name: one-line description}`` of every 6-DOF catalog vehicle."""
    return {name: str(entry.get("description", "")) for name, entry in _catalog().items()}


def get_six_dof_vehicle(name: str) -> SixDofVehicle:
    """The 6-DOF catalog vehicle ``name`` (a :class:`ModelError` listing the known names if unknown)."""
    cat = _catalog()
    if name not in cat:
        raise ModelError(f"unknown 6-DOF vehicle {name!r}; catalog vehicles are: {', '.join(sorted(cat))}")
    return six_dof_vehicle_from_mapping(name, copy.deepcopy(cat[name]))


def six_dof_vehicles_from_file(path: str | Path) -> dict[str, SixDofVehicle]:
    """The vehicles of a user's file in the catalog's form (``[vehicle.NAME]`` tables), each checked."""
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ModelError(f"cannot read vehicle file {str(path)!r}: {exc}") from None
    tables = data.get("vehicle")
    if not isinstance(tables, dict) or not tables:
        raise ModelError(f"vehicle file {str(path)!r} has no [vehicle.NAME] table")
    return {name: six_dof_vehicle_from_mapping(name, entry) for name, entry in tables.items()}


def six_dof_vehicle_from_mapping(name: str, entry: Mapping[str, Any]) -> SixDofVehicle:
    """Build and check a 6-DOF vehicle from a catalog-style table (``kind = "remus"``)."""
    kind = entry.get("kind")
    if kind != "remus":
        raise ModelError(f"vehicle {name!r}: kind must be 'remus' here (a 'thrusters' vehicle is read by "
                         f"shoal.vehicles.thrusters), got {kind!r}")  # fmt: skip
    return remus_vehicle(name, entry)


class _Reader:
    """Typed access to a vehicle table; every refusal names the key."""

    def __init__(self, name: str, table: Mapping[str, Any], prefix: str = "") -> None:
        self.name, self.table, self.prefix = name, table, prefix

    def fail(self, key: str, what: str) -> ModelError:
        return ModelError(f"vehicle {self.name!r}: {self.prefix}{key} {what}")

    def sub(self, key: str) -> _Reader:
        t = self.table.get(key)
        if not isinstance(t, Mapping):
            raise self.fail(key, "is missing: give a table [vehicle.NAME." + key + "]")
        return _Reader(self.name, t, f"{self.prefix}{key}.")

    def number(self, key: str, *, positive: bool = False, nonnegative: bool = False) -> float:
        if key not in self.table:
            raise self.fail(key, "is missing")
        v = self.table[key]
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.fail(key, f"must be a finite number, got {v!r}")
        if positive and not v > 0:
            raise self.fail(key, f"must be positive, got {v!r}")
        if nonnegative and not v >= 0:
            raise self.fail(key, f"must be zero or positive, got {v!r}")
        return float(v)

    def vector(self, key: str, size: int) -> FloatArray:
        v = self.table.get(key)
        if not isinstance(v, list) or len(v) != size:
            raise self.fail(key, f"must be a list of {size} numbers, got {v!r}")
        arr = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise self.fail(key, "must hold finite numbers")
        return arr


def _skew(r: FloatArray) -> FloatArray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


def _spheroid_inertia(rd: _Reader) -> tuple[float, FloatArray, FloatArray, FloatArray]:
    """Mass, M_RB about CO, M_A (Lamb's k-factors) and the CG of the neutrally buoyant spheroid."""
    length, diam, rho = rd.number("length", positive=True), rd.number("diameter", positive=True), rd.number("rho", positive=True)
    a, b = length / 2.0, diam / 2.0
    if not b < a:
        raise rd.fail("diameter", f"must be smaller than the length (a prolate spheroid), got {diam} >= {length}")
    m = 4.0 / 3.0 * math.pi * rho * a * b**2
    ix, iy = (2.0 / 5.0) * m * b**2, (1.0 / 5.0) * m * (a**2 + b**2)
    rg = rd.vector("cg", 3)
    h = np.eye(6)
    h[0:3, 3:6] = _skew(rg).T
    mrb = h.T @ np.diag([m, m, m, ix, iy, iy]) @ h
    e = math.sqrt(1.0 - (b / a) ** 2)
    log = math.log((1.0 + e) / (1.0 - e))
    alpha0 = (2.0 * (1.0 - e**2) / e**3) * (0.5 * log - e)
    beta0 = 1.0 / e**2 - (1.0 - e**2) / (2.0 * e**3) * log
    k1, k2 = alpha0 / (2.0 - alpha0), beta0 / (2.0 - beta0)
    kp = e**4 * (beta0 - alpha0) / ((2.0 - e**2) * (2.0 * e**2 - (2.0 - e**2) * (beta0 - alpha0)))
    r44 = rd.number("roll_added_mass_ratio")
    ma = np.diag([m * k1, m * k2, m * k2, r44 * ix, kp * iy, kp * iy])
    if "added_mass" in rd.table:
        ma = np.diag(rd.vector("added_mass", 6))
    return m, mrb, ma, rg


def _check_mass(rd: _Reader, mrb: FloatArray, ma: FloatArray) -> FloatArray:
    mm = mrb + ma
    low = float(np.linalg.eigvalsh(0.5 * (mm + mm.T)).min())
    if not low > 0:
        key = "added_mass" if "added_mass" in rd.table else "roll_added_mass_ratio"
        raise rd.fail(key, f"makes M_RB + M_A not positive definite (smallest eigenvalue {low:.4g}); check its sign and size")
    return mm


def _munk_mask(drop: bool) -> FloatArray:
    k = np.ones((6, 6))
    if drop:
        for i, j in ((4, 0), (4, 2), (5, 0), (5, 1)):
            k[i, j] = k[j, i] = 0.0
    return k


def _hull(rd: _Reader, m: float, mrb: FloatArray, ma: FloatArray, rg: FloatArray) -> f6.Hull6:
    mm = _check_mass(rd, mrb, ma)
    g, rho = rd.number("gravity", positive=True), rd.number("rho", positive=True)
    rb = rd.vector("cb", 3)
    w = m * g
    metacentric = rg[2] - rb[2]
    if not metacentric > 0 and rd.table.get("unstable_at_rest") is not True:
        raise rd.fail("cg", f"is not below the centre of buoyancy cb (z_g - z_b = {metacentric:g} m): the vehicle is "
                      "unstable in roll and pitch at rest; lower cg, or set unstable_at_rest = true if intended")  # fmt: skip
    dmp = rd.sub("damping")
    w_roll = math.sqrt(w * metacentric / mm[3, 3]) if metacentric > 0 else 0.0
    w_pitch = math.sqrt(w * metacentric / mm[4, 4]) if metacentric > 0 else 0.0
    length, diam = rd.number("length"), rd.number("diameter")
    area = rd.number("wetted_fraction", positive=True) * length * diam
    cd0 = rd.number("drag_coefficient", nonnegative=True) * math.pi * (diam / 2.0) ** 2 / area
    zero = 0.0
    return f6.Hull6(
        M=mat6(mm), Minv=mat6(np.linalg.inv(mm)), MRB=mat6(0.5 * (mrb + mrb.T)), MA=mat6(0.5 * (ma + ma.T)),
        ca_mask=mat6(_munk_mask(bool(rd.table.get("drop_munk_moments", False)))),
        d0=mm[0, 0] / dmp.number("surge_time_constant", positive=True),
        d1=mm[1, 1] / dmp.number("sway_time_constant", positive=True),
        d2=mm[2, 2] / dmp.number("heave_time_constant", positive=True),
        d3=mm[3, 3] * 2.0 * dmp.number("roll_damping_ratio", nonnegative=True) * w_roll,
        d4=mm[4, 4] * 2.0 * dmp.number("pitch_damping_ratio", nonnegative=True) * w_pitch,
        d5=mm[5, 5] / dmp.number("yaw_time_constant", positive=True),
        fade=dmp.number("linear_fade", nonnegative=True),
        q0=zero, q1=zero, q2=zero, q3=zero, q4=zero, q5=zero,
        W=w, B=w, xg=float(rg[0]), yg=float(rg[1]), zg=float(rg[2]), xb=float(rb[0]), yb=float(rb[1]), zb=float(rb[2]),
        rho=rho, cf_len=length, cf_draft=diam, cf_cd=rd.number("crossflow_cd", nonnegative=True),
        ld_span=diam, ld_area=area, ld_cd0=cd0, vc=0.0, beta_c=0.0,
    )  # fmt: skip


def _actuators(rd: _Reader) -> f6.RemusActuators:
    fins, prop = rd.sub("fins"), rd.sub("propeller")
    s_fin = fins.number("area", positive=True)
    x_tail = -rd.number("length") / 2.0
    return f6.RemusActuators(
        delta_max=math.radians(fins.number("max_angle_deg", positive=True)),
        n_max=prop.number("max_rpm", positive=True),
        t_delta=fins.number("time_constant", positive=True),
        t_n=prop.number("time_constant", positive=True),
        d_prop=prop.number("diameter", positive=True),
        t_prop=prop.number("thrust_deduction", nonnegative=True),
        wake=prop.number("wake_factor", nonnegative=True),
        kt0=prop.number("kt0"), kq0=prop.number("kq0"), kt_max=prop.number("kt_max"), kq_max=prop.number("kq_max"),
        ja_max=prop.number("ja_max", positive=True),
        k_scale=prop.number("roll_moment_scale"),
        cl_r=fins.number("rudder_lift_coefficient", nonnegative=True), a_r=2.0 * s_fin, x_r=x_tail,
        cl_s=fins.number("stern_lift_coefficient", nonnegative=True), a_s=2.0 * s_fin, x_s=x_tail,
    )  # fmt: skip


def remus_vehicle(name: str, entry: Mapping[str, Any]) -> SixDofVehicle:
    """A REMUS-kind vehicle from its published inputs (Fossen's ``remus100.py``), checked key by key."""
    rd = _Reader(name, entry)
    m, mrb, ma, rg = _spheroid_inertia(rd)
    hull = _hull(rd, m, mrb, ma, rg)
    params = f6.Remus6(hull=hull, act=_actuators(rd))
    return SixDofVehicle(name, str(entry.get("description", "")), " ".join(str(entry.get("provenance", "")).split()),
                         params, m, rd.number("length", positive=True))  # fmt: skip


# ---------------------------------------------------------------- plant block
@dataclass(frozen=True)
class SixDofFleet:
    """What an engine reads of a 6-DOF fleet: its size and DOF."""

    n_agents: int
    dof: int = f6.DOF


@dataclass(frozen=True)
class SixDofPlant:
    """``n`` copies of a 6-DOF hull driven by a generalized force (a :class:`PlantSpec` of 6 DOF, heading = yaw).

    The force is what the actuators produce (the actuator and allocation blocks are separate);
    ``derivatives`` is the numpy evaluation of the same per-agent function the compiled loop runs.

    ``attitude = "quaternion"`` keeps the attitude as a unit quaternion: the pose is
    ``(x, y, z, eta, eps1, eps2, eps3)`` (7 components against 6 velocities), which
    :meth:`quaternion_derivatives` evaluates on numpy; it is no :class:`PlantSpec` (that needs a
    pose and a velocity of the same size), so the engines run the Euler-angle form.
    """

    vehicle: SixDofVehicle
    fleet: SixDofFleet
    attitude: Literal["euler", "quaternion"] = "euler"

    def __post_init__(self) -> None:
        if self.attitude not in ("euler", "quaternion"):
            raise ModelError(f"attitude must be 'euler' or 'quaternion', got {self.attitude!r}")

    def plant_spec(self) -> PlantSpec:
        """The hull's per-agent derivatives (:func:`shoal.models.fossen6.remus_derivatives`)."""
        if self.attitude != "euler":
            raise ModelError("attitude = 'quaternion' has a pose of 7 components, no PlantSpec of 6 DOF; "
                             "the engines run attitude = 'euler' (the open-loop runs take either)")  # fmt: skip
        return PlantSpec(f6.remus_derivatives, self.vehicle.params, dof=f6.DOF, heading=5)

    def quaternion_derivatives(
        self, pose: FloatArray, nu: FloatArray, tau: FloatArray, gain: float = 0.0
    ) -> tuple[FloatArray, FloatArray]:
        """``(pose_dot (N, 7), nu_dot (N, 6))`` of every agent with the quaternion attitude (still water).

        The hull's model in the full-rotation form (:func:`shoal.models.fossen6.hull_rates_in_current`),
        ``gain`` the norm-keeping gain of the quaternion kinematics (1/s).
        """
        z = np.zeros((np.shape(pose)[0], 3))
        return self.derivatives_in_current(pose, nu, tau, z, z, gain)

    def derivatives_in_current(
        self, pose: FloatArray, nu: FloatArray, tau: FloatArray, current: FloatArray, current_rate: FloatArray,
        gain: float = 0.0,
    ) -> tuple[FloatArray, FloatArray]:  # fmt: skip
        """``(pose_dot, nu_dot)`` of every agent in a 3-D current, the attitude form of the plant.

        ``pose`` (N, 6) Euler angles or (N, 7) the quaternion (``attitude``); ``current`` (N, 3) the NED
        current at each vehicle and ``current_rate`` (N, 3) its rate along the path
        (:class:`shoal.models.current3d.CurrentAt3D`); the full-rotation mapping of
        :func:`shoal.models.fossen6.hull_rates_in_current` (the hull's own ``vc``, ``beta_c`` unused).
        """
        quaternion = self.attitude == "quaternion"
        cols = tuple(np.asarray(pose, dtype=float).T)
        if len(cols) != (7 if quaternion else 6):
            raise ModelError(f"attitude = {self.attitude!r} takes a pose of {7 if quaternion else 6} components, got {len(cols)}")
        v, t = tuple(np.asarray(nu, dtype=float).T), tuple(np.asarray(tau, dtype=float).T)
        vn, an = tuple(np.asarray(current, dtype=float).T), tuple(np.asarray(current_rate, dtype=float).T)
        pd, nd = f6.hull_rates_in_current(self.vehicle.params.hull, cols, v, t, vn, an, quaternion, gain)
        return np.column_stack(pd), np.column_stack(nd)

    def derivatives(self, eta: FloatArray, nu: FloatArray, tau: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``(eta_dot, nu_dot)`` of every agent, (N, 6) each."""
        return evaluate_plant(self.plant_spec(), eta, nu, tau)
