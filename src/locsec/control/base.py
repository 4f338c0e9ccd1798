"""The small interface every secrecy controller implements.

At step ``t`` the agent has a certainty-equivalent state ``x_ce`` (its emulation of the adversary's
estimate ``(p~_t, v~_t)``, or its own estimate) and the nominal input ``pi_t``; the controller
returns the change ``delta_t`` of eq. (4), so that ``u_t = pi_t + delta_t``. ``delta_t`` first
moves the position at ``t + 2``:

.. math:: p_{t+2} = p_t + 2\\Delta_s v_t + \\Delta_s (\\pi_t + \\delta_t),

the prediction the letter writes as ``p~_{t-1} + 2 v~_{t-1} + pi_{t-1}`` (Section III, dt = 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from locsec.core.streams import RandomSource
from locsec.errors import ValidationError, require_finite
from locsec.models.plant import Plant

__all__ = [
    "CertaintyEquivalent",
    "Controller",
    "ControllerSettings",
    "Decision",
]

FloatArray = NDArray[np.float64]
CertaintyEquivalent = Literal["adversary", "own"]


class Decision(NamedTuple):
    """What :meth:`Controller.decide` returns.

    Attributes
    ----------
    delta : ndarray, shape (R, 2)
        Change of the nominal input, eq. (4).
    memory : object
        Carried to the next decision (e.g. a warm start); None when unused.
    converged : ndarray of bool, shape (R,)
        True where an iterative solver met its optimality measure (projected gradient below its
        tolerance, constraints met); False where it stopped at its iteration limit or its line
        search got stuck (its best feasible point is returned all the same). None: no solver.
    plan : ndarray, shape (R, K, 2), optional
        The positions ``p_{t+2} .. p_{t+K+1}`` the optimising controllers plan (the closed loop
        of the policy with the planned deltas; ``K <= H``, fewer near the mission end). None for
        the one-step closed forms (taylor).
    stuck : ndarray of bool, shape (R,), optional
        Where the solver's line search found no descent before meeting its tolerance.
    target : ndarray, shape (R, 2), optional
        The point whose projection onto the safe set is the controller's constrained answer
        (taylor: ``-alpha dt z / 2``, unclipped, so that the safety filter's projection is the
        exact constrained P2 (13)); None: ``delta`` itself (the filter then changes it
        minimally).
    """

    delta: FloatArray
    memory: Any = None
    converged: NDArray[np.bool_] | None = None
    plan: FloatArray | None = None
    stuck: NDArray[np.bool_] | None = None
    target: FloatArray | None = None


@dataclass(frozen=True)
class ControllerSettings:
    """Settings shared by the secrecy controllers.

    Parameters
    ----------
    alpha : float
        Secrecy parameter ``alpha >= 0`` of P1 (5) / P2 (13).
    d_max : float
        Box bound ``D`` on each component of ``delta`` (``inf``: none, the letter's choice).
    certainty_equivalent : {"adversary", "own"}
        The state the prediction starts from: the agent's emulation of the adversary's particle
        filter estimate (the letter) or the agent's own state estimate.
    nodes : {"nominal", "expected", "worst"}
        With uncertain nodes (``Plant.node_uncertainty``): plan with the nominal positions, the
        mean ``det J`` over ``node_draws`` drawn node sets, or their smooth maximum (the power
        mean of order ``worst_power``; :mod:`locsec.models.uncertain`). Without: no effect.
    node_draws : int
        Node sets ``K`` drawn for ``"expected"`` and ``"worst"``.
    worst_power : float
        Order ``q >= 1`` of the power mean of ``"worst"``.
    """

    alpha: float = 1.0
    d_max: float = np.inf
    certainty_equivalent: CertaintyEquivalent = "adversary"
    nodes: str = "nominal"
    node_draws: int = 16
    worst_power: float = 16.0

    def __post_init__(self) -> None:
        if isinstance(self.alpha, bool) or not np.isfinite(self.alpha) or self.alpha < 0:
            raise ValidationError("alpha", self.alpha, "must be a finite number >= 0")
        if np.isnan(self.d_max) or self.d_max < 0:
            raise ValidationError("d_max", self.d_max, "must be >= 0 (inf for none)")
        if self.certainty_equivalent not in ("adversary", "own"):
            raise ValidationError(
                "certainty_equivalent",
                self.certainty_equivalent,
                "must be 'adversary' or 'own'",
            )
        require_finite("alpha", self.alpha)
        if self.nodes not in ("nominal", "expected", "worst"):
            raise ValidationError("nodes", self.nodes, "must be 'nominal', 'expected' or 'worst'")
        draws = self.node_draws
        if isinstance(draws, bool) or not isinstance(draws, int | np.integer) or not 1 <= draws:
            raise ValidationError("node_draws", draws, "must be a positive integer")
        if draws > 4096:
            raise ValidationError("node_draws", draws, "must be at most 4096")
        power = self.worst_power
        if isinstance(power, bool) or not np.isfinite(power) or not 1 <= power <= 1024:
            raise ValidationError("worst_power", power, "must be a number in [1, 1024]")


class Controller(Protocol):
    """A secrecy controller: ``delta_t`` from the certainty-equivalent state, batched over runs."""

    # Read-only in the protocol: the controllers are frozen dataclasses.
    @property
    def name(self) -> str: ...

    @property
    def settings(self) -> ControllerSettings: ...

    def decide(
        self,
        plant: Plant,
        t: int,
        x_ce: FloatArray,
        nominal: FloatArray,
        rng: RandomSource,
        memory: Any = None,
        belief: Any = None,
    ) -> Decision:
        """Change ``delta_t`` of shape ``(R, 2)`` for certainty-equivalent states ``(R, 4)``.

        ``belief`` is the emulated filter's :class:`~locsec.adversary.FilterState` (used only by
        controllers that average over it).
        """
        ...
