"""The numpy engine and the step function take the number of degrees of freedom from the model.

A 2-DOF model defined here (point masses in the plane with linear damping, a PD law tracking a
moving leader plus an offset) runs through ``simulate`` and ``init`` / ``advance`` with no engine
edit, and matches an independent integration of the same closed loop (scipy's DOP853).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from shoal import sim
from shoal.control.base import ControlOutput
from shoal.formation.reference import LeaderSamples

N, DOF2 = 4, 2
MASS, DAMP, KP, KD = 2.0, 0.5, 4.0, 3.0


@dataclass(frozen=True)
class PointFleet:
    n_agents: int = N
    dof: int = DOF2


@dataclass(frozen=True)
class PointPlant:
    """m nu_dot = tau - d nu, eta_dot = nu (earth frame: no rotation in this model)."""

    fleet: PointFleet = PointFleet()

    def derivatives(self, eta: np.ndarray, nu: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return nu.copy(), (tau - DAMP * nu) / MASS


@dataclass(frozen=True)
class CircleLeader:
    def sample(self, t: object) -> LeaderSamples:
        tt = np.atleast_1d(np.asarray(t, dtype=float))
        w = 0.5
        p = np.stack([np.cos(w * tt), np.sin(w * tt)], axis=-1)
        v = np.stack([-w * np.sin(w * tt), w * np.cos(w * tt)], axis=-1)
        a = -(w**2) * p
        return LeaderSamples(tt, p, v, a)


@dataclass(frozen=True)
class PointPD:
    sigma: np.ndarray
    scheme: str = "point_pd"
    n_states: int = 0

    def initial_state(self, eta0, nu0, leader_p, leader_v):  # type: ignore[no-untyped-def]
        return np.zeros((eta0.shape[0], 0))

    def control(self, eta, nu, xc, lp, lv, la, t=0.0):  # type: ignore[no-untyped-def]
        zd = lp[None, :] + self.sigma
        u = la[None, :] - KP * (eta - zd) - KD * (nu - lv[None, :])
        tau = MASS * u + DAMP * nu
        z_dot = np.broadcast_to(lv, zd.shape).copy()
        return ControlOutput(tau, np.zeros((eta.shape[0], 0)), zd, z_dot, u, S2=np.zeros_like(tau))


SIGMA = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])


def _problem(t_final: float = 8.0) -> sim.FleetProblem:
    eta0 = np.array([[0.0, 0.0], [2.0, 1.0], [-1.0, -2.0], [0.5, 0.5]])
    return sim.FleetProblem(PointPlant(), PointPD(SIGMA), CircleLeader(), eta0, np.zeros((N, DOF2)), t_final, SIGMA,
                            integrator=sim.rk4(0.01), engine="numpy")  # type: ignore[arg-type]  # fmt: skip


def _oracle(p: sim.FleetProblem) -> np.ndarray:
    def f(t: float, y: np.ndarray) -> np.ndarray:
        eta, nu = y[: N * DOF2].reshape(N, DOF2), y[N * DOF2 :].reshape(N, DOF2)
        s = p.reference.sample([t])
        tau = p.controller.control(eta, nu, None, s.p[0], s.v[0], s.a[0]).tau
        d_eta, d_nu = p.plant.derivatives(eta, nu, tau)
        return np.concatenate([d_eta.ravel(), d_nu.ravel()])

    y0 = np.concatenate([p.eta0.ravel(), p.nu0.ravel()])
    sol = solve_ivp(f, (0.0, p.t_final), y0, method="DOP853", rtol=1e-11, atol=1e-12)
    return sol.y[: N * DOF2, -1].reshape(N, DOF2)


def test_a_two_dof_model_runs_on_the_numpy_engine_and_matches_an_independent_integration() -> None:
    p = _problem()
    res = sim.simulate(p)
    assert res.eta.shape == (801, N, DOF2) and res.leader.shape == (801, DOF2)
    np.testing.assert_allclose(res.eta[-1], _oracle(p), atol=1e-8)
    err = res.eta[-1] - (res.leader[-1] + SIGMA)
    assert np.max(np.abs(err)) < 0.05  # the formation is reached
    assert res.metadata["engine"] == "numpy"


def test_a_two_dof_model_steps_and_its_chunks_equal_one_call() -> None:
    p = _problem(2.0)
    ref = sim.simulate(p, record_every=1)
    st = sim.init(p)
    for n in (1, 13, 1000):
        st, out = sim.advance(p, st, steps=n)
    np.testing.assert_array_equal(out.eta, ref.eta[-1])
    st = sim.init(p)
    st, out = sim.advance(p, st, steps=10, inputs={"tau": np.ones((N, DOF2))})
    np.testing.assert_array_equal(out.tau, np.ones((N, DOF2)))
