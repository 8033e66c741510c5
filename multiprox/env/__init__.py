"""The crowd simulator: a batched world core and three shells over it.

* :func:`parallel_env` -- PettingZoo ``ParallelEnv`` (one world, k robots);
* :class:`VectorEnv` -- B worlds at once with auto-reset (the trainer's interface);
* ``gymnasium.make("multiprox/CrowdNav-v0")`` -- the single-robot Gymnasium env.
"""

import gymnasium as _gym

from multiprox.env.parallel_env import MultiproxParallelEnv, parallel_env
from multiprox.env.vector_env import VectorEnv

if "multiprox/CrowdNav-v0" not in _gym.registry:
    _gym.register(
        id="multiprox/CrowdNav-v0", entry_point="multiprox.env.gym_env:CrowdNavEnv", max_episode_steps=None
    )

__all__ = ["parallel_env", "MultiproxParallelEnv", "VectorEnv"]
