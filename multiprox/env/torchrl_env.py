"""``MultiproxTorchRLEnv``: a natively batched TorchRL env over :class:`multiprox.env.VectorEnv`.

B worlds are one TorchRL env with ``batch_size=[B]`` (as VMAS's ``VmasEnv``): one step of the
env is one step of every world, done by one ``VectorEnv.step`` (no per-world Python loop), and
numpy <-> torch conversion is batched (``torch.from_numpy`` of whole (B, K, ...) arrays).

    from multiprox.env import MultiproxTorchRLEnv
    env = MultiproxTorchRLEnv(64, num_robots=2, num_humans=15, seed=0)
    td = env.rollout(1000, break_when_any_done=False)  # auto-resets each world as it ends

Layout (``G = "robots"``, K robots, H humans, R = K - 1; shapes with the batch dim B):

* observation, per robot, under ``(G, ...)`` with batch shape [B, K]: the contract's keys
  (:data:`multiprox.contract.OBS_KEYS`) ``ego`` [B, K, 12], ``humans`` [B, K, H, 2],
  ``human_mask`` [B, K, H], ``robots`` [B, K, R, 4], ``robot_mask`` [B, K, R]
  (``observation="dict"``), and/or ``observation`` [B, K, F], the flat vector of the PettingZoo
  shell (:func:`multiprox.env.sensing.flatten_obs`, F = :func:`multiprox.contract.flat_obs_dim`;
  ``observation="flat"``); ``observation="both"`` (default) gives both;
* ``(G, "mask")`` [B, K] bool: the robot is active, i.e. it acts in the step taken from this
  observation (PettingZooWrapper's ``use_mask=True`` key). A robot that finished stays in the
  group with ``mask=False``, the zero observation and reward 0 until its world restarts (as
  ``keep_finished=True`` in the PettingZoo shell); a robot cut by the time limit keeps its real
  final observation in ``("next", G, ...)``, for bootstrapping;
* ``(G, "info", ...)`` [B, K]: the PettingZoo shell's info keys
  (:func:`multiprox.env.parallel_env.info_keys`): ``active``, ``outcome`` (non-zero on the
  finishing step only), ``num_detected_humans``, ``reward_<term>``, ``episode_outcome`` /
  ``episode_return`` / ``episode_length`` (the robot's last finished episode);
* ``state`` [B, 8K + 4H] (``return_state=True``, default): ``VectorEnv.state()``, the global
  state for a centralised critic;
* action ``(G, "action")`` [B, K, 2] in [-v_pref, v_pref] (observation-frame velocity; actions of
  inactive robots are ignored);
* reward ``(G, "reward")`` [B, K, 1]: ``VectorEnv``'s per-robot reward (0 for inactive robots);
* per-robot ``(G, "done" / "terminated" / "truncated")`` [B, K, 1], as
  ``PettingZooWrapper(use_mask=True, done_on_any=False)`` has them: set in the robot's finishing
  step and kept until its world restarts (so GAE on the group keys stops at each robot's own end
  and never runs into the next episode); ``terminated`` for a collision or arrival, ``truncated``
  for the time limit (both when a robot collides or arrives in the time-limit step);
* world-level ``done`` / ``terminated`` / ``truncated`` [B, 1]: the world's episode ended (no
  robot left, or the time limit); ``terminated``: every robot terminated; ``truncated``: the time
  limit. TorchRL resets on these root keys only.

Auto-reset. ``VectorEnv.step`` restarts a finished world at once; this env reports the final
observation in ``"next"`` and hands out the new episode's first observation at the next
``reset(td)`` whose ``"_reset"`` [B, 1] marks that world (what ``step_and_maybe_reset``,
``rollout(break_when_any_done=False)`` and the collectors do). A ``"_reset"`` on a running world
restarts it (from its own generator). Stepping a world that ended without resetting it raises.

Seeding: ``seed=`` / ``set_seed(s)`` give world b the generator of ``VectorEnv.reset(s)``
(``SeedSequence(s).spawn(B)[b]``); resets continue it, so the same seed and actions give the same
episodes, rewards and observations as a ``VectorEnv`` driven with them (tested).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from multiprox.config import ConfigLike
from multiprox.contract import EGO_DIM, HUMAN_DIM, OBS_KEYS, ROBOT_DIM, Outcome, flat_obs_dim
from multiprox.env.parallel_env import EPISODE_KEYS, info_keys
from multiprox.env.sensing import flatten_obs
from multiprox.env.vector_env import VectorEnv

GROUP = "robots"
# TensorDict without per-entry validation (the entries are built here with the spec's shapes and
# dtypes, and checked by check_env_specs in tests/test_torchrl_env.py): the step path builds a
# few nested tensordicts per step and the validating constructor costs more than VectorEnv.step
_new_td = getattr(TensorDict, "_new_unsafe", TensorDict)
_INT_INFO = ("outcome", "num_detected_humans", "episode_outcome", "episode_length")


def _keep(x: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``x`` (B, K, ...) where ``keep`` (B, K), else 0 (False for bools)."""
    k = keep.reshape(keep.shape + (1,) * (x.ndim - keep.ndim))
    return x & k if x.dtype == np.bool_ else x * k


class MultiproxTorchRLEnv(EnvBase):
    """B multiprox worlds as one batched TorchRL env (module docstring).

    ``num_worlds``: B, or an existing :class:`VectorEnv` (then ``config`` and overrides must be
    empty). ``config`` / ``**overrides``: as :class:`VectorEnv` (``num_robots=3``,
    ``num_humans=15``, ``time_limit=50``, ``social="proxemic"``, dotted keys ...).
    ``observation``: ``"dict"`` (the contract's keys), ``"flat"`` (``(G, "observation")`` only:
    fewer entries per step, the fastest), ``"both"``. ``return_state``: add the global ``state``.
    ``fast_reset=False``: TorchRL's generic ``maybe_reset`` (:meth:`maybe_reset`)."""

    group = GROUP

    def __init__(
        self,
        num_worlds: int | VectorEnv = 64,
        config: ConfigLike = None,
        *,
        seed: int | None = None,
        observation: str = "both",
        return_state: bool = True,
        fast_reset: bool = True,
        device="cpu",
        **overrides,
    ):
        if isinstance(num_worlds, VectorEnv):
            if config is not None or overrides:
                raise TypeError("pass either a VectorEnv or num_worlds with config/overrides, not both")
            venv = num_worlds
        else:
            venv = VectorEnv(num_worlds, config, **overrides)
        B, K, H = venv.num_worlds, venv.num_robots, venv.num_humans
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.venv = venv
        self.num_worlds, self.num_robots, self.num_humans = B, K, H
        if observation not in ("dict", "flat", "both"):
            raise ValueError(f"observation must be 'dict', 'flat' or 'both', got {observation!r}")
        self.flat = observation in ("flat", "both")
        self._obs_keys = OBS_KEYS if observation in ("dict", "both") else ()
        self.return_state = return_state
        self.group_map = {GROUP: [f"robot_{k}" for k in range(K)]}
        self.time_limit = int(venv.cfg.env.time_limit)
        self._terms = tuple(venv.world.reward_term_names)
        self._info_keys = info_keys(venv.world)
        self._cpu = self.device is None or self.device.type == "cpu"
        self._make_specs()
        self.fast_reset = fast_reset
        # the leaves _reset returns (observation and done entries, state)
        self._reset_out_keys = list(self.full_observation_spec.keys(True, True)) + list(
            self.full_done_spec.keys(True, True)
        )
        z = lambda dtype: np.zeros((B, K), dtype=dtype)  # noqa: E731
        self._pending = np.zeros(B, dtype=bool)  # worlds VectorEnv restarted, not yet handed out
        self._term, self._trunc = z(bool), z(bool)  # sticky per-robot flags of the running episode
        self._ret, self._len = z(np.float64), z(np.int64)
        self._last_out, self._last_ret, self._last_len = z(np.int64), z(np.float64), z(np.int64)
        self._post_obs: dict[str, np.ndarray] | None = None
        self._post_state: np.ndarray | None = None
        if seed is not None:
            self._set_seed(seed)

    # ------------------------------------------------------------------------------------------
    # specs
    # ------------------------------------------------------------------------------------------
    def _make_specs(self) -> None:
        B, K, H = self.num_worlds, self.num_robots, self.num_humans
        R = K - 1
        bk = (B, K)
        f32 = torch.float32

        def flag(*shape):
            return Categorical(n=2, shape=torch.Size(shape), dtype=torch.bool)

        obs = {
            "ego": Unbounded(shape=(*bk, EGO_DIM), dtype=f32),
            "humans": Unbounded(shape=(*bk, H, HUMAN_DIM), dtype=f32),
            "human_mask": flag(*bk, H),
            "robots": Unbounded(shape=(*bk, R, ROBOT_DIM), dtype=f32),
            "robot_mask": flag(*bk, R),
        }
        assert tuple(obs) == OBS_KEYS
        obs = {k: obs[k] for k in self._obs_keys}
        if self.flat:
            obs["observation"] = Unbounded(shape=(*bk, flat_obs_dim(H, R)), dtype=f32)
        obs["mask"] = flag(*bk)
        info = {}
        for key in self._info_keys:
            if key == "active":
                info[key] = flag(*bk)
            elif key in _INT_INFO:
                info[key] = Unbounded(shape=bk, dtype=torch.int64)
            else:
                info[key] = Unbounded(shape=bk, dtype=f32)
        obs["info"] = Composite(info, shape=bk)
        full_obs = {GROUP: Composite(obs, shape=bk)}
        if self.return_state:
            full_obs["state"] = Unbounded(shape=(B, self.venv.state_dim), dtype=f32)
        self.full_observation_spec = Composite(full_obs, shape=(B,))
        vp = float(self.venv.cfg.env.robots.v_pref)
        self.full_action_spec = Composite(
            {GROUP: Composite({"action": Bounded(-vp, vp, shape=(*bk, 2), dtype=f32)}, shape=bk)},
            shape=(B,),
        )
        self.full_reward_spec = Composite(
            {GROUP: Composite({"reward": Unbounded(shape=(*bk, 1), dtype=f32)}, shape=bk)}, shape=(B,)
        )
        done = {k: flag(B, 1) for k in ("done", "terminated", "truncated")}
        done[GROUP] = Composite({k: flag(*bk, 1) for k in ("done", "terminated", "truncated")}, shape=bk)
        self.full_done_spec = Composite(done, shape=(B,))

    # ------------------------------------------------------------------------------------------
    # output
    # ------------------------------------------------------------------------------------------
    def _t(self, x: np.ndarray) -> torch.Tensor:
        t = torch.from_numpy(np.ascontiguousarray(x))
        return t if self._cpu else t.to(self.device)

    def _group_td(self, obs: dict, mask: np.ndarray, info: dict, extra: dict) -> TensorDict:
        """The (G, ...) entries: obs (already zeroed where needed), mask, info, and ``extra``."""
        bk = (self.num_worlds, self.num_robots)
        src = {k: self._t(obs[k]) for k in self._obs_keys}
        if self.flat:
            src["observation"] = self._t(flatten_obs(obs))
        src["mask"] = self._t(mask)
        src["info"] = _new_td({k: self._t(v) for k, v in info.items()}, batch_size=bk, device=self.device)
        src.update({k: self._t(v) for k, v in extra.items()})
        return _new_td(src, batch_size=bk, device=self.device)

    def _info(self, active, outcome, detected, terms: dict | None) -> dict:
        info = {"active": active, "outcome": outcome, "num_detected_humans": detected}
        for name in self._terms:
            info[f"reward_{name}"] = (
                terms[name].astype(np.float32) if terms is not None else np.zeros(active.shape, np.float32)
            )
        info.update(
            zip(
                EPISODE_KEYS,
                (self._last_out.copy(), self._last_ret.astype(np.float32), self._last_len.copy()),
            )
        )
        return info

    # ------------------------------------------------------------------------------------------
    # reset
    # ------------------------------------------------------------------------------------------
    def _set_seed(self, seed: int | None) -> None:
        # world b's generator becomes SeedSequence(seed).spawn(B)[b], as VectorEnv.reset(seed)
        self.venv.world.seed(seed)

    def _clear(self, rows: np.ndarray) -> None:
        """Start the running-episode records of the worlds ``rows`` (bool (B,))."""
        self._term[rows] = False
        self._trunc[rows] = False
        self._ret[rows] = 0.0
        self._len[rows] = 0

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        B = self.num_worlds
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            # full reset: every world starts a new episode from its own generator
            obs = self.venv.reset(None)
            state = self.venv.state() if self.return_state else None
            rows = np.ones(B, dtype=bool)
        else:
            rows = reset.reshape(B).cpu().numpy().astype(bool)
            forced = rows & ~self._pending  # running worlds asked to restart
            if forced.any() or self._post_obs is None:
                self.venv.world.reset_worlds(np.flatnonzero(forced))
                obs = self.venv.world.observations()
                state = self.venv.state() if self.return_state else None
            else:
                obs, state = self._post_obs, self._post_state
        self._clear(rows)
        self._pending &= ~rows
        active = self.venv.world.state.robot_active.copy()
        obs = {k: _keep(obs[k], active) for k in OBS_KEYS}
        detected = obs["human_mask"].sum(-1)
        outcome = np.zeros(active.shape, dtype=np.int64)
        info = self._info(active, outcome, detected, None)
        no = np.zeros((B, self.num_robots, 1), dtype=bool)
        group = self._group_td(obs, active, info, {"done": no, "terminated": no, "truncated": no})
        out = {GROUP: group}
        nb = np.zeros((B, 1), dtype=bool)
        out.update(done=self._t(nb), terminated=self._t(nb), truncated=self._t(nb))
        if self.return_state:
            out["state"] = self._t(state)
        return _new_td(out, batch_size=(B,), device=self.device)

    def maybe_reset(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``EnvBase.maybe_reset`` (the reset inside ``step_and_maybe_reset``), same result (tested
        against ``EnvBase.maybe_reset``), faster: the worlds whose root ``done`` is set get the
        entries of ``_reset`` row by row, one ``torch.where`` per entry, instead of TorchRL's
        generic merge and done checks (which cost about as much as a step of 64 worlds). New
        tensors, never in-place writes: the collector keeps the step's ``"next"`` entries."""
        done = tensordict.get("done", None) if self.fast_reset else None
        if done is None or tensordict.batch_size != self.batch_size:
            return super().maybe_reset(tensordict)
        rows = done.reshape(self.num_worlds)
        if not bool(rows.any()):
            return tensordict
        keys = self._reset_out_keys
        olds = [tensordict.get(k, None) for k in keys]
        if any(o is None for o in olds):
            return super().maybe_reset(tensordict)  # entries the generic merge pads: leave it to it
        new = self._reset(_new_td({"_reset": done}, batch_size=self.batch_size, device=self.device))
        B = self.num_worlds
        for key, old in zip(keys, olds):
            val = new.get(key)
            r = rows.reshape((B,) + (1,) * (val.ndim - 1))
            tensordict.set(key, torch.where(r, val, old))
        return tensordict

    # ------------------------------------------------------------------------------------------
    # step
    # ------------------------------------------------------------------------------------------
    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._pending.any():
            rows = np.flatnonzero(self._pending).tolist()
            raise RuntimeError(
                f"world(s) {rows} ended in the last step: reset them (reset(td) with '_reset', as "
                "step_and_maybe_reset does) before stepping again"
            )
        B, K = self.num_worlds, self.num_robots
        action = tensordict.get((GROUP, "action")).detach().cpu().numpy()
        obs_next, rew, term, trunc, infos = self.venv.step(action)
        acting, wd = infos["acting"], infos["world_done"]
        final = infos["final_obs"]
        self._term |= term
        self._trunc |= trunc
        r_term, r_trunc = self._term, self._trunc
        active = infos["active"] & ~wd[:, None]  # active in the state the step ended in
        show = active | (trunc & ~term)  # robots cut by the time limit keep their final observation
        obs = {k: _keep(final[k], show) for k in OBS_KEYS}
        # episode records (the PettingZoo shell's EpisodeLog, for all worlds at once)
        self._ret += np.where(acting, rew, 0.0)
        self._len += acting
        outcome = infos["outcome"]
        fin = outcome != Outcome.NONE
        self._last_out = np.where(fin, outcome, self._last_out)
        self._last_ret = np.where(fin, self._ret, self._last_ret)
        self._last_len = np.where(fin, self._len, self._last_len)
        detected = _keep(final["human_mask"], acting).sum(-1)
        info = self._info(active, outcome, detected, infos["reward_terms"])
        extra = {
            "reward": rew.astype(np.float32).reshape(B, K, 1),
            "done": (r_term | r_trunc).reshape(B, K, 1),
            "terminated": r_term.reshape(B, K, 1).copy(),
            "truncated": r_trunc.reshape(B, K, 1).copy(),
        }
        group = self._group_td(obs, active, info, extra)
        w_trunc = trunc.any(axis=1)
        out = {
            GROUP: group,
            "done": self._t(wd.reshape(B, 1)),
            "terminated": self._t((wd & r_term.all(axis=1)).reshape(B, 1)),
            "truncated": self._t(w_trunc.reshape(B, 1)),
        }
        if self.return_state:
            out["state"] = self._t(infos["final_state"])
        # VectorEnv already restarted the worlds that ended: keep their first observation for
        # the reset that hands it out
        if wd.any():
            self._pending = wd.copy()
            self._post_obs = obs_next
            self._post_state = infos["state"]
        return _new_td(out, batch_size=(B,), device=self.device)
