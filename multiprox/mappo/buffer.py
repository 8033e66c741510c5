"""Rollout storage and generalised advantage estimation with per-robot episode boundaries.

Layout: T = ``train.rollout_steps`` steps of N = B*K robot rows (row ``b*K + k`` is robot k of
world b). Step t stores what the policy saw and did *before* the env step t and what the step
returned:

* ``obs`` (T, N, ...), ``state`` (T, N, S) global state of the row's world (centralised critic),
* ``actions`` (T, N, 2), ``log_probs``, ``values`` (reward units), ``values_raw`` (the critic's
  raw output, normalised when value normalisation is on),
* ``rewards``, ``terminated``, ``truncated`` (T, N), ``final_values`` (T, N): V(final_obs) of the
  rows truncated at t (the time limit), 0 elsewhere,
* ``acting`` (T, N): the robot was active at step t -- its transition is real. Robots that
  finished earlier in their world's episode are not acting until the world resets; their rows
  add nothing to GAE or to any loss,
* ``resets`` (T, N): the row starts a new episode at step t (first step of the run, or its world
  auto-reset after step t-1) -- the GRU hidden state is zeroed there,
* ``hidden`` (T/L, N, hidden): the recurrent state entering each chunk of L = ``chunk_len`` steps,
* ``next_value`` (N,): V(obs_T), the bootstrap after the last step.

Episode boundaries per row. A row's episode ends at the step where it terminates (collision or
goal: no bootstrap, the future is 0) or is truncated (time limit: bootstrap with V(final_obs), the
state it ended in, *not* the next row value, which already belongs to the world's next episode).
After the end the row is either idle (its world still runs other robots) or, if the world reset,
starts a new episode. In both cases nothing flows back across the boundary.
"""

from __future__ import annotations

import torch


def compute_gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    final_values: torch.Tensor,
    next_value: torch.Tensor,
    acting: torch.Tensor,
    terminated: torch.Tensor,
    truncated: torch.Tensor,
    gamma: float,
    gae_lambda: float,
):
    """GAE(lambda) over (T, N) arrays; returns ``advantages``, ``returns`` (0 where not acting).

    For an acting row at step t::

        next_v  = V(final_obs_t)           if truncated at t
                = 0                        if terminated at t
                = V_{t+1} (or next_value)  otherwise (the row acts at t+1 in the same episode)
        delta_t = r_t + gamma * next_v - V_t
        A_t     = delta_t + gamma * lambda * A_{t+1} * [episode continues]
    """
    T = rewards.shape[0]
    acting_f = acting.to(values.dtype)
    done = (terminated | truncated).to(values.dtype)
    adv = torch.zeros_like(values)
    last = torch.zeros_like(next_value)
    for t in reversed(range(T)):
        v_next = next_value if t == T - 1 else values[t + 1]
        v_next = torch.where(truncated[t], final_values[t], v_next)
        v_next = torch.where(terminated[t], torch.zeros_like(v_next), v_next)
        delta = rewards[t] + gamma * v_next - values[t]
        last = (delta + gamma * gae_lambda * (1.0 - done[t]) * last) * acting_f[t]
        adv[t] = last
    returns = (adv + values) * acting_f
    return adv, returns


class RolloutBuffer:
    """Fixed-size storage for one rollout of T steps x N rows (tensors on ``device``)."""

    def __init__(
        self,
        T: int,
        N: int,
        obs_spec: dict[str, tuple[tuple[int, ...], torch.dtype]],
        hidden_size: int,
        chunk_len: int,
        state_dim: int = 0,
        device="cpu",
    ):
        if T % chunk_len != 0:
            raise ValueError(f"rollout length {T} must be a multiple of chunk_len {chunk_len}")
        self.T, self.N, self.L = T, N, chunk_len
        self.num_chunks = T // chunk_len
        z = lambda *s, dtype=torch.float32: torch.zeros(*s, dtype=dtype, device=device)  # noqa: E731
        self.obs = {k: z(T, N, *shape, dtype=dt) for k, (shape, dt) in obs_spec.items()}
        self.state = z(T, N, state_dim) if state_dim > 0 else None
        self.actions = z(T, N, 2)
        self.log_probs = z(T, N)
        self.values = z(T, N)
        self.values_raw = z(T, N)
        self.rewards = z(T, N)
        self.final_values = z(T, N)
        self.acting = z(T, N, dtype=torch.bool)
        self.resets = z(T, N, dtype=torch.bool)
        self.terminated = z(T, N, dtype=torch.bool)
        self.truncated = z(T, N, dtype=torch.bool)
        self.hidden = z(self.num_chunks, N, hidden_size)
        self.next_value = z(N)
        self.advantages = z(T, N)
        self.returns = z(T, N)

    def insert_policy_step(
        self,
        t: int,
        obs: dict[str, torch.Tensor],
        state,
        h_in: torch.Tensor,
        reset: torch.Tensor,
        action,
        log_prob,
        value,
        value_raw,
    ) -> None:
        """What the policy saw and did before env step t (``h_in``: hidden entering step t)."""
        for k, v in obs.items():
            self.obs[k][t] = v
        if self.state is not None:
            self.state[t] = state
        if t % self.L == 0:
            self.hidden[t // self.L] = h_in
        self.resets[t] = reset
        self.actions[t] = action
        self.log_probs[t] = log_prob
        self.values[t] = value
        self.values_raw[t] = value_raw

    def insert_env_step(self, t: int, reward, acting, terminated, truncated, final_value) -> None:
        self.rewards[t] = reward
        self.acting[t] = acting
        self.terminated[t] = terminated
        self.truncated[t] = truncated
        self.final_values[t] = final_value

    def compute_returns(self, next_value: torch.Tensor, gamma: float, gae_lambda: float) -> None:
        self.next_value.copy_(next_value)
        self.advantages, self.returns = compute_gae(
            self.rewards,
            self.values,
            self.final_values,
            self.next_value,
            self.acting,
            self.terminated,
            self.truncated,
            gamma,
            gae_lambda,
        )

    def chunked(self) -> dict:
        """All rollout data cut into sequence chunks: tensors (L, C*N, ...) where column
        ``c*N + n`` is chunk c of row n; ``hidden`` is (C*N, hidden), the state entering each."""
        L, C, N = self.L, self.num_chunks, self.N

        def cut(x: torch.Tensor) -> torch.Tensor:  # (T, N, ...) -> (L, C*N, ...)
            x = x.reshape(C, L, N, *x.shape[2:]).transpose(0, 1)
            return x.reshape(L, C * N, *x.shape[3:])

        out = {
            "obs": {k: cut(v) for k, v in self.obs.items()},
            "state": None if self.state is None else cut(self.state),
            "hidden": self.hidden.reshape(C * N, -1),
        }
        for name in (
            "actions",
            "log_probs",
            "values",
            "values_raw",
            "returns",
            "advantages",
            "acting",
            "resets",
        ):
            out[name] = cut(getattr(self, name))
        return out
