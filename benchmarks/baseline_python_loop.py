"""Pure-Python per-agent loop implementation of the semi-decentralized consensus DSC closed loop.

Written in the style of Fossen's PythonVehicleSimulator: every vehicle is a
plain object with its own 3-DOF model, a loop over the agents computes each
agent's control from its own state and its neighbours' messages, and the
time loop is a hand-written RK4 in Python floats (``math`` only, no numpy in
the loop).  It implements exactly what the compiled kernel computes for a
:class:`shoal.control.ConsensusDSC` with ``second_derivative="analytic"``,
``norm="vector"`` (thesis eq. 3.2.2 and the DSC law of chapter 3), a
:class:`ThesisUncertainty` plant and bound, and linear damping.

Inputs taken from shoal (not timed as part of the loop): vehicle matrices,
graph Laplacian and pinning, gains, and the controller's initial state; the
virtual leader is evaluated here, analytically, for ``[15 sin(t/8), t/3, pi/6]``.

``rhs(t, x)`` is the closed-loop right-hand side on a flat state vector; it is
also what the python-control baseline wraps in a ``NonlinearIOSystem``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def leader(t: float) -> tuple[list[float], list[float], list[float]]:
    """Position, velocity, acceleration of the leader [15 sin(t/8), t/3, pi/6]."""
    return (
        [15.0 * math.sin(t / 8.0), t / 3.0, math.pi / 6.0],
        [15.0 / 8.0 * math.cos(t / 8.0), 1.0 / 3.0, 0.0],
        [-15.0 / 64.0 * math.sin(t / 8.0), 0.0, 0.0],
    )


class Vehicle:
    """One 3-DOF AUV: inertia M, its inverse, linear damping D (body frame)."""

    def __init__(self, M: Any, D: Any) -> None:
        self.M = [[float(v) for v in row] for row in M]
        self.Minv = [[float(v) for v in row] for row in np.linalg.inv(np.asarray(M))]
        self.D = [[float(v) for v in row] for row in D]

    @staticmethod
    def mv(M: list[list[float]], w: list[float]) -> list[float]:
        return [M[0][0] * w[0] + M[0][1] * w[1] + M[0][2] * w[2], M[1][0] * w[0] + M[1][1] * w[1] + M[1][2] * w[2],
                M[2][0] * w[0] + M[2][1] * w[1] + M[2][2] * w[2]]  # fmt: skip

    def coriolis(self, nu: list[float], w: list[float]) -> list[float]:
        a = self.M[1][1] * nu[1] + self.M[1][2] * nu[2]
        b = self.M[0][0] * nu[0]
        return [-a * w[2], b * w[2], a * w[0] - b * w[1]]


class PythonLoopFleet:
    """The closed loop: agent-local consensus DSC controllers and vehicles, in Python loops."""

    def __init__(self, problem: Any) -> None:
        ctrl = problem.controller
        assert ctrl.second_derivative == "analytic" and ctrl.consensus.norm == "vector"
        fleet = ctrl.fleet
        self.n = fleet.n_agents
        self.vehicles = [Vehicle(fleet.M[i], fleet.D[i]) for i in range(self.n)]
        pf = problem.plant.fleet
        self.plants = [Vehicle(pf.M[i], pf.D[i]) for i in range(self.n)]
        L = np.asarray(ctrl.graph.laplacian)
        self.nbrs = [[(j, float(L[i, j])) for j in range(self.n) if L[i, j] != 0.0] for i in range(self.n)]
        self.pin = [float(v) for v in ctrl.graph.pinning]
        self.sigma = [[float(v) for v in row] for row in np.broadcast_to(ctrl.sigma, (self.n, 3))]
        g = ctrl.gains
        self.lam1 = [[float(v) for v in row] for row in np.broadcast_to(g.lambda1, (self.n, 3))]
        self.lam2 = [[float(v) for v in row] for row in np.broadcast_to(g.lambda2, (self.n, 3))]
        self.eps2 = 2.0 * float(g.epsilon)
        self.xi1, self.xi2, self.sm = float(ctrl.consensus.xi1), float(ctrl.consensus.xi2), float(ctrl.consensus.smoothing)
        self.bscale = float(ctrl.bound.scale)
        self.uscale = float(problem.plant.uncertainty.scale)
        lp, lv, _ = leader(problem.t0)
        xc0 = ctrl.initial_state(problem.eta0, problem.nu0, np.array(lp), np.array(lv))
        self.x0 = [float(v) for v in np.concatenate([problem.eta0, problem.nu0, xc0], axis=1).ravel()]

    def disagreement(self, vals: list[list[float]], lead: list[float]) -> list[list[float]]:
        out = []
        for i in range(self.n):
            s = [0.0, 0.0, 0.0]
            for j, lij in self.nbrs[i]:
                vj = vals[j]
                s[0] += lij * vj[0]
                s[1] += lij * vj[1]
                s[2] += lij * vj[2]
            p = self.pin[i]
            out.append([s[d] + p * (vals[i][d] - lead[d]) for d in range(3)])
        return out

    def rhs(self, t: float, x: list[float]) -> list[float]:
        """d/dt of the flat state [eta_i, nu_i, z1d_i] for i = 1..N."""
        n = self.n
        lp, lv, _ = leader(t)
        agents = [x[9 * i : 9 * i + 9] for i in range(n)]
        # messages each agent sends: its desired trajectory minus its offset
        w1 = [[a[6 + d] - self.sigma[i][d] for d in range(3)] for i, a in enumerate(agents)]
        e = self.disagreement(w1, lp)
        z1dd = []
        for i in range(n):
            nrm = math.sqrt(e[i][0] * e[i][0] + e[i][1] * e[i][1] + e[i][2] * e[i][2])
            z1dd.append([-self.xi1 * e[i][d] - self.xi2 * (e[i][d] / (nrm + self.sm)) for d in range(3)])
        edot = self.disagreement(z1dd, lv)
        out = [0.0] * (9 * n)
        for i in range(n):
            a = agents[i]
            ei, ed = e[i], edot[i]
            nrm = math.sqrt(ei[0] * ei[0] + ei[1] * ei[1] + ei[2] * ei[2])
            den = nrm + self.sm
            ndot = (ei[0] * ed[0] + ei[1] * ed[1] + ei[2] * ed[2]) / (nrm if nrm > 0.0 else 1.0)
            zdd = [-self.xi1 * ed[d] - self.xi2 * (ed[d] / den - ei[d] * ndot / (den * den)) for d in range(3)]
            # DSC law
            psi = a[2]
            c, s = math.cos(psi), math.sin(psi)
            n0, n1, n2 = a[3], a[4], a[5]
            zz = [c * n0 - s * n1, s * n0 + c * n1, n2]
            rho = [abs(self.bscale) * abs(psi), abs(self.bscale) * abs(psi), 0.0]
            u = []
            for d in range(3):
                S1 = a[d] - a[6 + d]
                S2 = zz[d] - (z1dd[i][d] - self.lam1[i][d] * S1)
                zbar = zdd[d] - self.lam1[i][d] * (zz[d] - z1dd[i][d])
                u.append(zbar - self.lam2[i][d] * S2 - S2 * (rho[d] * rho[d]) / self.eps2)
            veh = self.vehicles[i]
            ab = [(c * u[0] + s * u[1]) - -n2 * n1, (-s * u[0] + c * u[1]) - n2 * n0, u[2] - 0.0]
            m = veh.mv(veh.M, ab)
            k = veh.coriolis([n0, n1, n2], [n0, n1, n2])
            dd = veh.mv(veh.D, [n0, n1, n2])
            tau = [m[d] + k[d] + dd[d] for d in range(3)]
            # the vehicle (plant truth)
            pl = self.plants[i]
            kp = pl.coriolis([n0, n1, n2], [n0, n1, n2])
            dp = pl.mv(pl.D, [n0, n1, n2])
            acc = pl.mv(pl.Minv, [tau[d] - kp[d] - dp[d] for d in range(3)])
            f0 = self.uscale * psi * math.sin(psi)
            f1 = self.uscale * psi * math.cos(psi * psi)
            acc[0] += c * f0 + s * f1
            acc[1] += -s * f0 + c * f1
            o = 9 * i
            out[o : o + 3] = [c * n0 - s * n1, s * n0 + c * n1, n2]
            out[o + 3 : o + 6] = acc
            out[o + 6 : o + 9] = z1dd[i]
        return out

    def run_rk4(self, t_final: float, dt: float) -> tuple[list[float], list[list[float]]]:
        """Fixed-step RK4 from t0 = 0; returns the times and the flat states."""
        steps = round(t_final / dt)
        x = list(self.x0)
        ts, xs = [0.0], [list(x)]
        m = len(x)
        for k in range(steps):
            t = k * dt
            k1 = self.rhs(t, x)
            k2 = self.rhs(t + 0.5 * dt, [x[j] + 0.5 * dt * k1[j] for j in range(m)])
            k3 = self.rhs(t + 0.5 * dt, [x[j] + 0.5 * dt * k2[j] for j in range(m)])
            k4 = self.rhs(t + dt, [x[j] + dt * k3[j] for j in range(m)])
            x = [x[j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]) for j in range(m)]
            ts.append((k + 1) * dt)
            xs.append(x)
        return ts, xs
