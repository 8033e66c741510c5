"""PPO / MAPPO training: policy wrapper, rollout buffer, update, trainer, checkpoints.

    from multiprox.mappo import train, load_policy
    summary = train(cfg, "runs/NAME")
    policy, cfg = load_policy("runs/NAME")

See docs/training.md.
"""

from multiprox.mappo.buffer import RolloutBuffer, compute_gae
from multiprox.mappo.checkpoint import CheckpointError, load_checkpoint, load_policy, save_checkpoint
from multiprox.mappo.policy import Policy, build_network, obs_to_torch
from multiprox.mappo.ppo import ValueNormalizer, ppo_update


def train(cfg, out_dir, resume=False, max_updates=None):
    """See :func:`multiprox.mappo.trainer.train` (imported lazily: it pulls in the env)."""
    from multiprox.mappo.trainer import train as _train

    return _train(cfg, out_dir, resume=resume, max_updates=max_updates)


__all__ = [
    "Policy",
    "build_network",
    "obs_to_torch",
    "RolloutBuffer",
    "compute_gae",
    "ValueNormalizer",
    "ppo_update",
    "train",
    "save_checkpoint",
    "load_checkpoint",
    "load_policy",
    "CheckpointError",
]
