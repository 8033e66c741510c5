"""multiprox as a BenchMARL custom task, trained with BenchMARL's MAPPO.

BenchMARL's documented way to add an environment: a ``Task`` enum (one member per task, here
the two scenarios) whose ``associated_class()`` is a ``TaskClass`` that builds the TorchRL env
(``get_env_fun``) and tells BenchMARL its specs, groups and horizon, as BenchMARL's own tasks do
(``benchmarl/environments/vmas/common.py``, ``.../pettingzoo/common.py``).

Two envs (``--env``):

* ``batched`` (default): ``multiprox.env.MultiproxTorchRLEnv`` with ``--envs`` worlds, one TorchRL
  env with ``batch_size=[envs]`` (group ``"robots"``), as BenchMARL's VMAS tasks: BenchMARL sees a
  batched env and uses it as it is (no ``SerialEnv``). Finished robots stay in the group with the
  zero observation and reward 0 until their world's episode ends, and their own ``done`` /
  ``terminated`` are set from their finishing step on; each world resets on its own root ``done``
  (every robot done, or the time limit).
* ``pettingzoo``: ``multiprox.env.parallel_env(keep_finished=True)`` under TorchRL's
  ``PettingZooWrapper(use_mask=False, done_on_any=True)``, ``--envs`` copies run in turn in a
  ``SerialEnv`` (group ``"robot"``), one world at a time: much slower to collect (the TorchRL
  recipe measures about 50x, docs/integrations.md).

Why no mask is needed: BenchMARL 1.5's MAPPO (``ClipPPOLoss`` with mean reduction, GAE on
``(group, "done" / "terminated")``) has no way to mask its losses by the agent mask
(``(group, "mask")``): it only knows action masks for discrete actions. In both envs a finished
robot is in an absorbing state (zero observation, reward 0, and in the batched env ``terminated``
set, so its value target is 0), a consistent MDP, and the root ``done`` BenchMARL resets on is the
end of the whole episode. The absorbing transitions still count in the loss averages (they dilute
them; their advantage is ~0 once the critic values the absorbing state at 0). The batched env's
per-robot flags also end each robot's GAE at its own finishing step (the PettingZoo route's
``keep_finished=True`` reports robots done only when the episode ends, and relies on the critic
valuing the absorbing state at 0); ``use_mask=False`` makes the wrapper raise if a robot ever went
missing.

Critic: the task gives no ``state_spec``, so MAPPO's centralised critic reads every robot's
observation (a finished robot's is the zero absorbing one), and ``share_param_critic=False`` gives
each robot its own value: with shared parameters and a centralised input BenchMARL outputs one
value for the whole group, which cannot fit per-robot rewards and episode ends.

Per iteration it prints the robot episodes that ended in the batch (``outcome != 0``), their mean
return (``episode_return``) and the success rate, from ``("next", group, "info", ...)``.
``MultiproxClass.log_info`` hands the same numbers to BenchMARL's loggers. Nothing is written
outside ``--save-folder`` (default: a temporary folder, removed at the end): no loggers, no JSON,
no checkpoints.

Run with benchmarl 1.5.2, torch 2.13.0, torchrl 0.11.1, tensordict 0.11.0, pettingzoo 1.28.0
(multiprox editable install, Python 3.11, CPU)::

    python examples/benchmarl_task.py --steps 200000 --robots 4 --humans 10 --seed 0
    python examples/benchmarl_task.py --env pettingzoo --steps 200000 --robots 4 --humans 10 --seed 0

(a few-second smoke run: ``python examples/benchmarl_task.py --steps 600 --frames-per-batch 200
--envs 2 --minibatch 100 --epochs 2 --time-limit 24``).
"""

from __future__ import annotations

import argparse
import copy
import itertools
import math
import tempfile
import time
from typing import Callable, Dict, List, Optional

import torch
from benchmarl.algorithms import MappoConfig
from benchmarl.environments import Task, TaskClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.experiment.callback import Callback
from benchmarl.models.mlp import MlpConfig
from tensordict import TensorDictBase, is_tensor_collection
from torchrl.data import Composite
from torchrl.envs import EnvBase, PettingZooWrapper

from multiprox.config import load_config
from multiprox.env import MultiproxTorchRLEnv, parallel_env
from multiprox.env.vector_env import env_overrides
from multiprox.env.world import Outcome


def _group_entries(env: EnvBase, keep: str) -> Composite:
    """The observation spec with only ``keep`` in each group (and no root ``state``), without the
    env's batch dims (as BenchMARL's VMAS tasks: a no-op for the PettingZoo route's unbatched env)."""
    spec = env.full_observation_spec_unbatched.clone()
    for group in env.group_map:
        for key in list(spec[group].keys()):
            if key != keep:
                del spec[group][key]
    if "state" in spec.keys():
        del spec["state"]
    return spec


def robot_episode_stats(batch: TensorDictBase) -> Dict[str, float]:
    """Robot episodes that ended in the batch: a robot's finishing step is its one step with a
    non-zero ``outcome`` (fixed-agent mode: later steps of a finished robot report none)."""
    stats = {"episodes": 0, "env_episodes": int(batch.get(("next", "done")).sum())}
    rets, outs = [], []
    for entry in batch.get("next").values():  # the agent groups: the sub-tensordicts with infos
        if not is_tensor_collection(entry) or "info" not in entry.keys():
            continue
        info = entry.get("info")
        ended = info.get("outcome") != Outcome.NONE
        rets.append(info.get("episode_return")[ended])
        outs.append(info.get("episode_outcome")[ended])
    ret, out = torch.cat(rets), torch.cat(outs)
    n = int(ret.numel())
    stats.update(
        episodes=n,
        mean_return=float(ret.mean()) if n else math.nan,
        success_rate=float((out == Outcome.SUCCESS).float().mean()) if n else math.nan,
        collision_rate=float((out == Outcome.COLLISION).float().mean()) if n else math.nan,
    )
    return stats


class MultiproxClass(TaskClass):
    """``config``: keyword arguments of the multiprox env (scenario from the task name), and
    ``env``: ``"batched"`` (default, ``MultiproxTorchRLEnv`` with ``num_envs`` worlds) or
    ``"pettingzoo"`` (``parallel_env`` under ``PettingZooWrapper``, ``num_envs`` copies)."""

    def _env_config(self) -> tuple[str, dict]:
        config = copy.deepcopy(self.config)
        return config.pop("env", "batched"), config

    def get_env_fun(
        self, num_envs: int, continuous_actions: bool, seed: Optional[int], device
    ) -> Callable[[], EnvBase]:
        kind, config = self._env_config()
        scenario = self.name.lower()
        if kind == "batched":
            # one batched env of num_envs worlds: BenchMARL uses it as it is (batch_size != ())
            return lambda: MultiproxTorchRLEnv(
                num_envs, scenario=scenario, seed=seed, device=device, observation="flat", **config
            )
        if kind != "pettingzoo":
            raise ValueError(f"env must be 'batched' or 'pettingzoo', got {kind!r}")
        # BenchMARL runs num_envs copies of a non-vectorised env in a SerialEnv: give each its own
        # seed, or they would all replay the same scenario draws
        offsets = itertools.count()

        def make() -> EnvBase:
            env = parallel_env(scenario=scenario, keep_finished=True, **config)
            return PettingZooWrapper(
                env,
                use_mask=False,
                done_on_any=True,
                return_state=False,
                seed=None if seed is None else seed + next(offsets),
                device=device,
            )

        return make

    def supports_continuous_actions(self) -> bool:
        return True  # velocities in [-v_pref, v_pref]^2

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False  # the env renders rgb_array frames, but this recipe logs no videos

    def max_steps(self, env: EnvBase) -> int:
        # an episode never runs longer than the time limit; the config as the env resolves it
        _, config = self._env_config()
        cfg = load_config(None, env_overrides(scenario=self.name.lower(), **config))
        return int(cfg.env.time_limit)

    def group_map(self, env: EnvBase) -> Dict[str, List[str]]:
        return env.group_map  # {"robots" (batched) or "robot": ["robot_0", ...]}: one group, shared policy

    def observation_spec(self, env: EnvBase) -> Composite:
        return _group_entries(env, "observation")

    def info_spec(self, env: EnvBase) -> Optional[Composite]:
        return _group_entries(env, "info")

    def state_spec(self, env: EnvBase) -> Optional[Composite]:
        return None  # the centralised critic reads all robots' observations (module docstring)

    def action_mask_spec(self, env: EnvBase) -> Optional[Composite]:
        return None

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched

    @staticmethod
    def env_name() -> str:
        return "multiprox"

    @staticmethod
    def log_info(batch: TensorDictBase) -> Dict[str, float]:
        stats = robot_episode_stats(batch)
        return {f"collection/robot_episodes/{k}": float(v) for k, v in stats.items()}


class MultiproxTask(Task):
    """The BenchMARL task enum: one member per scenario."""

    CIRCLE_CROSSING = None
    CORRIDOR = None

    @staticmethod
    def associated_class():
        return MultiproxClass


class PrintStats(Callback):
    """Prints (and keeps) the robot-episode stats of every collected batch."""

    def __init__(self):
        super().__init__()
        self.history: list[dict] = []
        self.frames = 0
        self.t0 = time.perf_counter()

    def on_setup(self):
        self.t0 = time.perf_counter()  # time training, not the experiment's setup

    def on_batch_collected(self, batch: TensorDictBase):
        self.frames += batch.numel()
        s = {
            "iter": len(self.history),
            "frames": self.frames,
            **robot_episode_stats(batch),
            "seconds": time.perf_counter() - self.t0,
        }
        self.history.append(s)
        print(
            f"iter {s['iter']:3d}  frames {s['frames']:7d}  episodes {s['episodes']:4d}  "
            f"return {s['mean_return']:8.3f}  success {s['success_rate']:.3f}  "
            f"collision {s['collision_rate']:.3f}  {s['seconds']:.1f}s",
            flush=True,
        )


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=200_000, help="total env steps (all envs)")
    ap.add_argument("--env", default="batched", choices=["batched", "pettingzoo"], help="module docstring")
    ap.add_argument("--robots", type=int, default=4)
    ap.add_argument("--humans", type=int, default=10)
    ap.add_argument("--scenario", default="circle_crossing", choices=["circle_crossing", "corridor"])
    ap.add_argument("--social", default="base", help="reward.social of the env (base, proxemic, ...)")
    ap.add_argument("--time-limit", type=int, default=100, help="robot steps per episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--frames-per-batch", type=int, default=6000, help="env steps per iteration")
    ap.add_argument(
        "--envs",
        type=int,
        default=10,
        help="worlds of the batched env, or PettingZoo copies run in a SerialEnv",
    )
    ap.add_argument("--minibatch", type=int, default=400)
    ap.add_argument(
        "--epochs", type=int, default=45, help="passes over each batch (on_policy_n_minibatch_iters)"
    )
    ap.add_argument("--lr", type=float, default=5e-5)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--save-folder", default=None, help="BenchMARL's experiment folder (default: a temp one)")
    return ap.parse_args(argv)


def make_experiment(args: argparse.Namespace, save_folder: str, callbacks=()) -> Experiment:
    task = MultiproxTask[args.scenario.upper()].get_task(
        config={
            "num_robots": args.robots,
            "num_humans": args.humans,
            "time_limit": args.time_limit,
            "social": args.social,
            "env": args.env,
        }
    )
    cfg = ExperimentConfig.get_from_yaml()  # BenchMARL's defaults, then a budget and no outputs
    cfg.sampling_device = cfg.train_device = cfg.buffer_device = "cpu"
    cfg.max_n_frames, cfg.max_n_iters = args.steps, None
    cfg.on_policy_collected_frames_per_batch = min(args.frames_per_batch, args.steps)
    cfg.on_policy_n_envs_per_worker = args.envs
    cfg.on_policy_minibatch_size = min(args.minibatch, cfg.on_policy_collected_frames_per_batch)
    cfg.on_policy_n_minibatch_iters = args.epochs
    cfg.lr = args.lr
    cfg.loggers, cfg.create_json, cfg.evaluation, cfg.render = [], False, False, False
    cfg.checkpoint_interval, cfg.checkpoint_at_end = 0, False
    cfg.save_folder = save_folder
    algo = MappoConfig.get_from_yaml()
    algo.share_param_critic = False  # one value per robot (module docstring)
    model = MlpConfig.get_from_yaml()
    model.num_cells = [args.hidden, args.hidden]
    return Experiment(
        task=task,
        algorithm_config=algo,
        model_config=model,
        critic_model_config=model,
        seed=args.seed,
        config=cfg,
        callbacks=list(callbacks),
    )


def main(argv=None) -> dict:
    """Train; return ``{"frames": ..., "history": [per-iteration stats]}`` (also printed)."""
    args = parse_args(argv)
    stats = PrintStats()
    with tempfile.TemporaryDirectory(prefix="multiprox_benchmarl_") as tmp:
        experiment = make_experiment(args, args.save_folder or tmp, [stats])
        experiment.run()
    return {
        "frames": experiment.total_frames,
        "iterations": experiment.n_iters_performed,
        "history": stats.history,
    }


if __name__ == "__main__":
    main()
