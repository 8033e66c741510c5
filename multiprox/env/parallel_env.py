"""PettingZoo ``ParallelEnv`` shell over one world (B = 1).

Agents are ``robot_0 .. robot_{k-1}``; observations are flat float32 vectors with the layout of
:func:`multiprox.env.sensing.flatten_obs` (``unflatten(obs)`` gives the structured dict back).

Agent life cycle (docs/environment.md, "Agent life cycle"), in both modes:

* a robot finishes when it collides or reaches its goal (``terminated``), or when it is still
  running in the time-limit step (``truncated``). The time-limit step ends every robot that
  acted in it: all of them are ``truncated``, and one that also collided or arrived in it is
  ``terminated`` too;
* actions for robots that already finished are ignored (neither validated nor applied), so a
  client may keep sending an action for every possible agent. Unknown agent names, a missing
  action for a live robot and a malformed action for a live robot are errors naming the agent;
* infos hold the same flat keys with scalar values at reset and at every step
  (:meth:`MultiproxParallelEnv.info_keys`): ``active`` (the robot acts in the next step),
  ``outcome`` (:class:`multiprox.env.world.Outcome` code, non-zero on the finishing step only),
  ``num_detected_humans``, ``reward_<term>`` for every reward term (they sum to the reward) and
  ``episode_outcome`` / ``episode_return`` / ``episode_length``, the summary of the robot's last
  finished episode (updated in its finishing step, kept through the next reset).

``keep_finished=False`` (default, PettingZoo's agent removal): a finished robot leaves
``agents`` after the step that reports it. The step dicts hold the robots alive at its start.

``keep_finished=True`` (fixed agent set, for clients such as SuperSuit's vector env, TorchRL or
BenchMARL that expect one): a finished robot stays in ``agents``. Its finishing step reports its
reward and outcome, ``active=False`` and a zero observation (the absorbing state), with
``terminated = truncated = False``; later steps give it a zero observation, reward 0, no flags.
When the last robot finishes or the time limit hits, every agent is done in that step: at the time
limit all are ``truncated`` (robots that terminated in that step, or earlier, are ``terminated``
as well); otherwise all are ``terminated``. Then ``agents`` is empty.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from multiprox.config import ConfigLike, load_config
from multiprox.env.actions import check_actions
from multiprox.env.sensing import OBS_BOUND, flat_obs_dim, flatten_obs, unflatten_obs
from multiprox.env.vector_env import env_overrides
from multiprox.env.world import Outcome, StepResult, World


def check_action(agent: str, action) -> np.ndarray:
    """Validate one robot's action: shape (2,), real, finite (:func:`check_actions`). Returns
    float64 (2,)."""
    return check_actions(action, (2,), who=f"action for {agent}")


def reward_term_names(world: World) -> tuple[str, ...]:
    """The reward terms a world reports (``StepResult.reward_terms`` keys), in a fixed order."""
    return world.reward_term_names


EPISODE_KEYS = ("episode_outcome", "episode_return", "episode_length")


class EpisodeLog:
    """Per-robot return and length of the running episode, and the summary of each robot's last
    finished episode (``EPISODE_KEYS``). The summary changes only in the step where the robot
    finishes, so it survives clients that merge the auto-reset's infos over the last step's
    (SuperSuit's vector env)."""

    def __init__(self, K: int):
        self.ret = np.zeros(K)
        self.length = np.zeros(K, dtype=np.int64)
        self.last = [(int(Outcome.NONE), 0.0, 0)] * K

    def start(self) -> None:
        self.ret[:] = 0.0
        self.length[:] = 0

    def record(self, res: StepResult) -> None:
        acting = res.acting[0]
        self.ret += np.where(acting, res.reward[0], 0.0)
        self.length += acting
        for k in np.flatnonzero(res.outcome[0]):
            self.last[k] = (int(res.outcome[0, k]), float(self.ret[k]), int(self.length[k]))

    def info(self, k: int) -> dict:
        return dict(zip(EPISODE_KEYS, self.last[k]))


def agent_info(world: World, res: StepResult | None, k: int, active: bool, log: EpisodeLog) -> dict:
    """Robot k's flat info dict in world 0 (scalars only). ``res=None``: the reset info."""
    sensed = res is None or bool(res.acting[0, k])  # its observation of this step is real
    info = {
        "active": bool(active),
        "outcome": int(res.outcome[0, k]) if res is not None else int(Outcome.NONE),
        "num_detected_humans": int(world.sensed.human_detected[0, k].sum()) if sensed else 0,
    }
    for name in reward_term_names(world):
        info[f"reward_{name}"] = float(res.reward_terms[name][0, k]) if res is not None else 0.0
    info.update(log.info(k))
    return info


def info_keys(world: World) -> tuple[str, ...]:
    """The keys of every robot's info dict, at reset and at every step, in order."""
    return (
        ("active", "outcome", "num_detected_humans")
        + tuple(f"reward_{n}" for n in reward_term_names(world))
        + EPISODE_KEYS
    )


class MultiproxParallelEnv(ParallelEnv):
    metadata = {
        "name": "multiprox_v0",
        "render_modes": ["human", "rgb_array"],
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(self, config: ConfigLike = None, render_mode: str | None = None, **overrides):
        if render_mode not in (None, "human", "rgb_array"):
            raise ValueError(f"render_mode must be None, 'human' or 'rgb_array', got {render_mode!r}")
        self.cfg = load_config(config, env_overrides(**overrides))
        self.keep_finished = self.cfg.env.keep_finished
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
        self._zero_obs = np.zeros(self._obs_space.shape, np.float32)
        self._log = EpisodeLog(K)
        self._viewer = None

    def observation_space(self, agent):
        return self._obs_space  # one shared space object: identical for every robot

    def action_space(self, agent):
        return self._act_space

    def info_keys(self) -> tuple[str, ...]:
        """The keys of every agent's info dict, at reset and at every step."""
        return info_keys(self.world)

    def unflatten(self, obs: np.ndarray) -> dict:
        return unflatten_obs(obs, self.world.H, self.world.K - 1)

    def reset(self, seed=None, options=None):
        self.world.reset(seed)
        self._log.start()
        self.agents = list(self.possible_agents)
        flat = flatten_obs(self.world.observations())[0]
        obs = {a: flat[self._index[a]] for a in self.agents}
        infos = {a: agent_info(self.world, None, self._index[a], True, self._log) for a in self.agents}
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def _read_actions(self, actions) -> np.ndarray:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        for agent in actions:
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        active = self.world.state.robot_active[0]
        live = [a for a in self.agents if active[self._index[a]]]
        missing = [a for a in live if a not in actions]
        if missing:
            raise ValueError(f"no action given for live agent(s) {missing}")
        a = np.zeros((1, self.world.K, 2))
        for agent in live:  # actions for finished robots are ignored, not validated
            a[0, self._index[agent]] = check_action(agent, actions[agent])
        return a

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        a = self._read_actions(actions)
        res = self.world.step(a)
        self._log.record(res)
        active = self.world.state.robot_active[0]  # acting in the next step
        idx = self._index
        flat = flatten_obs(self.world.observations())[0]
        reported = self.agents
        ended = bool(self.world.episode_done()[0])
        timeup = bool(self.world.state.t[0] >= self.cfg.env.time_limit)
        obs, rewards, terms, truncs, infos = {}, {}, {}, {}, {}
        for ag in reported:
            k = idx[ag]
            acting = bool(res.acting[0, k])
            rewards[ag] = float(res.reward[0, k])
            infos[ag] = agent_info(self.world, res, k, bool(active[k]), self._log)
            if not self.keep_finished:
                obs[ag] = flat[k]
                terms[ag], truncs[ag] = bool(res.terminated[0, k]), bool(res.truncated[0, k])
                continue
            # finished robots see the zero (absorbing) observation; robots cut by the time
            # limit keep their real final observation, for bootstrapping
            cut = acting and bool(res.truncated[0, k]) and not bool(res.terminated[0, k])
            obs[ag] = flat[k] if (active[k] or cut) else self._zero_obs.copy()
            if ended:  # every agent is done in the step that ends the episode
                terms[ag] = bool(res.terminated[0, k]) or not acting or not timeup
                truncs[ag] = timeup
            else:
                terms[ag] = truncs[ag] = False
        if self.keep_finished:
            self.agents = [] if ended else list(self.agents)
        else:
            self.agents = [ag for ag in reported if not (terms[ag] or truncs[ag])]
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


def parallel_env(
    config: ConfigLike = None, render_mode: str | None = None, **overrides
) -> MultiproxParallelEnv:
    """The PettingZoo parallel environment. ``config``: a Config, a YAML path or None;
    overrides such as ``scenario="corridor"``, ``num_robots=3``, ``num_humans=15``,
    ``keep_finished=True`` (fixed agent set; module docstring)."""
    return MultiproxParallelEnv(config, render_mode=render_mode, **overrides)
