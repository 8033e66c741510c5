"""The crowd simulator: a batched world core and three shells over it.

* :func:`parallel_env` -- PettingZoo ``ParallelEnv`` (one world, k robots);
* :class:`VectorEnv` -- B worlds at once with auto-reset (the trainer's interface);
* ``gymnasium.make("multiprox/CrowdNav-v0")`` -- the single-robot Gymnasium env;
* :class:`MultiproxTorchRLEnv` -- B worlds as one batched TorchRL env (imported on first use, so
  torchrl stays optional: ``multiprox.env.torchrl_env``).
"""

import gymnasium as _gym

from multiprox.env.parallel_env import MultiproxParallelEnv, parallel_env
from multiprox.env.vector_env import VectorEnv

if "multiprox/CrowdNav-v0" not in _gym.registry:
    _gym.register(
        id="multiprox/CrowdNav-v0", entry_point="multiprox.env.gym_env:CrowdNavEnv", max_episode_steps=None
    )

__all__ = ["parallel_env", "MultiproxParallelEnv", "VectorEnv", "MultiproxTorchRLEnv"]


def __getattr__(name):
    if name == "MultiproxTorchRLEnv":  # lazily: torchrl is an optional dependency
        from multiprox.env.torchrl_env import MultiproxTorchRLEnv

        return MultiproxTorchRLEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
