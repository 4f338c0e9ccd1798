"""One problem of the mission bound (:mod:`locsec.studies.bound`): the checked mission (plant,
nominal path, the objective along a path by the posterior recursion and its adjoint gradient),
one target at one budget in scaled offsets, its constraints and the independent optimality
measure (the KKT residual with NNLS multipliers)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import nnls

from locsec.config.scenario import Scenario
from locsec.core.information import position_pcrb, position_pcrb_gradient
from locsec.models.dynamics import DoubleIntegrator
from locsec.models.mission import nominal_path
from locsec.models.network import Network

__all__ = [
    "FEASIBLE",
    "KKT_TOL",
    "BoundMission",
    "BoundProblem",
    "build_mission",
    "target_value",
]

FloatArray = NDArray[np.float64]

#: ``converged`` needs the KKT residual (scaled variables, ratio units) below this.
KKT_TOL = 1e-6
#: A point is feasible within this violation of a constraint (metres).
FEASIBLE = 1e-7
#: A constraint is active within this fraction of the budget from its bound.
_ACTIVE = 1e-6


@dataclass(frozen=True)
class BoundMission:
    """The checked plant and nominal path of one scenario, with the objective's evaluation."""

    network: Network
    dynamics: DoubleIntegrator
    prior_std: FloatArray
    start: FloatArray
    nominal_states: FloatArray  # (T+1, 4)
    nominal_inputs: FloatArray  # (T, 2)
    clearance: float

    @property
    def steps(self) -> int:
        return self.nominal_inputs.shape[0]

    @property
    def nominal(self) -> FloatArray:
        return self.nominal_states[:, :2]

    def positions(self, offsets: FloatArray) -> FloatArray:
        """Paths ``(R, T+1, 2)`` from offsets ``(R, T-1, 2)`` of ``p_2 .. p_T``."""
        pos = np.repeat(self.nominal[None], offsets.shape[0], axis=0)
        pos[:, 2:] += offsets
        return pos

    def bounds(self, offsets: FloatArray) -> FloatArray:
        """``b_t`` ``(R, T+1)`` along the paths of ``offsets`` ``(R, T-1, 2)``."""
        return position_pcrb(self.positions(offsets), self.network, self.dynamics, self.prior_std)

    def evaluate(self, offsets: FloatArray, target: str) -> tuple[FloatArray, FloatArray]:
        """The target's value ``(R,)`` and its gradient in the offsets ``(R, T-1, 2)``."""
        weights = np.zeros((offsets.shape[0], self.steps + 1))
        if target == "final":
            weights[:, -1] = 1.0
        else:
            weights[:, 1:] = 1.0 / self.steps
        bounds, grad = position_pcrb_gradient(
            self.positions(offsets), self.network, self.dynamics, weights, self.prior_std
        )
        return (bounds * weights).sum(axis=1), grad[:, 2:]

    def deltas(self, offsets: FloatArray) -> FloatArray:
        """The input changes ``(T, 2)`` of offsets ``(T-1, 2)``: the inverse of
        :mod:`locsec.studies.bound`'s docstring."""
        y = np.concatenate([np.zeros((2, 2)), offsets])  # y_0 .. y_T
        out = np.zeros((self.steps, 2))
        out[:-1] = (y[2:] - 2.0 * y[1:-1] + y[:-2]) / self.dynamics.dt
        return out


def target_value(bounds: FloatArray, target: str) -> FloatArray:
    """The target from bounds ``(..., T+1)``."""
    return bounds[..., -1] if target == "final" else bounds[..., 1:].mean(axis=-1)


# -- one problem -----------------------------------------------------------------------------
@dataclass(frozen=True)
class BoundProblem:
    """One target at one budget: the free steps' radii and the scaled constraints."""

    mission: BoundMission
    target: str
    radii: FloatArray  # (T-1,) of p_2 .. p_T
    scale: float  # the budget d > 0
    reference: float  # the nominal path's target value

    @property
    def free(self) -> NDArray[np.bool_]:
        return self.radii > 0.0

    def offsets(self, z: FloatArray) -> FloatArray:
        """Offsets ``(T-1, 2)`` of the free steps' scaled offsets ``z`` (flat)."""
        y = np.zeros((self.radii.size, 2))
        y[self.free] = self.scale * z.reshape(-1, 2)
        return y

    def value(self, z: FloatArray) -> FloatArray:
        """The target's value (m) of scaled offsets ``(K, 2 n_free)``, batched: ``(K,)``."""
        y = np.zeros((z.shape[0], self.radii.size, 2))
        y[:, self.free] = self.scale * z.reshape(z.shape[0], -1, 2)
        return target_value(self.mission.bounds(y), self.target)

    def shortfall(self, z: FloatArray) -> FloatArray:
        """How far each of scaled offsets ``(K, 2 n_free)`` comes inside the nodes' clearance,
        summed over steps and nodes (m, 0 where it keeps it), ``(K,)``."""
        if self.mission.clearance <= 0:
            return np.zeros(z.shape[0])
        p = self.mission.nominal[2:][self.free] + self.scale * z.reshape(z.shape[0], -1, 2)
        dist = np.linalg.norm(p[:, :, None, :] - self.mission.network.nodes, axis=-1)
        return np.maximum(0.0, self.mission.clearance - dist).sum(axis=(1, 2))

    def objective(self, z: FloatArray) -> tuple[float, FloatArray]:
        """``F(z) = -b / b_nominal`` and its gradient."""
        value, grad = self.mission.evaluate(self.offsets(z)[None], self.target)
        g = -self.scale * grad[0, self.free] / self.reference
        return -float(value[0]) / self.reference, g.ravel()

    def _node_offsets(self, zz: FloatArray) -> FloatArray:
        """``p_t - q_j`` ``(k, S, 2)`` of the free steps."""
        p = self.mission.nominal[2:][self.free] + self.scale * zz
        return p[:, None, :] - self.mission.network.nodes[None]

    def violation(self, z: FloatArray) -> float:
        """The largest constraint violation (m)."""
        zz = z.reshape(-1, 2)
        worst = np.max(self.scale * np.linalg.norm(zz, axis=1) - self.radii[self.free])
        if self.mission.clearance > 0:
            dist = np.linalg.norm(self._node_offsets(zz), axis=-1)
            worst = max(worst, float(np.max(self.mission.clearance - dist)))
        return max(0.0, float(worst))

    def project(self, z: FloatArray) -> FloatArray:
        """``z`` with each step pulled radially into its disc (rounding of the solver)."""
        zz = z.reshape(-1, 2).copy()
        rho = self.radii[self.free] / self.scale
        norm = np.linalg.norm(zz, axis=1)
        over = norm > rho
        zz[over] *= (rho[over] / norm[over])[:, None]
        return zz.ravel()

    def kkt_residual(self, z: FloatArray) -> float:
        """Stationarity of the Lagrangian with NNLS multipliers on the active constraints
        (scaled variables, ratio units), or the violation over ``d`` if larger."""
        _, g = self.objective(z)
        zz = z.reshape(-1, 2)
        k = zz.shape[0]
        columns = []
        rho = self.radii[self.free] / self.scale
        norm = np.linalg.norm(zz, axis=1)
        for i in np.flatnonzero(norm >= rho - _ACTIVE * rho):
            col = np.zeros((k, 2))
            col[i] = zz[i] / norm[i]  # d/dz of ||z_i|| - rho_i
            columns.append(col.ravel())
        if self.mission.clearance > 0:
            diff = self._node_offsets(zz)
            dist = np.linalg.norm(diff, axis=-1)
            for i, j in np.argwhere(dist <= self.mission.clearance + _ACTIVE * self.scale):
                col = np.zeros((k, 2))
                col[i] = -diff[i, j] / dist[i, j]  # d/dz of (c - ||p - q||) / d
                columns.append(col.ravel())
        stationarity = float(np.max(np.abs(g)))
        if columns:
            a = np.stack(columns, axis=1)
            lam, _ = nnls(a, -g)
            stationarity = float(np.max(np.abs(g + a @ lam)))
        return max(stationarity, self.violation(z) / self.scale)


def build_mission(scenario: Scenario, clearance: float) -> BoundMission:
    plant = scenario.build_plant()
    states = nominal_path(plant, scenario.build_start())
    inputs = np.stack([plant.policy(t, states[t][None])[0] for t in range(plant.steps)])
    dynamics = plant.dynamics
    assert isinstance(dynamics, DoubleIntegrator)  # a robot's scenario is refused by bound.py
    return BoundMission(
        plant.network,
        dynamics,
        np.asarray(scenario.adversary.prior_std, dtype=float),
        states[0],
        states,
        inputs,
        clearance,
    )
