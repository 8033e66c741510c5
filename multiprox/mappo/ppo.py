"""The PPO / MAPPO update, readable top to bottom (CleanRL style, recurrent, masked).

One parameter set is shared by all robots (MAPPO with parameter sharing): every robot row of the
rollout is a sample of the same policy. With ``train.critic = "centralised"`` the critic also
reads the global state of the row's world (the network was built with ``critic_state_dim``).

Per update (``ppo_update``):

1. advantages are normalised over the *active* entries of the whole rollout;
2. value targets are the GAE returns, normalised by a running mean/std when
   ``train.value_norm`` (the normaliser is updated once per update, before the epochs);
3. the rollout is cut into sequence chunks of ``chunk_len`` steps per row; each chunk restarts
   the GRU from the hidden state stored at its first step (and resets it where an episode begins
   inside the chunk, as the rollout did);
4. ``epochs`` times, the chunks are shuffled and split into ``minibatches``; per minibatch:

       ratio   = exp(log pi(a|o) - log pi_old(a|o))
       L_pi    = mean_active( max(-A * ratio, -A * clip(ratio, 1-eps, 1+eps)) )
       L_v     = 0.5 * mean_active( (V - R)^2 )          (optionally clipped around V_old)
       L       = L_pi - entropy_coef * mean_active(H) + value_coef * L_v
       Adam step on L with the gradient norm clipped to max_grad_norm.

``mean_active`` is a masked mean over the robot-steps where the robot was acting: robots that had
already left their world add nothing to any loss.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from multiprox.config import TrainConfig
from multiprox.mappo.buffer import RolloutBuffer


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` over the entries where ``mask`` is true (0 if there are none)."""
    m = mask.to(x.dtype)
    return (x * m).sum() / m.sum().clamp_min(1.0)


class ValueNormalizer(nn.Module):
    """Running mean / std of the value targets (float64 buffers; saved with the model).

    The critic learns ``(R - mean) / std``; ``denormalize`` maps its output back to reward units.
    Moments are merged batch by batch (Chan et al.'s parallel algorithm), no PopArt rescaling.
    """

    def __init__(self, eps: float = 1e-5):
        super().__init__()
        self.eps = eps
        self.register_buffer("mean", torch.zeros((), dtype=torch.float64))
        self.register_buffer("var", torch.ones((), dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.detach().to(torch.float64).reshape(-1)
        if x.numel() == 0:
            return
        b_mean, b_var, b_count = x.mean(), x.var(unbiased=False), float(x.numel())
        if self.count == 0:
            self.mean.copy_(b_mean)
            self.var.copy_(b_var)
            self.count.fill_(b_count)
            return
        delta = b_mean - self.mean
        total = self.count + b_count
        m2 = self.var * self.count + b_var * b_count + delta * delta * self.count * b_count / total
        self.mean.add_(delta * b_count / total)
        self.var.copy_(m2 / total)
        self.count.copy_(total)

    @property
    def std(self) -> torch.Tensor:
        return torch.sqrt(self.var.clamp_min(self.eps))

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        return ((x - self.mean) / self.std).to(x.dtype)

    def denormalize(self, x: torch.Tensor) -> torch.Tensor:
        return (x * self.std + self.mean).to(x.dtype)


def make_optimizer(policy: nn.Module, lr: float, device: torch.device | str = "cpu") -> torch.optim.Adam:
    """The update's Adam (eps 1e-5). On the CPU and CUDA it is torch's fused kernel: one call per
    step for all parameters instead of a dozen ops per tensor (about 2 ms less per minibatch of
    the small networks on the CPU); the same maths, rounded in another order."""
    fused = torch.device(device).type in ("cpu", "cuda")
    return torch.optim.Adam(policy.parameters(), lr=lr, eps=1e-5, **({"fused": True} if fused else {}))


def minibatch_loss(policy, mb: dict, tc: TrainConfig, clip_value_loss: bool = False):
    """PPO loss of one minibatch of chunks (tensors (L, M, ...)); returns (loss, stats dict)."""
    mask = mb["acting"]
    new_logp, entropy, new_v = policy.evaluate_actions(
        mb["obs"], mb["hidden"], mb["resets"], mb["actions"], mb["state"]
    )
    # Inactive robot-steps may carry anything: keep their ratio at exactly 1 so no inf/NaN leaks.
    logratio = torch.where(mask, new_logp - mb["log_probs"], torch.zeros_like(new_logp))
    ratio = logratio.exp()
    adv = mb["advantages"]

    # clipped surrogate
    pg_loss1 = -adv * ratio
    pg_loss2 = -adv * torch.clamp(ratio, 1.0 - tc.clip, 1.0 + tc.clip)
    pg_loss = masked_mean(torch.max(pg_loss1, pg_loss2), mask)

    # value loss (targets already normalised when value normalisation is on)
    target = mb["targets"]
    v_err = (new_v - target) ** 2
    if clip_value_loss:
        old_v = mb["values_raw"]
        v_clipped = old_v + torch.clamp(new_v - old_v, -tc.clip, tc.clip)
        v_err = torch.max(v_err, (v_clipped - target) ** 2)
    v_loss = 0.5 * masked_mean(v_err, mask)

    ent = masked_mean(entropy, mask)
    loss = pg_loss - tc.entropy_coef * ent + tc.value_coef * v_loss

    with torch.no_grad():
        approx_kl = masked_mean((ratio - 1.0) - logratio, mask)
        clip_frac = masked_mean(((ratio - 1.0).abs() > tc.clip).to(ratio.dtype), mask)
    stats = {
        "loss": loss.detach(),
        "policy_loss": pg_loss.detach(),
        "value_loss": v_loss.detach(),
        "entropy": ent.detach(),
        "approx_kl": approx_kl,
        "clip_frac": clip_frac,
    }
    return loss, stats


def prepare_batch(
    buffer: RolloutBuffer, value_normalizer: ValueNormalizer | None = None, update_normalizer: bool = True
) -> dict:
    """Chunked rollout with normalised advantages and value targets."""
    data = buffer.chunked()
    mask = data["acting"]
    adv = data["advantages"]
    if mask.any():
        mean = masked_mean(adv, mask)
        var = masked_mean((adv - mean) ** 2, mask)
        adv = torch.where(mask, (adv - mean) / (var.sqrt() + 1e-8), torch.zeros_like(adv))
    data["advantages"] = adv
    if value_normalizer is not None:
        if update_normalizer:
            value_normalizer.update(data["returns"][mask])
        data["targets"] = value_normalizer.normalize(data["returns"])
    else:
        data["targets"] = data["returns"]
    return data


def select_chunks(data: dict, idx: torch.Tensor) -> dict:
    """Columns ``idx`` of every (L, C*N, ...) tensor; rows of ``hidden``."""
    mb = {k: (None if v is None else v[:, idx]) for k, v in data.items() if k not in ("obs", "hidden")}
    mb["obs"] = {k: v[:, idx] for k, v in data["obs"].items()}
    mb["hidden"] = data["hidden"][idx]
    return mb


def ppo_update(
    policy,
    optimizer: torch.optim.Optimizer,
    buffer: RolloutBuffer,
    tc: TrainConfig,
    value_normalizer: ValueNormalizer | None = None,
    clip_value_loss: bool = False,
) -> dict[str, float]:
    """``tc.epochs`` x ``tc.minibatches`` gradient steps on the rollout; returns mean stats
    (over the minibatches stepped) and ``ppo_steps``, the number of gradient steps taken: fewer
    when ``tc.target_kl`` stops the update early (a minibatch whose approximate KL exceeds
    1.5 x target_kl is not stepped, and the update ends there)."""
    data = prepare_batch(buffer, value_normalizer)
    n_chunks = data["hidden"].shape[0]
    mb_size = math.ceil(n_chunks / tc.minibatches)
    params = [p for p in policy.parameters() if p.requires_grad]
    sums: dict[str, torch.Tensor] = {}
    n = 0
    kl_limit = None if tc.target_kl is None else 1.5 * tc.target_kl
    stopped = False
    for _epoch in range(tc.epochs):
        if stopped:
            break
        perm = torch.randperm(n_chunks, device=data["hidden"].device)
        for start in range(0, n_chunks, mb_size):
            mb = select_chunks(data, perm[start : start + mb_size])
            loss, stats = minibatch_loss(policy, mb, tc, clip_value_loss)
            if kl_limit is not None and n > 0 and float(stats["approx_kl"]) > kl_limit:
                stopped = True  # one host sync per minibatch, only with target_kl set
                break
            optimizer.zero_grad()
            loss.backward()
            grad_norm = nn.utils.clip_grad_norm_(params, tc.max_grad_norm)
            optimizer.step()
            stats["grad_norm"] = grad_norm.detach()
            for k, v in stats.items():  # summed on the device: no synchronisation per minibatch
                v = v.detach().double()
                sums[k] = sums[k] + v if k in sums else v
            n += 1
    out = {k: float(v) / max(n, 1) for k, v in sums.items()}
    out["ppo_steps"] = float(n)
    out["explained_variance"] = explained_variance(buffer)
    return out


def explained_variance(buffer: RolloutBuffer) -> float:
    """1 - Var(R - V) / Var(R) over acting entries (values in reward units)."""
    m = buffer.acting
    if m.sum() < 2:
        return float("nan")
    y, v = buffer.returns[m], buffer.values[m]
    var_y = y.var(unbiased=False)
    if var_y <= 0:
        return float("nan")
    return float(1.0 - (y - v).var(unbiased=False) / var_y)
