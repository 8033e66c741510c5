"""The stochastic policy: a diagonal Gaussian over the 2-D velocity action, on top of a network.

    net = build_network(cfg, state_dim=env.state_dim)
    policy = Policy(net)
    action, log_prob, value, h = policy.act(obs, h, reset, state=None, deterministic=False)
    log_prob, entropy, value = policy.evaluate_actions(obs_seq, h0, resets, actions, state_seq)

The mean comes from the network's actor head, the standard deviation is the network's learned,
state-independent ``exp(log_std)`` (2,). Actions are the raw Gaussian samples in the observation frame
(m/s): they are not squashed or clipped here -- the environment clips the norm to the robot's
``v_pref`` -- so the log-probabilities that PPO uses are those of the samples actually drawn.

Observations are dicts of torch tensors with the environment's keys (``ego``, ``humans``,
``human_mask``, ``robots``, ``robot_mask``) and the world and robot axes flattened into one row
axis N = B*K (:func:`obs_to_torch` does that for the env's numpy dicts).

``value`` is the critic head's raw output. With ``train.value_norm`` it lives in the normalised
space of :class:`multiprox.mappo.ppo.ValueNormalizer`; the trainer de-normalises it.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
import torch
from torch import nn

from multiprox.config import Config, ConfigError
from multiprox.graph import make_network


def build_network(cfg: Config, state_dim: int = 0) -> nn.Module:
    """The network named by ``cfg.policy`` (preset + size overrides).

    With ``cfg.train.critic == "centralised"`` the critic also sees the global state
    (``critic_state_dim = state_dim``); with ``"local"`` it sees the robot's own observation only.
    ``cfg.policy.log_std_init`` is used unless ``cfg.policy.sizes`` sets ``log_std_init`` itself.
    """
    critic_state_dim = int(state_dim) if cfg.train.critic == "centralised" else 0
    if cfg.train.critic == "centralised" and critic_state_dim <= 0:
        raise ValueError("train.critic = 'centralised' needs the environment's state_dim > 0")
    sizes = dict(cfg.policy.sizes)
    sizes.setdefault("log_std_init", cfg.policy.log_std_init)
    try:
        return make_network(
            cfg.policy.network, preset=cfg.policy.preset, critic_state_dim=critic_state_dim, **sizes
        )
    except (TypeError, ValueError, RuntimeError, AssertionError) as e:  # an unknown or invalid size
        raise ConfigError(f"policy.sizes = {cfg.policy.sizes!r}: {' '.join(str(e).split())}") from e


def obs_to_torch(
    obs: Mapping[str, np.ndarray], device: torch.device | str = "cpu", lead_dims: int = 2
) -> dict[str, torch.Tensor]:
    """Env observation dict with ``lead_dims`` leading axes (B, K) -> tensors with one row axis."""
    out = {}
    for k, v in obs.items():
        v = np.asarray(v)
        n = int(np.prod(v.shape[:lead_dims]))
        out[k] = torch.as_tensor(v.reshape(n, *v.shape[lead_dims:]), device=device)
    return out


class Policy(nn.Module):
    """Diagonal-Gaussian actor-critic around a recurrent graph network (AttnGraph / MultiSoc)."""

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net

    @property
    def hidden_size(self) -> int:
        return self.net.hidden_size

    @property
    def centralised(self) -> bool:
        return getattr(self.net, "critic_state_dim", 0) > 0

    def initial_hidden(self, n: int, device=None) -> torch.Tensor:
        return self.net.initial_hidden(n, device)

    def distribution(self, mean: torch.Tensor) -> torch.distributions.Normal:
        # validate_args=False: the same numbers without the argument checks (a few ops and a
        # host sync per call)
        return torch.distributions.Normal(mean, self.net.log_std.exp().expand_as(mean), validate_args=False)

    @torch.no_grad()
    def act(
        self,
        obs: Mapping[str, torch.Tensor],
        h: torch.Tensor,
        reset: torch.Tensor,
        state: torch.Tensor | None = None,
        deterministic: bool = False,
    ):
        """One step for N rows. Returns ``action (N, 2)``, ``log_prob (N,)``, ``value (N,)``,
        the new hidden ``(N, hidden)``. ``reset (N,)`` bool zeroes the hidden state of rows that
        start an episode. ``deterministic`` returns the mean (log_prob is still the mean's).

        ``state``: the global state per row (N, S), required iff the critic is centralised; for
        acting only (evaluation) any tensor of the right shape does, the actor never reads it.

        Random inputs the network draws (``net.draw_extras``: MultiSoc's Gumbel noise in train
        mode) are added to ``obs`` in place (unless already there), so a rollout that stores
        ``obs`` stores them and :meth:`evaluate_actions` re-uses them: the PPO ratio is then
        exactly 1 at theta = theta_old.
        """
        if state is None and self.centralised:
            state = torch.zeros(h.shape[0], self.net.critic_state_dim, dtype=h.dtype, device=h.device)
        if isinstance(obs, dict):  # random inputs of this pass (MultiSoc's Gumbel noise) go into
            for k, v in self.net.draw_extras(obs).items():  # obs, so that storing obs stores them
                obs.setdefault(k, v)
        mean, value, h = self.net(obs, h, reset, state)
        dist = self.distribution(mean)
        action = mean if deterministic else dist.sample()
        return action, dist.log_prob(action).sum(-1), value, h

    @torch.no_grad()
    def value(
        self,
        obs: Mapping[str, torch.Tensor],
        h: torch.Tensor,
        reset: torch.Tensor,
        state: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Critic output ``(N,)`` for one step (no sampling, no RNG use)."""
        return self.net(obs, h, reset, state)[1]

    def evaluate_actions(
        self,
        obs_seq: Mapping[str, torch.Tensor],
        h0: torch.Tensor,
        resets: torch.Tensor,
        actions: torch.Tensor,
        state_seq: torch.Tensor | None = None,
    ):
        """Re-run T steps from ``h0 (N, hidden)``; returns ``log_prob (T, N)``,
        ``entropy (T, N)`` and ``value (T, N)`` of the given ``actions (T, N, 2)``, with grad."""
        mean, value, _ = self.net.forward_sequence(obs_seq, h0, resets, state_seq)
        dist = self.distribution(mean)
        return dist.log_prob(actions).sum(-1), dist.entropy().sum(-1), value
