"""``VectorEnv``: B worlds stepped at once, with per-world auto-reset. The trainer's interface.

    env = VectorEnv(64, config=None, scenario="circle_crossing", num_robots=3, num_humans=15)
    obs = env.reset(seed=0)                 # dict of (B, K, ...) arrays (see multiprox.env.sensing)
    obs, rew, term, trunc, infos = env.step(actions)   # actions (B, K, 2) observation-frame velocities

``rew``, ``term``, ``trunc`` are (B, K). Robots that were not active at the start of a step get
reward 0 and False flags; their actions are ignored (they may be anything finite or NaN).
``infos`` holds:

* ``acting`` (B, K): robots that acted in this step (their transition is real);
* ``active`` (B, K): robots active for the *next* step (after any auto-reset);
* ``outcome`` (B, K): 0 none, 1 success, 2 collision, 3 timeout (multiprox.env.world.OUTCOME_*);
* ``reward_terms``: dict name -> (B, K);
* ``world_done`` (B,): worlds whose episode ended in this step and were reset;
* ``final_obs``: observation dict of the state the step ended in, before any reset (for
  bootstrapping truncated robots); ``final_state`` likewise for the global state;
* ``state`` (B, S): global state after the step (after reset for reset worlds).

Per-world seeding: ``reset(seed)`` gives world b the generator ``SeedSequence(seed).spawn(B)[b]``;
auto-resets continue that world's generator, so a world's episode sequence depends only on the
seed and B.
"""

from __future__ import annotations

import numpy as np

from multiprox.config import ConfigLike, load_config
from multiprox.env.actions import check_actions
from multiprox.env.world import World, check_num_worlds


def env_overrides(**overrides) -> dict:
    """Map the shells' keyword shortcuts onto dotted config keys."""
    short = {
        "scenario": "env.scenario",
        "num_robots": "env.num_robots",
        "num_humans": "env.num_humans",
        "social": "reward.social",
        "fov_angle": "env.sensing.fov_angle",
        "fov_range": "env.sensing.fov_range",
        "time_limit": "env.time_limit",
        "keep_finished": "env.keep_finished",
        "human_model": "env.human_model",
    }
    out = {}
    for k, v in overrides.items():
        if k in short:
            out[short[k]] = v
        elif "." in k:
            out[k] = v
        else:
            raise TypeError(f"unknown environment option {k!r}; known: {sorted(short)} or dotted config keys")
    return out


class VectorEnv:
    def __init__(self, num_worlds: int, config: ConfigLike = None, **overrides):
        check_num_worlds(num_worlds)
        self.cfg = load_config(config, env_overrides(**overrides))
        self.world = World(self.cfg, num_worlds)
        self.num_worlds = self.world.B
        self.num_robots = self.world.K
        self.num_humans = self.world.H
        self.state_dim = self.world.state_dim
        self._ready = False

    def reset(self, seed: int | None = None) -> dict[str, np.ndarray]:
        self._ready = False
        self.world.reset(seed)
        self._ready = True
        return self.world.observations()

    @property
    def active(self) -> np.ndarray:
        return self.world.state.robot_active.copy()

    def state(self) -> np.ndarray:
        return self.world.global_state()

    def step(self, actions):
        if not self._ready:
            raise RuntimeError("call reset() before step() (after a failed reset or auto-reset too)")
        B, K = self.num_worlds, self.num_robots
        a = check_actions(
            actions,
            (B, K, 2),
            self.world.state.robot_active,
            shape_text=f"(num_worlds, num_robots, 2) = {(B, K, 2)}",
        )
        res = self.world.step(a)
        final_obs = self.world.observations()
        final_state = self.world.global_state()
        done = self.world.episode_done()
        rows = np.flatnonzero(done)
        if rows.size:
            self._ready = False  # an auto-reset that raises leaves the env unusable until reset()
            self.world.reset_worlds(rows)
            self._ready = True
            obs = self.world.observations()
            state = self.world.global_state()
        else:
            obs, state = final_obs, final_state
        infos = {
            "acting": res.acting,
            "active": self.world.state.robot_active.copy(),
            "outcome": res.outcome,
            "reward_terms": res.reward_terms,
            "world_done": done,
            "final_obs": final_obs,
            "final_state": final_state,
            "state": state,
        }
        return obs, res.reward, res.terminated, res.truncated, infos
