"""locsec's controllers as baseline policies on the Gymnasium environments.

:class:`ControllerPolicy` maps an observation to an action with a controller of
:mod:`locsec.control` (``taylor``, the letter's P2 (13); ``horizon``; ``exact``; ``expected``;
``random``; ``nominal``), exactly as :func:`locsec.sim.rollout.rollout` calls it::

    decision = controller.decide(plant, t, x_ce, pi_t, rng, memory, belief)

with ``x_ce`` the observation's ``adversary`` entry (the emulated estimate, the letter's
certainty equivalence) or its ``own`` entry (``certainty_equivalent = "own"``), ``pi_t`` its
``nominal`` entry, ``memory`` the controller's warm start carried from step to step of the
episode, ``belief`` the environment's emulated filter state (the agent's own emulation, used by
the belief-averaging controllers only) and ``rng`` the environment's controller stream (the
rollout's). So an episode of ``ControllerPolicy(env, "taylor")`` on ``reset(seed=s)`` is the run
of ``rollout(plant, taylor, ...)`` with seed ``s`` (while its deltas stay inside the action box).
It works on :class:`~locsec.envs.SecrecyEnv` (one observation) and on
:class:`~locsec.envs.SecrecyVectorEnv` (a batch: one batched decision for every episode).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from locsec.control.base import Controller
from locsec.envs.secrecy import SecrecyEnv
from locsec.envs.vector import SecrecyVectorEnv
from locsec.errors import ValidationError

__all__ = ["ControllerPolicy"]

FloatArray = NDArray[np.float64]


class ControllerPolicy:
    """A locsec controller acting as a policy ``observation -> action`` (module docstring).

    Parameters
    ----------
    env : SecrecyEnv or SecrecyVectorEnv (or a wrapper of one)
        The environment the policy acts on (its plant, emulated belief and controller stream).
    controller : str or Controller
        A controller name of :data:`locsec.control.registry.CONTROLLERS`, built by the
        environment's scenario (``Scenario.build_controller``, with the environment's
        ``alpha``), or a controller object.
    rng : numpy.random.Generator, optional
        The controller's random stream (default: the environment's, the rollout's stream).
    **options
        Controller options when ``controller`` is a name (e.g. ``horizon=10``).
    """

    def __init__(
        self,
        env: Any,
        controller: str | Controller = "taylor",
        *,
        rng: np.random.Generator | None = None,
        **options: Any,
    ) -> None:
        base = getattr(env, "unwrapped", env)
        if not isinstance(base, SecrecyEnv | SecrecyVectorEnv):
            raise ValidationError(
                "env", type(env).__name__, "must be a SecrecyEnv or SecrecyVectorEnv"
            )
        self.env = base
        if isinstance(controller, str):
            controller = base.setup.scenario.build_controller(name=controller, **options)
        elif options:
            raise ValidationError("options", options, "are only for a controller given by name")
        from locsec.sim.rollout import planning_plant

        # With uncertain nodes and controller.nodes = expected|worst: the rollout's node draws.
        self.plant = planning_plant(base.setup.plant, controller)
        if not callable(getattr(controller, "decide", None)):
            raise ValidationError("controller", controller, "must have a decide method")
        self.controller = controller
        self.name = str(getattr(controller, "name", type(controller).__name__))
        self._rng = rng
        self._memory: Any = None

    def reset(self) -> None:
        """Forget the warm start (done by itself at every ``t = 0``)."""
        self._memory = None

    def __call__(self, observation: dict[str, Any]) -> FloatArray:
        """The action ``delta_t`` (shape ``(2,)``, or ``(B, 2)`` for a batch of observations)."""
        own = np.asarray(observation["own"], dtype=float)
        batched = own.ndim == 2
        t = int(np.asarray(observation["t"]).reshape(-1)[0])
        if t == 0:
            self._memory = None
        runs = own.shape[0] if batched else 1
        if t >= self.plant.steps:  # a finished episode: the action is ignored (autoreset)
            return np.zeros((runs, 2) if batched else 2)
        source = (
            "adversary" if self.controller.settings.certainty_equivalent == "adversary" else "own"
        )
        x_ce = np.asarray(observation[source], dtype=float).reshape(runs, 4)
        nominal = np.asarray(observation["nominal"], dtype=float).reshape(runs, 2)
        rng = self._rng if self._rng is not None else self.env.controller_rng
        decision = self.controller.decide(
            self.plant,
            t,
            x_ce,
            nominal,
            rng,
            self._memory,
            self.env.emulated_belief,
        )
        self._memory = decision.memory
        delta = np.asarray(decision.delta, dtype=float)
        return delta if batched else delta[0].copy()
