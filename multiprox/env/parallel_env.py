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
from multiprox.env.sensing import OBS_BOUND, flat_obs_dim, unflatten_obs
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
        self.K = K
        self.ret = [0.0] * K  # Python floats: the same float64 sums as numpy's, without the calls
        self.length = [0] * K
        self.last = [(int(Outcome.NONE), 0.0, 0)] * K

    def start(self) -> None:
        self.ret = [0.0] * self.K
        self.length = [0] * self.K

    def record(self, res: StepResult, lists: tuple | None = None) -> None:
        """Add world 0's step; ``lists``: its ``(acting, reward, outcome)`` as Python lists, when the
        caller has them already."""
        acting, reward, outcome = lists if lists is not None else _world0_lists(res)[:3]
        for k in range(self.K):
            if acting[k]:
                self.ret[k] += reward[k]
                self.length[k] += 1
            if outcome[k]:
                self.last[k] = (int(outcome[k]), float(self.ret[k]), int(self.length[k]))

    def info(self, k: int) -> dict:
        return dict(zip(EPISODE_KEYS, self.last[k]))


def _world0_lists(res: StepResult) -> tuple:
    """``(acting, reward, outcome, terminated, truncated)`` of world 0 as Python lists."""
    return (res.acting[0].tolist(), res.reward[0].tolist(), res.outcome[0].tolist(),
            res.terminated[0].tolist(), res.truncated[0].tolist())  # fmt: skip


def agent_info(world: World, res: StepResult | None, k: int, active: bool, log: EpisodeLog) -> dict:
    """Robot k's flat info dict in world 0 (scalars only). ``res=None``: the reset info."""
    actives = [False] * world.K
    actives[k] = active
    return agent_infos(world, res, actives, log, (k,))[0]


def agent_infos(world: World, res: StepResult | None, active, log: EpisodeLog, robots=None) -> list[dict]:
    """The flat info dicts (scalars only) of the robots ``robots`` (default: all) of world 0, in
    that order; ``active``: per robot (K), whether it acts in the next step; ``res=None``: the
    reset infos. Every array is read once, as a Python list."""
    K = world.K
    robots = range(K) if robots is None else robots
    detected = world.sensed.human_detected[0].sum(axis=-1).tolist()
    if res is None:
        acting, outcome = [True] * K, [int(Outcome.NONE)] * K
        terms = [(f"reward_{n}", [0.0] * K) for n in reward_term_names(world)]
    else:
        acting, outcome = res.acting[0].tolist(), res.outcome[0].tolist()
        terms = [(f"reward_{n}", res.reward_terms[n][0].tolist()) for n in reward_term_names(world)]
    out = []
    for k in robots:
        info = {
            "active": bool(active[k]),
            "outcome": outcome[k],
            "num_detected_humans": detected[k] if acting[k] else 0,  # its observation is real
        }
        for key, values in terms:
            info[key] = values[k]
        info.update(zip(EPISODE_KEYS, log.last[k]))
        out.append(info)
    return out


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
        flat = self.world.flat_observations()[0]
        obs = dict(zip(self.agents, flat))
        infos = dict(zip(self.agents, agent_infos(self.world, None, [True] * self.world.K, self._log)))
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def _read_actions(self, actions) -> np.ndarray:
        if not isinstance(actions, dict):
            raise ValueError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        for agent in actions:
            if agent not in self._index:
                raise ValueError(f"unknown agent {agent!r}; agents are {self.possible_agents}")
        active = self.world.state.robot_active[0].tolist()
        live = [a for a in self.agents if active[self._index[a]]]
        missing = [a for a in live if a not in actions]
        if missing:
            raise ValueError(f"no action given for live agent(s) {missing}")
        a = np.zeros((1, self.world.K, 2))
        for agent in live:  # actions for finished robots are ignored, not validated
            x = actions[agent]
            if not (type(x) is np.ndarray and x.shape == (2,) and x.dtype.kind == "f"):
                break
            a[0, self._index[agent]] = x  # real floats of the right shape: finiteness below
        else:
            if np.isfinite(a).all():
                return a
        for agent in live:  # the full check, agent by agent (its error names the first bad one)
            a[0, self._index[agent]] = check_action(agent, actions[agent])
        return a

    def step(self, actions):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        a = self._read_actions(actions)
        res = self.world.step(a)
        world = self.world
        acting, reward, outcome, term, trunc = lists = _world0_lists(res)
        self._log.record(res, lists[:3])
        active = world.state.robot_active[0].tolist()  # acting in the next step
        flat = world.flat_observations()[0]
        reported = self.agents
        idx = self._index
        timeup = int(world.state.t[0]) >= self.cfg.env.time_limit
        ended = timeup or not any(active)  # World.episode_done of world 0
        ks = [idx[ag] for ag in reported]
        infos = dict(zip(reported, agent_infos(world, res, active, self._log, ks)))
        rewards = {ag: reward[idx[ag]] for ag in reported}
        obs, terms, truncs = {}, {}, {}
        for ag in reported:
            k = idx[ag]
            if not self.keep_finished:
                obs[ag] = flat[k]
                terms[ag], truncs[ag] = term[k], trunc[k]
                continue
            # finished robots see the zero (absorbing) observation; robots cut by the time
            # limit keep their real final observation, for bootstrapping
            cut = acting[k] and trunc[k] and not term[k]
            obs[ag] = flat[k] if (active[k] or cut) else self._zero_obs.copy()
            if ended:  # every agent is done in the step that ends the episode
                terms[ag] = term[k] or not acting[k] or not timeup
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
