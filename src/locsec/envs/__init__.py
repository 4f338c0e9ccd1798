"""Gymnasium environments on locsec's rollout (the ``gym`` extra: ``pip install 'locsec[gym]'``).

``import locsec.envs`` registers ``locsec/Secrecy-v0`` with Gymnasium when it is installed::

    import gymnasium
    import locsec.envs  # noqa: F401  (registers the environment)

    env = gymnasium.make("locsec/Secrecy-v0", scenario="letter")
    obs, info = env.reset(seed=0)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())

    envs = gymnasium.make_vec(
        "locsec/Secrecy-v0", num_envs=256, vectorization_mode="vector_entry_point",
        scenario="scenarios/waypoints.toml", n_particles=200,
    )

``gymnasium.make("locsec.envs:locsec/Secrecy-v0")`` imports this module itself.

- :class:`SecrecyEnv` (:mod:`locsec.envs.secrecy`): one episode; spaces, reward, seeding.
- :class:`SecrecyVectorEnv` (:mod:`locsec.envs.vector`): ``B`` episodes as one batched rollout.
- :class:`ControllerPolicy` (:mod:`locsec.envs.baselines`): a locsec controller (``taylor``,
  ``horizon``, ...) as a policy ``observation -> action`` on either.
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

__all__ = ["ENV_ID", "ControllerPolicy", "SecrecyEnv", "SecrecyVectorEnv"]

#: The registered environment id.
ENV_ID = "locsec/Secrecy-v0"

gymnasium: ModuleType | None
try:
    import gymnasium
except ImportError:  # the gym extra is not installed: the names below explain how to get it
    gymnasium = None

if gymnasium is not None:
    from locsec.envs.baselines import ControllerPolicy
    from locsec.envs.secrecy import SecrecyEnv
    from locsec.envs.vector import SecrecyVectorEnv

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point="locsec.envs.secrecy:SecrecyEnv",
            vector_entry_point="locsec.envs.vector:SecrecyVectorEnv",
            kwargs={"scenario": "letter"},
        )
else:

    def __getattr__(name: str) -> Any:
        if name in __all__ and name != "ENV_ID":
            raise ImportError(
                f"locsec.envs.{name} needs Gymnasium: pip install 'locsec[gym]' "
                "(or pip install gymnasium)"
            )
        raise AttributeError(f"module 'locsec.envs' has no attribute {name!r}")
