"""PettingZoo ``ParallelEnv`` shell over one world (B = 1).

Agents are ``robot_0 .. robot_{k-1}``. A robot that collides or reaches its goal is terminated and
leaves ``agents`` (and the world); the episode ends when no robot is left, or at the time limit,
where every remaining robot is truncated. Observations are flat float32 vectors with the layout of
:func:`multiprox.env.sensing.flatten_obs`; ``unflatten(obs)`` gives the structured dict back.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from multiprox.config import ConfigLike, load_config
from multiprox.env.sensing import OBS_BOUND, flat_obs_dim, flatten_obs, unflatten_obs
from multiprox.env.vector_env import env_overrides
from multiprox.env.world import OUTCOME_NAMES, World


def check_action(agent: str, action, v_pref: float) -> np.ndarray:
    """Validate one robot's action: shape (2,), finite. Returns float64 (2,)."""
    a = np.asarray(action, dtype=np.float64)
    if a.shape != (2,):
        raise ValueError(f"action for {agent} must have shape (2,), got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"non-finite action for {agent}: {a.tolist()}")
    return a


def agent_info(res, b: int, k: int, world: World) -> dict:
    terms = {name: float(v[b, k]) for name, v in res.reward_terms.items()}
    info = {"reward_terms": terms,
            "num_detected_humans": int(world.sensed.human_detected[b, k].sum())}
    if res.outcome[b, k]:
        info["outcome"] = OUTCOME_NAMES[int(res.outcome[b, k])]
    return info


class MultiproxParallelEnv(ParallelEnv):
    metadata = {"name": "multiprox_v0", "render_modes": ["human", "rgb_array"], "render_fps": 4,
                "is_parallelizable": True}

    def __init__(self, config: ConfigLike = None, render_mode: str | None = None, **overrides):
        if render_mode not in (None, "human", "rgb_array"):
            raise ValueError(f"render_mode must be None, 'human' or 'rgb_array', got {render_mode!r}")
        self.cfg = load_config(config, env_overrides(**overrides))
        self.render_mode = render_mode
        self.world = World(self.cfg, 1)
        K, H = self.world.K, self.world.H
        self.possible_agents = [f"robot_{k}" for k in range(K)]
        self.agents: list[str] = []
        self._index = {a: k for k, a in enumerate(self.possible_agents)}
        vp = float(self.cfg.env.robots.v_pref)
        self._obs_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (flat_obs_dim(H, K - 1),), np.float32)
        self._act_space = spaces.Box(-vp, vp, (2,), np.float32)
        self.state_space = spaces.Box(-np.inf, np.inf, (self.world.state_dim,), np.float32)
        self._viewer = None

    def observation_space(self, agent):
        return self._obs_space  # one shared space object: identical for every robot

    def action_space(self, agent):
        return self._act_space

    def unflatten(self, obs: np.ndarray) -> dict:
        return unflatten_obs(obs, self.world.H, self.world.K - 1)

    def _obs(self, agents):
        flat = flatten_obs(self.world.observations())[0]
        return {a: flat[self._index[a]] for a in agents}

    def reset(self, seed=None, options=None):
        self.world.reset(seed)
        self.agents = list(self.possible_agents)
        obs = self._obs(self.agents)
        infos = {a: {} for a in self.agents}
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        K = self.world.K
        a = np.zeros((1, K, 2))
        for agent, act in actions.items():
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
            if agent not in self.agents:
                raise ValueError(f"action given for {agent}, which is not alive (terminated or truncated)")
            a[0, self._index[agent]] = check_action(agent, act, self.cfg.env.robots.v_pref)
        missing = [ag for ag in self.agents if ag not in actions]
        if missing:
            raise ValueError(f"no action given for live agent(s) {missing}")
        res = self.world.step(a)
        live = self.agents
        obs = self._obs(live)
        rewards = {ag: float(res.reward[0, self._index[ag]]) for ag in live}
        terms = {ag: bool(res.terminated[0, self._index[ag]]) for ag in live}
        truncs = {ag: bool(res.truncated[0, self._index[ag]]) for ag in live}
        infos = {ag: agent_info(res, 0, self._index[ag], self.world) for ag in live}
        self.agents = [ag for ag in live if not (terms[ag] or truncs[ag])]
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terms, truncs, infos

    def state(self) -> np.ndarray:
        return self.world.global_state()[0]

    def render(self):
        from multiprox.env.render import render_mode_output

        out, self._viewer = render_mode_output(self.world, self.render_mode, self._viewer)
        return out

    def close(self):
        if self._viewer is not None:
            import matplotlib.pyplot as plt

            plt.close(self._viewer[0])
            self._viewer = None


def parallel_env(config: ConfigLike = None, render_mode: str | None = None, **overrides) -> MultiproxParallelEnv:
    """The PettingZoo parallel environment. ``config``: a Config, a YAML path or None;
    overrides such as ``scenario="corridor"``, ``num_robots=3``, ``num_humans=15``."""
    return MultiproxParallelEnv(config, render_mode=render_mode, **overrides)
