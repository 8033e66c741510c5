"""The crowd simulator: a batched world core and three shells over it.

* :func:`parallel_env` -- PettingZoo ``ParallelEnv`` (one world, k robots);
* :class:`VectorEnv` -- B worlds at once with auto-reset (the trainer's interface);
* ``gymnasium.make("multiprox/CrowdNav-v0")`` -- the single-robot Gymnasium env;
* :class:`MultiproxTorchRLEnv` -- B worlds as one batched TorchRL env (torchrl stays optional:
  ``multiprox.env.torchrl_env``).

The shells are imported on first use: importing a leaf of this package (the scenarios, the
social-force bound, which the config checks) runs this file, and the shells import the world,
which imports the config; importing them here would close that circle at run time.
"""

import sys
import types

import gymnasium as _gym

if "multiprox/CrowdNav-v0" not in _gym.registry:
    _gym.register(
        id="multiprox/CrowdNav-v0", entry_point="multiprox.env.gym_env:CrowdNavEnv", max_episode_steps=None
    )

__all__ = ["parallel_env", "MultiproxParallelEnv", "VectorEnv", "MultiproxTorchRLEnv"]


class _Package(types.ModuleType):
    """``parallel_env`` names a submodule and the function it defines; the package attribute is
    the function (the import system binds the submodule to it when first loaded: ignored)."""

    @property
    def parallel_env(self):
        from multiprox.env.parallel_env import parallel_env

        return parallel_env

    @parallel_env.setter
    def parallel_env(self, value) -> None:
        pass


sys.modules[__name__].__class__ = _Package


def __getattr__(name):
    if name == "MultiproxParallelEnv":
        from multiprox.env.parallel_env import MultiproxParallelEnv

        return MultiproxParallelEnv
    if name == "VectorEnv":
        from multiprox.env.vector_env import VectorEnv

        return VectorEnv
    if name == "MultiproxTorchRLEnv":  # torchrl is an optional dependency
        from multiprox.env.torchrl_env import MultiproxTorchRLEnv

        return MultiproxTorchRLEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
