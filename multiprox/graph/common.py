"""Shared pieces of the two policy networks: observation layout, recurrent actor-critic base.

Both networks are ``encoder -> GRU -> (actor MLP, critic MLP)``; only the encoder differs. The
base class here owns the GRU, the heads, the learned log-std, the preset/override machinery and
the one-step / sequence forward passes, so the two networks cannot disagree about the recurrence.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, ClassVar

import torch
from torch import nn

from .gru import gru_sequence

# ---------------------------------------------------------------------------------------------
# Observation layout (produced by multiprox.env; see docs/networks.md)
# ---------------------------------------------------------------------------------------------
# one source: multiprox.contract (the env produces exactly this layout; tests/test_contract.py)
from multiprox.contract import (  # noqa: E402,F401
    EGO_COS,
    EGO_DIM,
    EGO_GX,
    EGO_GXR,
    EGO_GY,
    EGO_GYR,
    EGO_PX,
    EGO_PY,
    EGO_RADIUS,
    EGO_SIN,
    EGO_VPREF,
    EGO_VXR,
    EGO_VYR,
    HUMAN_DIM,
    OBS_KEYS,
    ROBOT_DIM,
)


def check_obs(obs: Mapping[str, torch.Tensor]) -> None:
    """Raise a ValueError naming the offending key if ``obs`` does not follow the contract."""
    for key in ("ego", "humans", "human_mask"):
        if key not in obs:
            raise ValueError(f"observation is missing key {key!r}")
    ego, humans, hmask = obs["ego"], obs["humans"], obs["human_mask"]
    if ego.dim() != 2 or ego.shape[-1] != EGO_DIM:
        raise ValueError(f"obs['ego'] must be (N, {EGO_DIM}), got {tuple(ego.shape)}")
    n = ego.shape[0]
    if humans.dim() != 3 or humans.shape[0] != n or humans.shape[-1] != HUMAN_DIM:
        raise ValueError(f"obs['humans'] must be (N, H, {HUMAN_DIM}), got {tuple(humans.shape)}")
    if tuple(hmask.shape) != tuple(humans.shape[:2]):
        raise ValueError(
            f"obs['human_mask'] must be (N, H) = {tuple(humans.shape[:2])}, got {tuple(hmask.shape)}"
        )
    if "robots" in obs:
        robots = obs["robots"]
        if robots.dim() != 3 or robots.shape[0] != n or robots.shape[-1] != ROBOT_DIM:
            raise ValueError(f"obs['robots'] must be (N, R, {ROBOT_DIM}), got {tuple(robots.shape)}")
        if "robot_mask" not in obs:
            raise ValueError("observation has 'robots' but no 'robot_mask'")
        if tuple(obs["robot_mask"].shape) != tuple(robots.shape[:2]):
            raise ValueError(
                f"obs['robot_mask'] must be (N, R) = {tuple(robots.shape[:2])}, "
                f"got {tuple(obs['robot_mask'].shape)}"
            )


def masked_entities(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Zero the rows of ``x (N, L, D)`` where ``mask (N, L)`` is False (also removes NaN/inf)."""
    return torch.where(mask.to(torch.bool).unsqueeze(-1), x, torch.zeros((), dtype=x.dtype, device=x.device))


class Packing:
    """The present entities of a padded set ``mask (M, L)``, in their original order.

    Per-entity layers (MLPs, projections) only need to run on the present entities: ``pack``
    takes them out as one flat ``(n, ...)`` tensor. Attention needs them per row: ``pad`` lays a
    flat tensor out as ``(M, W, ...)`` with every row's entities moved to its front and ``W`` the
    largest count of the batch (``self.mask`` marks the real slots; the rest are zeros). Moving
    entities changes nothing under masked attention (padding gets weight exactly 0), so the
    encoders give the padded computation's outputs up to float rounding, for a fraction of the
    work when few slots are filled (about a third of the 15 human slots in a crowd).
    ``scatter`` maps ``(M, W, ...)`` back to the original ``(M, L, ...)`` layout (zeros at absent
    slots). All index maps are built once per forward pass; on an accelerator ``W`` costs one
    synchronisation.
    """

    def __init__(self, mask: torch.Tensor):
        mask = mask.to(torch.bool)
        self._mask = mask
        self.shape = tuple(mask.shape)
        m, n = self.shape
        device = mask.device
        counts = mask.sum(1)
        self.width = int(counts.max()) if m > 0 and n > 0 else 0
        self.src = mask.reshape(-1).nonzero().squeeze(1)  # (n,) into M*L
        slot = mask.cumsum(1) - 1
        row = torch.arange(m, device=device).unsqueeze(1) * self.width
        self.dst = (row + slot)[mask]  # (n,) into M*W
        self.mask = torch.arange(self.width, device=device) < counts.unsqueeze(1)  # (M, W)
        self.counts = counts
        self.starts = counts.cumsum(0) - counts  # (M,) flat index of each row's first entity
        self.rows = torch.arange(m, device=device).repeat_interleave(counts)  # (n,) row of each

    #: :meth:`groups` leaves batches below this many rows x width^2 in one group
    min_group_work: int = 16384

    def row_split(self, min_saving: float = 0.3) -> list[torch.Tensor] | None:
        """The row indices of two groups (narrow, wide) split at the entity count that minimises
        rows x width^2 (the self-attention work with each group padded to its own width), or
        None when that saves less than ``min_saving`` or the batch is below
        :attr:`min_group_work`. Crowds are skewed (a third of 15 slots filled on average, but
        some rows full), so most rows can attend over a much narrower padded width; a rollout
        step's few rows are not worth splitting."""
        m, w = self.shape[0], self.width
        if m == 0 or w <= 2 or m * w * w < self.min_group_work:
            return None
        hist = torch.bincount(self.counts, minlength=w + 1).cpu()
        below = hist.cumsum(0)  # rows with count <= c
        c = torch.arange(w + 1)
        cost = below * c.clamp(min=1) ** 2 + (m - below) * w * w
        best = int(cost[:w].argmin())
        if float(cost[best]) > (1.0 - min_saving) * m * w * w:
            return None
        narrow = self.counts <= best
        return [narrow.nonzero().squeeze(1), (~narrow).nonzero().squeeze(1)]

    def groups(self, min_saving: float = 0.3) -> list[tuple[Packing, torch.Tensor | None]]:
        """:meth:`row_split` as ``[(packing, entities)]``: each group's own :class:`Packing` (its
        rows in their original order, its own width) and the indices of its entities in this
        packing's flat list; ``[(self, None)]`` when the rows are not split."""
        split = self.row_split(min_saving)
        if split is None:
            return [(self, None)]
        out = []
        for rows in split:
            in_group = torch.zeros(self.shape[0], dtype=torch.bool, device=rows.device)
            in_group[rows] = True
            ents = in_group[self.rows].nonzero().squeeze(1)  # entities whose row is in the group
            out.append((Packing(self._mask.index_select(0, rows)), ents))
        return out

    def pack(self, x: torch.Tensor) -> torch.Tensor:
        """``(M, L, ...)`` -> the present entities ``(n, ...)``."""
        return x.reshape(-1, *x.shape[2:]).index_select(0, self.src)

    def pad(self, y: torch.Tensor) -> torch.Tensor:
        """Flat ``(n, ...)`` -> ``(M, W, ...)``, zeros in the empty slots."""
        m = self.shape[0]
        out = y.new_zeros(m * self.width, *y.shape[1:])
        return out.index_copy_(0, self.dst, y).reshape(m, self.width, *y.shape[1:])

    def unpad(self, z: torch.Tensor) -> torch.Tensor:
        """``(M, W, ...)`` -> the flat ``(n, ...)`` entities (inverse of :meth:`pad`)."""
        return z.reshape(-1, *z.shape[2:]).index_select(0, self.dst)

    def gather(self, x: torch.Tensor) -> torch.Tensor:
        """``(M, L, ...)`` -> ``(M, W, ...)`` (``pad(pack(x))``)."""
        return self.pad(self.pack(x))

    def scatter(self, z: torch.Tensor) -> torch.Tensor:
        """``(M, W, ...)`` -> ``(M, L, ...)`` in the original layout, zeros at absent slots."""
        m, n = self.shape
        flat = self.unpad(z)
        out = flat.new_zeros(m * n, *flat.shape[1:])
        return out.index_copy_(0, self.src, flat).reshape(m, n, *flat.shape[1:])


def init_linear(layer: nn.Linear, gain: float = 1.0) -> nn.Linear:
    nn.init.orthogonal_(layer.weight, gain=gain)
    if layer.bias is not None:
        nn.init.zeros_(layer.bias)
    return layer


def mlp(
    sizes: list[int],
    activation: type[nn.Module] = nn.ReLU,
    last_activation: bool = True,
    orthogonal_gain: float | None = None,
) -> nn.Sequential:
    """Linear layers ``sizes[0] -> ... -> sizes[-1]``, activation after each (or all but last)."""
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        lin = nn.Linear(sizes[i], sizes[i + 1])
        if orthogonal_gain is not None:
            init_linear(lin, orthogonal_gain)
        layers.append(lin)
        if last_activation or i < len(sizes) - 2:
            layers.append(activation())
    return nn.Sequential(*layers)


def flatten_time(obs_seq: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """(T, N, ...) -> (T*N, ...) for every tensor of an observation dict."""
    return {k: v.reshape(v.shape[0] * v.shape[1], *v.shape[2:]) for k, v in obs_seq.items()}


# ---------------------------------------------------------------------------------------------
# Recurrent actor-critic base
# ---------------------------------------------------------------------------------------------
COMMON_DEFAULTS: dict[str, Any] = {
    "hidden_size": 64,  # GRU hidden size
    "head_hidden": 64,  # width of the actor / critic MLP layers
    "head_layers": 2,  # number of tanh layers in each head
    "log_std_init": -0.5,  # initial log-std of the diagonal Gaussian (std ~ 0.61 m/s)
}


class RecurrentGraphPolicy(nn.Module):
    """``encode(obs) -> GRU -> actor mean (2) / critic value``; subclasses implement ``encode``.

    Subclasses define ``name``, ``PRESETS`` (preset name -> dict of sizes) and ``_build_encoder``
    which builds the encoder and returns its output width.
    """

    name = "base"
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {}
    #: Run the per-entity layers on the present entities only (:class:`Packing`); False runs
    #: them on every padded slot (the reference computation: same outputs up to rounding).
    pack_entities: bool = True
    #: With gradients on, run the GRU over a sequence as one autograd node
    #: (:mod:`multiprox.graph.gru`: same maths, fewer ops); False loops ``nn.GRUCell``.
    sequence_gru: bool = True

    def __init__(self, preset: str = "small", critic_state_dim: int = 0, **size_overrides: Any):
        super().__init__()
        if preset not in self.PRESETS:
            raise ValueError(
                f"unknown preset {preset!r} for {type(self).__name__}; choose from {sorted(self.PRESETS)}"
            )
        sizes = {**COMMON_DEFAULTS, **self.PRESETS[preset]}
        for key, value in size_overrides.items():
            if key not in sizes:
                raise TypeError(
                    f"{type(self).__name__}: unknown size override {key!r}; valid keys are {sorted(sizes)}"
                )
            sizes[key] = value
        critic_state_dim = int(critic_state_dim)
        if critic_state_dim < 0:
            raise ValueError(f"critic_state_dim must be >= 0, got {critic_state_dim}")
        self.preset = preset
        self.critic_state_dim = critic_state_dim
        self.sizes = sizes

        in_dim = self._build_encoder(sizes)
        self.hidden_size = int(sizes["hidden_size"])
        self.gru = nn.GRUCell(in_dim, self.hidden_size)
        for name, p in self.gru.named_parameters():
            if "weight" in name:
                nn.init.orthogonal_(p)
            else:
                nn.init.zeros_(p)
        width, depth = int(sizes["head_hidden"]), int(sizes["head_layers"])
        gain = math.sqrt(2.0)
        self.actor = mlp([self.hidden_size] + [width] * depth, nn.Tanh, orthogonal_gain=gain)
        self.critic = mlp(
            [self.hidden_size + critic_state_dim] + [width] * depth, nn.Tanh, orthogonal_gain=gain
        )
        self.mean_head = init_linear(nn.Linear(width, 2), gain=0.01)
        self.value_head = init_linear(nn.Linear(width, 1), gain=1.0)
        self.log_std = nn.Parameter(torch.full((2,), float(sizes["log_std_init"])))

    # -- to implement ---------------------------------------------------------------------------
    def _build_encoder(self, sizes: dict[str, Any]) -> int:  # pragma: no cover - abstract
        raise NotImplementedError

    def encode(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:  # pragma: no cover
        """Observation dict of ``(M, ...)`` tensors -> GRU input ``(M, in_dim)``."""
        raise NotImplementedError

    # -- public API -------------------------------------------------------------------------------
    def config(self) -> dict[str, Any]:
        """Constructor arguments: ``type(net)(**net.config())`` rebuilds the same architecture."""
        return {"preset": self.preset, "critic_state_dim": self.critic_state_dim, **self.sizes}

    def initial_hidden(self, n: int, device: torch.device | str | None = None) -> torch.Tensor:
        if device is None:
            device = self.log_std.device
        return torch.zeros(n, self.hidden_size, device=device, dtype=self.log_std.dtype)

    def set_progress(self, frac: float) -> None:
        """Training progress in [0, 1]; a no-op unless a subclass anneals something."""

    def extra_obs_spec(self, num_humans: int, num_other_robots: int) -> dict:
        """Random inputs the network draws per forward pass and takes as extra observation keys
        (name -> (shape without the row axis, dtype)), so that a rollout can store them and the
        update re-use them; none by default (MultiSoc: its Gumbel noise)."""
        return {}

    def draw_extras(self, obs: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Draw the :meth:`extra_obs_spec` inputs for one forward pass (train mode)."""
        return {}

    def distribution(self, mean: torch.Tensor) -> torch.distributions.Normal:
        """Diagonal Gaussian with the state-independent std ``exp(log_std)``."""
        return torch.distributions.Normal(mean, self.log_std.exp().expand_as(mean))

    def num_parameters(self) -> int:
        return sum(p.numel() for p in self.parameters())

    def forward(
        self,
        obs: Mapping[str, torch.Tensor],
        h: torch.Tensor,
        reset: torch.Tensor,
        state: torch.Tensor | None = None,
    ):
        """One step. Returns mean ``(N, 2)``, value ``(N,)``, new hidden ``(N, hidden_size)``."""
        self._check_state(state)
        x = self.encode(obs)
        h = self._gru_step(x, h, reset)
        mean, value = self._heads(h, state)
        return mean, value, h

    def forward_sequence(
        self,
        obs_seq: Mapping[str, torch.Tensor],
        h0: torch.Tensor,
        resets: torch.Tensor,
        state_seq: torch.Tensor | None = None,
    ):
        """T steps: encoders on all T*N samples at once, the GRU looped over time.

        Returns means ``(T, N, 2)``, values ``(T, N)`` and the last hidden ``(N, hidden_size)``.
        """
        self._check_state(state_seq)
        t, n = resets.shape[:2]
        x = self.encode(flatten_time(obs_seq)).reshape(t, n, -1)
        if self.sequence_gru and torch.is_grad_enabled() and t > 0:
            # the update's path: the whole recurrence as one autograd node (equal up to rounding)
            hidden = gru_sequence(self.gru, x, h0, resets)
            h = hidden[-1]
            hidden = hidden.reshape(t * n, -1)
        else:
            h = h0
            hs = []
            # unbind, not x[i]: each select's backward would fill a full (T, N, in) zero tensor
            for x_t, reset_t in zip(x.unbind(0), resets.unbind(0)):
                h = self._gru_step(x_t, h, reset_t)
                hs.append(h)
            hidden = torch.stack(hs, 0).reshape(t * n, -1)
        state = None if state_seq is None else state_seq.reshape(t * n, state_seq.shape[-1])
        mean, value = self._heads(hidden, state)
        return mean.reshape(t, n, 2), value.reshape(t, n), h

    # -- internals --------------------------------------------------------------------------------
    def _check_state(self, state: torch.Tensor | None) -> None:
        if self.critic_state_dim > 0 and state is None:
            raise ValueError(
                f"{type(self).__name__} was built with critic_state_dim="
                f"{self.critic_state_dim}: pass the global state"
            )
        if self.critic_state_dim > 0 and state is not None and state.shape[-1] != self.critic_state_dim:
            raise ValueError(
                f"state has {state.shape[-1]} features, expected critic_state_dim={self.critic_state_dim}"
            )

    def _gru_step(self, x: torch.Tensor, h: torch.Tensor, reset: torch.Tensor) -> torch.Tensor:
        # where() rather than a multiply, so a stale non-finite hidden cannot leak through a reset
        restart = reset.to(torch.bool).reshape(-1, 1)
        h = torch.where(restart, torch.zeros((), dtype=h.dtype, device=h.device), h)
        return self.gru(x, h)

    def _heads(self, h: torch.Tensor, state: torch.Tensor | None):
        mean = self.mean_head(self.actor(h))
        if state is None or self.critic_state_dim == 0:
            critic_in = h
        else:
            critic_in = torch.cat([h, state.to(h.dtype)], dim=-1)
        value = self.value_head(self.critic(critic_in)).squeeze(-1)
        return mean, value
