"""3-DOF Fossen model of an AUV in the horizontal plane (thesis 2.2.3-2.2.4).

Body-frame kinetics, eq. (2.2.7)::

    M nu_dot + C(nu) nu + D(nu) nu + Delta_f = tau,     eta_dot = R(psi) nu

with ``nu = [u, v, r]`` (m/s, m/s, rad/s) in the body frame {B} and
``eta = [x, y, psi]`` (m, m, rad) in the earth frame {U} (NED).  The vehicle
has an xz-plane of symmetry, so (eq. 2.2.9-2.2.11)::

    M = [[m11, 0, 0], [0, m22, m23], [0, m23, m33]]
    C(nu) = [[0, 0, -(m22 v + m23 r)], [0, 0, m11 u], [m22 v + m23 r, -m11 u, 0]]

and the damping is a constant linear matrix plus optional quadratic
(modulus) terms in the style of Fossen (1994, ch. 2).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from shoal.blocks.contract import KernelRecord
from shoal.blocks.ports import BlockInfo, Port, Signals, State
from shoal.errors import ModelError
from shoal.math.components import split, stack
from shoal.math.rotation import rotation, rotation_dot
from shoal.models import current as models_current
from shoal.models import fossen3
from shoal.models import uncertainty as models_uncertainty
from shoal.models.fossen3 import Fossen3

FloatArray = NDArray[np.float64]

#: Names of the quadratic damping coefficients, in the order of ``VehicleModel.quadratic``.
QUADRATIC_NAMES = ("Xuu", "Yvv", "Yrv", "Yvr", "Yrr", "Nvv", "Nrv", "Nvr", "Nrr")


@dataclass(frozen=True)
class VehicleModel:
    """Immutable parameters of one vehicle.

    Parameters
    ----------
    name
        Catalog name, e.g. ``"thesis-model-1"``.
    mass_matrix
        M = M_RB + M_A (3x3, kg and kg m^2), symmetric positive definite with
        the xz-symmetry pattern of eq. (2.2.9).
    damping
        Linear damping D (3x3, N s/m etc.), eq. (2.2.11).
    quadratic
        Quadratic damping derivatives (X_{|u|u}, Y_{|v|v}, Y_{|r|v}, Y_{|v|r},
        Y_{|r|r}, N_{|v|v}, N_{|r|v}, N_{|v|r}, N_{|r|r}) in Fossen's sign
        convention (negative for dissipation); zero by default, as in thesis 3.7.
    provenance
        Where the numbers come from.
    """

    name: str
    mass_matrix: FloatArray
    damping: FloatArray
    quadratic: FloatArray = field(default_factory=lambda: np.zeros(9))
    provenance: str = ""

    def __post_init__(self) -> None:
        M = np.array(self.mass_matrix, dtype=float)
        D = np.array(self.damping, dtype=float)
        q = np.array(self.quadratic, dtype=float).reshape(-1)
        if M.shape != (3, 3):
            raise ModelError(f"vehicle {self.name!r}: mass matrix must be 3x3, got shape {M.shape}")
        if D.shape != (3, 3):
            raise ModelError(f"vehicle {self.name!r}: damping matrix must be 3x3, got shape {D.shape}")
        if q.shape != (9,):
            raise ModelError(
                f"vehicle {self.name!r}: quadratic damping needs 9 coefficients ({', '.join(QUADRATIC_NAMES)}), got {q.size}"
            )
        if not (np.all(np.isfinite(M)) and np.all(np.isfinite(D)) and np.all(np.isfinite(q))):
            raise ModelError(f"vehicle {self.name!r}: parameters must be finite numbers")
        if abs(M[0, 1]) + abs(M[0, 2]) + abs(M[1, 0]) + abs(M[2, 0]) > 0:
            raise ModelError(
                f"vehicle {self.name!r}: surge must be decoupled from sway and yaw (M[0,1]=M[0,2]=M[1,0]=M[2,0]=0, eq. 2.2.9)"
            )
        if not np.allclose(M, M.T, rtol=1e-12, atol=1e-12):
            raise ModelError(f"vehicle {self.name!r}: mass matrix must be symmetric (m23 == m32)")
        if np.any(np.linalg.eigvalsh(M) <= 0):
            raise ModelError(f"vehicle {self.name!r}: mass matrix must be positive definite")
        if np.any(np.diag(D) < 0):
            raise ModelError(
                f"vehicle {self.name!r}: the diagonal of the linear damping D must be >= 0 "
                "(negative entries feed energy into surge, sway or yaw)"
            )
        object.__setattr__(self, "mass_matrix", M)
        object.__setattr__(self, "damping", D)
        object.__setattr__(self, "quadratic", q)
        for arr in (M, D, q):
            arr.setflags(write=False)

    @property
    def is_dissipative(self) -> bool:
        """True if the symmetric part of the linear damping is positive semi-definite.

        Thesis model 1 (and CyberShip II) are *not*: their sway-yaw damping
        block is strongly non-symmetric (d23 = 7.25, d32 = 0.0313).
        """
        D = self.damping
        return bool(np.all(np.linalg.eigvalsh(0.5 * (D + D.T)) >= -1e-12))

    # ------------------------------------------------------------------ body frame
    def coriolis(self, nu: FloatArray) -> FloatArray:
        """C(nu) of eq. (2.2.10) for ``nu`` of shape (..., 3)."""
        M = self.mass_matrix
        nu = np.asarray(nu, dtype=float)
        u, v, r = nu[..., 0], nu[..., 1], nu[..., 2]
        a = M[1, 1] * v + M[1, 2] * r
        b = M[0, 0] * u
        C = np.zeros((*nu.shape[:-1], 3, 3))
        C[..., 0, 2] = -a
        C[..., 1, 2] = b
        C[..., 2, 0] = a
        C[..., 2, 1] = -b
        return C

    def damping_matrix(self, nu: FloatArray) -> FloatArray:
        """D(nu) = D_l + D_n(nu) (eq. 2.2.11) for ``nu`` of shape (..., 3)."""
        nu = np.asarray(nu, dtype=float)
        au, av, ar = np.abs(nu[..., 0]), np.abs(nu[..., 1]), np.abs(nu[..., 2])
        xuu, yvv, yrv, yvr, yrr, nvv, nrv, nvr, nrr = self.quadratic
        D = np.broadcast_to(self.damping, (*nu.shape[:-1], 3, 3)).copy()
        D[..., 0, 0] -= xuu * au
        D[..., 1, 1] -= yvv * av + yrv * ar
        D[..., 1, 2] -= yvr * av + yrr * ar
        D[..., 2, 1] -= nvv * av + nrv * ar
        D[..., 2, 2] -= nvr * av + nrr * ar
        return D

    def body_acceleration(self, nu: FloatArray, tau: FloatArray) -> FloatArray:
        """nu_dot = M^-1 (tau - C(nu) nu - D(nu) nu), without uncertainty."""
        rhs = np.asarray(tau - _matvec(self.coriolis(nu), nu) - _matvec(self.damping_matrix(nu), nu), dtype=float)
        out: FloatArray = np.linalg.solve(self.mass_matrix, rhs[..., None])[..., 0]
        return out

    # ------------------------------------------------------------------ earth frame
    def earth_fixed(self, eta: FloatArray, eta_dot: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return (M_eta, C_eta, D_eta) of eq. (2.2.14).

        ``M_eta = R^-T M R^-1``, ``C_eta = R^-T [C(nu) - M R^-1 R_dot] R^-1``,
        ``D_eta = R^-T D R^-1`` with ``nu = R^-1 eta_dot``.
        """
        eta = np.asarray(eta, dtype=float)
        eta_dot = np.asarray(eta_dot, dtype=float)
        R = rotation(eta[..., 2])
        Rt = np.swapaxes(R, -1, -2)  # R^-1 = R^T
        nu = _matvec(Rt, eta_dot)
        Rd = rotation_dot(eta[..., 2], eta_dot[..., 2])
        M = self.mass_matrix
        M_eta = R @ M @ Rt
        C_eta = R @ (self.coriolis(nu) - M @ Rt @ Rd) @ Rt
        D_eta = R @ self.damping_matrix(nu) @ Rt
        return M_eta, C_eta, D_eta


def _matvec(A: FloatArray, x: FloatArray) -> FloatArray:
    return np.einsum("...ij,...j->...i", A, x)


def from_hydrodynamic_derivatives(
    name: str,
    *,
    m: float,
    Iz: float,
    xg: float,
    Xudot: float,
    Yvdot: float,
    Yrdot: float,
    Nvdot: float,
    Nrdot: float,
    Xu: float,
    Yv: float,
    Yr: float,
    Nv: float,
    Nr: float,
    quadratic: Sequence[float] | FloatArray | None = None,
    provenance: str = "",
) -> VehicleModel:
    """Build a model from rigid-body data and hydrodynamic derivatives (thesis 2.2.3).

    ``M = M_RB + M_A`` with ``M_RB = [[m,0,0],[0,m,m xg],[0,m xg,Iz]]`` and
    ``M_A = -[[Xudot,0,0],[0,Yvdot,Yrdot],[0,Nvdot,Nrdot]]``;
    ``D_l = -[[Xu,0,0],[0,Yv,Yr],[0,Nv,Nr]]``.  The thesis prints ``-N_rdot``
    twice in M_A; the (3,2) entry is ``-N_vdot`` (docs/thesis-notes.md).  M is
    symmetric only if ``Yrdot == Nvdot``; otherwise their mean is used for
    both off-diagonal entries and the choice is recorded in ``provenance``.
    """
    m23 = m * xg - 0.5 * (Yrdot + Nvdot)
    M = np.array([[m - Xudot, 0.0, 0.0], [0.0, m - Yvdot, m23], [0.0, m23, Iz - Nrdot]])
    D = -np.array([[Xu, 0.0, 0.0], [0.0, Yv, Yr], [0.0, Nv, Nr]])
    note = provenance
    if Yrdot != Nvdot:
        note += " (Yrdot != Nvdot: symmetrised added mass)"
    q = np.zeros(9) if quadratic is None else np.asarray(quadratic, dtype=float)
    return VehicleModel(name=name, mass_matrix=M, damping=D, quadratic=q, provenance=note.strip())


@dataclass(frozen=True)
class FleetModel:
    """Stacked parameters of N vehicles as flat arrays for vectorised kernels.

    Attributes are arrays with a leading agent axis: ``M`` (N,3,3),
    ``M_inv`` (N,3,3), ``D`` (N,3,3), ``quadratic`` (N,9).
    """

    vehicles: tuple[VehicleModel, ...]
    M: FloatArray = field(init=False, repr=False)
    M_inv: FloatArray = field(init=False, repr=False)
    D: FloatArray = field(init=False, repr=False)
    quadratic: FloatArray = field(init=False, repr=False)
    has_quadratic: bool = field(init=False, repr=False)
    _params: Fossen3 = field(init=False, repr=False)

    def block_info(self, signals: Signals) -> BlockInfo:
        """The vehicle block (eq. 2.2.7): delivered thrust in; earth pose and body velocity as state and out.

        Inputs: ``tau`` (body thrust from the actuators), the optional disturbances
        ``delta_f_body`` (a body-frame force) and ``delta_f_earth`` (an earth-frame
        acceleration, eq. 2.2.15) from the uncertainty, and the optional ``current`` (the
        earth-frame water velocity, one component per position). Its names and units are
        :attr:`pose_names`, :attr:`pose_units`, ... (the ``signals`` of :class:`~shoal.blocks.Signals`).
        """
        pos = signals.position_index
        water = Port("current", (len(pos),), tuple(signals.pose_rate_units[k] for k in pos), "earth", True, "water velocity")
        return BlockInfo(
            "FleetModel",
            "vehicle",
            parameters=("M", "M_inv", "D", "quadratic"),
            continuous_state=(State("eta", signals.dof, "earth pose"), State("nu", signals.dof, "body velocity")),
            inputs=(
                signals.force("tau", "delivered body thrust"),
                signals.force("delta_f_body", "model uncertainty as a body force", optional=True),
                signals.pose_accel("delta_f_earth", "model uncertainty as an earth acceleration", optional=True),
                water,
            ),
            outputs=(signals.pose("eta", "earth pose"), signals.velocity("nu", "body velocity")),
            description=f"{self.n_agents} Fossen {self.dof}-DOF vehicles",
        )

    @property
    def pose_names(self) -> tuple[str, ...]:
        """Names of the earth-frame pose components ``eta``."""
        return ("x", "y", "psi")

    @property
    def pose_units(self) -> tuple[str, ...]:
        """Units of ``eta``."""
        return ("m", "m", "rad")

    @property
    def velocity_names(self) -> tuple[str, ...]:
        """Names of the body-frame velocity components ``nu``."""
        return ("u", "v", "r")

    @property
    def velocity_units(self) -> tuple[str, ...]:
        """Units of ``nu``."""
        return ("m/s", "m/s", "rad/s")

    @property
    def force_names(self) -> tuple[str, ...]:
        """Names of the body-frame thrust components ``tau`` (the actuators)."""
        return ("surge", "sway", "yaw")

    @property
    def force_units(self) -> tuple[str, ...]:
        """Units of ``tau``."""
        return ("N", "N", "N m")

    def __post_init__(self) -> None:
        if len(self.vehicles) == 0:
            raise ModelError("a fleet needs at least one vehicle")
        M = np.stack([v.mass_matrix for v in self.vehicles])
        object.__setattr__(self, "M", M)
        object.__setattr__(self, "M_inv", np.linalg.inv(M))
        object.__setattr__(self, "D", np.stack([v.damping for v in self.vehicles]))
        q = np.stack([v.quadratic for v in self.vehicles])
        object.__setattr__(self, "quadratic", q)
        object.__setattr__(self, "has_quadratic", bool(np.any(q != 0.0)))
        object.__setattr__(self, "_params", fossen3_params(self.M, self.M_inv, self.D, q))

    @property
    def n_agents(self) -> int:
        """Number of vehicles N."""
        return len(self.vehicles)

    @property
    def dof(self) -> int:
        """Degrees of freedom per vehicle (of the vehicle model, :data:`shoal.models.fossen3.DOF`)."""
        return fossen3.DOF

    @property
    def params(self) -> Fossen3:
        """The parameter record of :mod:`shoal.models.fossen3`, each field an (N,) array."""
        return self._params

    def kernel_record(self) -> KernelRecord:
        """Feature ``"vehicle.fossen3"`` (:mod:`shoal.models.fossen3`).

        Values: ``n_agents``, ``dof``, ``M``, ``M_inv``, ``D`` (N, 3, 3), ``quadratic``
        (N, 9), ``has_quadratic`` and ``params`` (the :class:`~shoal.models.fossen3.Fossen3` record).
        """
        return KernelRecord(
            "FleetModel",
            "vehicle.fossen3",
            {
                "n_agents": self.n_agents,
                "dof": self.dof,
                "M": self.M,
                "M_inv": self.M_inv,
                "D": self.D,
                "quadratic": self.quadratic,
                "has_quadratic": self.has_quadratic,
                "params": self.params,
            },
        )

    def coriolis_times_nu(self, nu: FloatArray) -> FloatArray:
        """C(nu) nu for every agent, ``nu`` of shape (..., N, 3)."""
        n = split(nu)
        return stack(*fossen3.coriolis_times(self.params, *n, *n))

    def coriolis_times(self, nu: FloatArray, w: FloatArray) -> FloatArray:
        """C(nu) w for every agent (used by the model-dependent baseline)."""
        return stack(*fossen3.coriolis_times(self.params, *split(nu), *split(w)))

    def damping_times(self, nu: FloatArray, w: FloatArray) -> FloatArray:
        """D(nu) w for every agent."""
        return stack(*fossen3.damping_times(self.params, *split(nu), *split(w)))

    def mass_times(self, w: FloatArray) -> FloatArray:
        """M w for every agent."""
        return stack(*fossen3.mass_times(self.params, *split(w)))

    def mass_inv_times(self, w: FloatArray) -> FloatArray:
        """M^-1 w for every agent."""
        return stack(*fossen3.mass_inv_times(self.params, *split(w)))

    # the block's interface to the numpy engine (shoal.blocks.protocols.VehicleLike)
    def derivatives(
        self,
        eta: FloatArray,
        nu: FloatArray,
        tau: FloatArray,
        disturbance: FloatArray,
        frame: str,
        current: FloatArray | None = None,
    ) -> tuple[FloatArray, FloatArray]:
        """``(eta_dot, nu_dot)`` for the delivered thrust ``tau`` (N, 3) and the uncertainty ``disturbance`` in ``frame``.

        ``current``: an earth-frame current ``(V_x, V_y)`` (N, 2) at each vehicle, the kinetics
        then acting on the relative velocity (:func:`shoal.models.current.acceleration_in_current`);
        None: still water.
        """
        psi = eta[..., 2]
        c, s = np.cos(psi), np.sin(psi)
        p = self.params
        n = split(nu)
        eta_dot = stack(*fossen3.to_earth(c, s, *n))
        earth = 1.0 if frame == "earth_acceleration" else 0.0
        if current is None:
            a = fossen3.body_acceleration(p, *n, *split(tau))
            return eta_dot, stack(*models_uncertainty.with_uncertainty(p, earth, c, s, *a, *split(disturbance)))
        cu, cv = models_current.body_current(c, s, current[..., 0], current[..., 1])
        (n0, n1, n2), (t0, t1, t2), (f0, f1, f2) = n, split(tau), split(disturbance)
        nu_dot = models_current.acceleration_in_current(p, earth, c, s, n0, n1, n2, cu, cv, t0, t1, t2, f0, f1, f2)
        return eta_dot, stack(*nu_dot)

    def body_acceleration(self, nu: FloatArray, tau: FloatArray) -> FloatArray:
        """``M^-1 (tau - C(nu) nu - D(nu) nu)`` for every agent (the nominal model)."""
        return stack(*fossen3.body_acceleration(self.params, *split(nu), *split(tau)))

    def with_known_current(self, eta: FloatArray, nu: FloatArray, tau: FloatArray, current: FloatArray) -> FloatArray:
        """A still-water command ``tau`` plus the feed-forward of the earth-frame ``current`` (N, 2) known at ``eta``.

        (:func:`shoal.models.current.known_current_command`, on the state ``(eta, nu)`` the controller sees.)
        """
        psi = eta[:, 2]
        cu, cv = models_current.body_current(np.cos(psi), np.sin(psi), current[:, 0], current[:, 1])
        return stack(*models_current.known_current_command(self.params, cu, cv, *split(nu), *split(tau)))


def fossen3_params(M: FloatArray, M_inv: FloatArray, D: FloatArray, quadratic: FloatArray) -> Fossen3:
    """A :class:`~shoal.models.fossen3.Fossen3` record from stacked (..., 3, 3) M, M^-1, D and (..., 9) quadratic.

    M and M^-1 must have the xz-symmetry pattern (checked by :class:`VehicleModel`).
    """
    mass = (M[..., 0, 0], M[..., 1, 1], M[..., 1, 2], M[..., 2, 1], M[..., 2, 2])
    inv = (M_inv[..., 0, 0], M_inv[..., 1, 1], M_inv[..., 1, 2], M_inv[..., 2, 1], M_inv[..., 2, 2])
    lin = tuple(D[..., i, j] for i in range(3) for j in range(3))
    quad = tuple(quadratic[..., k] for k in range(9))
    return Fossen3(*mass, *inv, *lin, *quad)
