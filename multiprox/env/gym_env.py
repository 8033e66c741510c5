"""Single-robot Gymnasium shell (registered as ``multiprox/CrowdNav-v0``): the one-robot case
of the same world, for users of single-agent libraries."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from multiprox.config import ConfigLike, load_config
from multiprox.env.parallel_env import EpisodeLog, agent_info, check_action
from multiprox.env.sensing import OBS_BOUND, flat_obs_dim, unflatten_obs
from multiprox.env.vector_env import env_overrides
from multiprox.env.world import World


class CrowdNavEnv(gym.Env):
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 4}

    def __init__(self, config: ConfigLike = None, render_mode: str | None = None, **overrides):
        ov = env_overrides(**overrides)
        cfg = load_config(config, ov)
        if cfg.env.num_robots != 1:
            raise ValueError(
                f"CrowdNavEnv is the single-robot env: env.num_robots must be 1, "
                f"got {cfg.env.num_robots} (use multiprox.env.parallel_env for several)"
            )
        if render_mode not in (None, "human", "rgb_array"):
            raise ValueError(f"render_mode must be None, 'human' or 'rgb_array', got {render_mode!r}")
        self.cfg = cfg
        self.render_mode = render_mode
        self.world = World(cfg, 1)
        vp = float(cfg.env.robots.v_pref)
        self.observation_space = spaces.Box(
            -OBS_BOUND, OBS_BOUND, (flat_obs_dim(self.world.H, 0),), np.float32
        )
        self.action_space = spaces.Box(-vp, vp, (2,), np.float32)
        self._viewer = None
        self._log = EpisodeLog(1)
        self._done = True

    def unflatten(self, obs):
        return unflatten_obs(obs, self.world.H, 0)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is None and not self.world.rngs:
            seed = int(self.np_random.integers(2**31))
        self.world.reset(seed)
        self._log.start()
        self._done = False
        if self.render_mode == "human":
            self.render()
        return self.world.flat_observations()[0, 0], agent_info(self.world, None, 0, True, self._log)

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        a = check_action("robot_0", action)
        res = self.world.step(a.reshape(1, 1, 2))
        self._log.record(res)
        obs = self.world.flat_observations()[0, 0]
        term, trunc = bool(res.terminated[0, 0]), bool(res.truncated[0, 0])
        self._done = term or trunc
        if self.render_mode == "human":
            self.render()
        info = agent_info(self.world, res, 0, not self._done, self._log)
        return obs, float(res.reward[0, 0]), term, trunc, info

    def render(self):
        from multiprox.env.render import render_mode_output

        out, self._viewer = render_mode_output(self.world, self.render_mode, self._viewer)
        return out
