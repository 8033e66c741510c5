"""MAPPO on multiprox with TorchRL, losses masked by the agent mask.

Structure of TorchRL's multi-agent PPO tutorial: a parameter-shared MultiAgentMLP actor with a
TanhNormal head (actions inside the velocity box), a centralised MultiAgentMLP critic (one value
head per robot, as rewards and episode ends are per robot; ``--ippo``: a shared local critic),
``Collector`` (named ``SyncDataCollector`` before torchrl 0.11), GAE and ``ClipPPOLoss``.

Two envs, the same per-robot layout (a group of robots with ``mask``, per-robot ``done`` /
``terminated`` / ``truncated`` set in the robot's finishing step and kept until its episode ends,
a root ``done`` when every robot is done, zero observation and reward 0 for robots that finished):

* ``--env batched`` (default): ``multiprox.env.MultiproxTorchRLEnv``, ``--worlds`` worlds stepped
  at once by ``VectorEnv`` as one TorchRL env with ``batch_size=[worlds]`` (group ``"robots"``),
  each world reset on its own when its episode ends. Batches are [worlds, time].
* ``--env pettingzoo``: ``multiprox.env.parallel_env`` in its default mode (PettingZoo agent
  removal) under ``PettingZooWrapper(use_mask=True, done_on_any=False)``, one world (group
  ``"robot"``), batches [time]. About 50x slower to collect (docs/integrations.md).

How the losses read the layout (both envs):

* the root ``done`` is True only when every robot of a world is done, so the collector resets a
  world when its episode is really over; each robot's own ``done`` / ``terminated`` /
  ``truncated`` stay under ``(group, ...)`` and GAE reads those (value estimator keys set to the
  group's), so a robot's return stops at its own finishing step, and a robot cut by the time limit
  (truncated, not terminated) is bootstrapped from its real final observation.
* ``(group, "mask")`` of a transition says whether the robot acted in it. After a robot finished
  the env still gives it a zero observation, reward 0 and ``done=True`` and the policy still picks
  an action for it (the env ignores it): these transitions are not data. The losses use
  ``reduction="none"`` and are averaged over mask-True entries only, and the advantage is
  normalised with statistics over mask-True entries only (``masked_mean``, ``add_advantage``,
  ``ppo_loss``; tests/test_examples_torchrl.py checks that changing the data of mask-False
  entries leaves the loss unchanged).

Per iteration it prints the robot episodes that ended in the batch, their mean return and the
success rate, read from ``("next", group, "info", "episode_return" / "episode_outcome")`` at the
steps where a robot that acted is done.

Run with torch 2.13.0, torchrl 0.11.1, tensordict 0.11.0, pettingzoo 1.28.0 (multiprox editable
install, Python 3.11, CPU)::

    python examples/torchrl_mappo.py --steps 200000 --robots 4 --humans 10 --seed 0
    python examples/torchrl_mappo.py --env pettingzoo --steps 200000 --robots 4 --humans 10 --seed 0

(a few-second smoke run: ``python examples/torchrl_mappo.py --steps 640 --worlds 8
--frames-per-batch 320 --minibatch 160 --epochs 2 --time-limit 24``). ``--collect-only``
measures collection alone (frames/s of the collector with this policy, no training).
"""

from __future__ import annotations

import argparse
import math
import time

import torch
from tensordict import TensorDictBase
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torchrl.collectors import Collector  # SyncDataCollector's name since torchrl 0.11
from torchrl.data.replay_buffers import ReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.data.replay_buffers.storages import LazyTensorStorage
from torchrl.envs import EnvBase, PettingZooWrapper
from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
from torchrl.objectives import ClipPPOLoss, ValueEstimators

from multiprox.env import MultiproxTorchRLEnv, parallel_env
from multiprox.env.world import Outcome


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=200_000, help="total collector frames (world steps)")
    ap.add_argument("--env", default="batched", choices=["batched", "pettingzoo"], help="module docstring")
    ap.add_argument("--worlds", type=int, default=64, help="worlds of the batched env")
    ap.add_argument("--robots", type=int, default=4)
    ap.add_argument("--humans", type=int, default=10)
    ap.add_argument("--scenario", default="circle_crossing", choices=["circle_crossing", "corridor"])
    ap.add_argument("--social", default="base", help="reward.social of the env (base, proxemic, ...)")
    ap.add_argument("--time-limit", type=int, default=100, help="robot steps per episode")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--frames-per-batch",
        type=int,
        default=4096,
        help="world steps per iteration (batched: rounded down to a multiple of --worlds)",
    )
    ap.add_argument("--minibatch", type=int, default=1000, help="env steps (x robots) per minibatch")
    ap.add_argument("--epochs", type=int, default=10)
    ap.add_argument("--lr", type=float, default=3e-4)
    ap.add_argument("--gamma", type=float, default=0.99)
    ap.add_argument("--lmbda", type=float, default=0.95)
    ap.add_argument("--clip", type=float, default=0.2)
    ap.add_argument("--entropy", type=float, default=1e-3)
    ap.add_argument("--max-grad-norm", type=float, default=1.0)
    ap.add_argument("--hidden", type=int, default=256)
    ap.add_argument("--ippo", action="store_true", help="decentralised critic (IPPO) instead of MAPPO's")
    ap.add_argument("--collect-only", action="store_true", help="collection only: frames/s, no training")
    ap.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    return ap.parse_args(argv)


def make_env(args: argparse.Namespace) -> EnvBase:
    if args.env == "batched":
        return MultiproxTorchRLEnv(
            args.worlds,
            scenario=args.scenario,
            num_robots=args.robots,
            num_humans=args.humans,
            time_limit=args.time_limit,
            social=args.social,
            seed=args.seed,
            observation="flat",  # the flat vector only: what the networks read, fewest entries per step
        )
    base = parallel_env(
        scenario=args.scenario,
        num_robots=args.robots,
        num_humans=args.humans,
        time_limit=args.time_limit,
        social=args.social,
    )  # default mode: agent removal
    return PettingZooWrapper(base, use_mask=True, done_on_any=False, seed=args.seed)


def make_policy_and_critic(env: EnvBase, group: str, hidden: int = 256, centralised_critic=True):
    """Parameter-shared MultiAgentMLP actor (TanhNormal inside the velocity box); critic on every
    robot's observation (MAPPO, one head per robot) or, ``centralised_critic=False``, on its own
    (IPPO, shared)."""
    n_agents = len(env.group_map[group])
    obs_dim = env.observation_spec[group, "observation"].shape[-1]
    action_spec = env.full_action_spec_unbatched[group, "action"]
    actor_net = torch.nn.Sequential(
        MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=2 * action_spec.shape[-1],
            n_agents=n_agents,
            centralized=False,
            share_params=True,
            depth=2,
            num_cells=hidden,
            activation_class=torch.nn.Tanh,
        ),
        NormalParamExtractor(),
    )
    actor = TensorDictModule(
        actor_net, in_keys=[(group, "observation")], out_keys=[(group, "loc"), (group, "scale")]
    )
    policy = ProbabilisticActor(
        actor,
        spec=action_spec,
        in_keys=[(group, "loc"), (group, "scale")],
        out_keys=[(group, "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=True,
        log_prob_key=(group, "log_prob"),
    )
    # a centralised MultiAgentMLP with shared parameters gives every robot the same value; the
    # rewards and episode ends are per robot, so the centralised critic has one head per robot
    critic_net = MultiAgentMLP(
        n_agent_inputs=obs_dim,
        n_agent_outputs=1,
        n_agents=n_agents,
        centralized=centralised_critic,
        share_params=not centralised_critic,
        depth=2,
        num_cells=hidden,
        activation_class=torch.nn.Tanh,
    )
    critic = TensorDictModule(critic_net, in_keys=[(group, "observation")], out_keys=[(group, "state_value")])
    return policy, critic


def make_loss(policy, critic, group: str, clip=0.2, entropy=1e-3, gamma=0.99, lmbda=0.95) -> ClipPPOLoss:
    # reduction="none": per (step, robot) losses, averaged over the mask by ppo_loss;
    # normalize_advantage=False: add_advantage normalises over the mask instead
    loss = ClipPPOLoss(
        actor_network=policy,
        critic_network=critic,
        clip_epsilon=clip,
        entropy_coeff=entropy,
        normalize_advantage=False,
        reduction="none",
    )
    # GAE on each robot's own flags (done_on_any=False keeps them per agent), not the root done
    loss.set_keys(
        reward=(group, "reward"),
        action=(group, "action"),
        value=(group, "state_value"),
        sample_log_prob=(group, "log_prob"),
        done=(group, "done"),
        terminated=(group, "terminated"),
        advantage=(group, "advantage"),
        value_target=(group, "value_target"),
    )
    loss.make_value_estimator(ValueEstimators.GAE, gamma=gamma, lmbda=lmbda)
    return loss


def masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` over mask-True entries (``mask`` broadcasts from the left over ``x``)."""
    m = mask.reshape(mask.shape + (1,) * (x.dim() - mask.dim())).expand_as(x)
    return torch.where(m, x, torch.zeros_like(x)).sum() / m.sum().clamp(min=1)


def add_advantage(loss: ClipPPOLoss, data: TensorDictBase, group: str) -> TensorDictBase:
    """GAE over the batch (time along the last batch dim), then advantage normalisation over acting
    robots only.

    A robot's GAE recursion stops at its own finishing step (its ``done``), so the junk transitions
    after it never enter the advantage of a real one; they are zeroed, and excluded from the mean/std.
    """
    with torch.no_grad():
        loss.value_estimator(
            data, params=loss.critic_network_params, target_params=loss.target_critic_network_params
        )
        adv = data.get((group, "advantage"))  # (..., T, n, 1)
        mask = data.get((group, "mask")).unsqueeze(-1)  # (..., T, n, 1): the robot acted in this step
        mean = masked_mean(adv, mask)
        std = masked_mean((adv - mean) ** 2, mask).sqrt()
        data.set((group, "advantage"), torch.where(mask, (adv - mean) / (std + 1e-8), torch.zeros_like(adv)))
    return data


def ppo_loss(loss: ClipPPOLoss, batch: TensorDictBase, group: str) -> tuple[torch.Tensor, dict]:
    """Clipped PPO objective + critic + entropy loss, each averaged over the robots that acted."""
    parts = loss(batch)
    mask = batch.get((group, "mask"))  # (B, n)
    terms = {k: masked_mean(parts[k], mask) for k in ("loss_objective", "loss_critic", "loss_entropy")}
    return sum(terms.values()), {k: float(v.detach()) for k, v in terms.items()}


def episode_stats(data: TensorDictBase, group: str) -> dict:
    """Robot episodes that ended in this batch: count, mean return, success / collision rate
    (and ``env_episodes``: episodes of the whole env, every robot done, that ended in it)."""
    ended = data.get((group, "mask")) & data.get(("next", group, "done")).squeeze(-1)
    info = data.get(("next", group, "info"))
    ret = info.get("episode_return")[ended]
    outcome = info.get("episode_outcome")[ended]
    n = int(ended.sum())
    return {
        "episodes": n,
        "env_episodes": int(data.get(("next", "done")).sum()),
        "mean_return": float(ret.mean()) if n else math.nan,
        "success_rate": float((outcome == Outcome.SUCCESS).float().mean()) if n else math.nan,
        "collision_rate": float((outcome == Outcome.COLLISION).float().mean()) if n else math.nan,
    }


def main(argv=None) -> list[dict]:
    """Train; return one stats dict per iteration (also printed). ``collect_s`` / ``collect_cpu_s``:
    the wall-clock / process CPU seconds the collector took for the batch (``--collect-only``:
    collection alone, no training)."""
    args = parse_args(argv)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    env = make_env(args)
    (group,) = env.group_map  # one group: every robot shares the policy
    policy, critic = make_policy_and_critic(env, group, args.hidden, centralised_critic=not args.ippo)
    loss = make_loss(policy, critic, group, args.clip, args.entropy, args.gamma, args.lmbda)
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr)

    n_env = env.batch_size.numel()  # worlds stepped per env step
    fpb = max(n_env, min(args.frames_per_batch, args.steps) // n_env * n_env)
    collector = Collector(env, policy, frames_per_batch=fpb, total_frames=args.steps, device="cpu")
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(fpb),
        sampler=SamplerWithoutReplacement(),
        batch_size=min(args.minibatch, fpb),
    )
    history, frames, t0 = [], 0, time.perf_counter()
    tc, cc = time.perf_counter(), time.process_time()
    for it, data in enumerate(collector):
        collect_s, collect_cpu_s = time.perf_counter() - tc, time.process_time() - cc
        frames += data.numel()
        stats = {"iter": it, "frames": frames, "collect_s": collect_s, "collect_cpu_s": collect_cpu_s}
        stats.update(episode_stats(data, group))
        parts = {"loss_objective": math.nan, "loss_critic": math.nan, "loss_entropy": math.nan}
        if not args.collect_only:
            add_advantage(loss, data, group)  # over [worlds, time] (batched) or [time]
            buffer.extend(data.reshape(-1))
            for _ in range(args.epochs):
                for _ in range(max(1, fpb // buffer.batch_size)):
                    total, parts = ppo_loss(loss, buffer.sample(), group)
                    total.backward()
                    torch.nn.utils.clip_grad_norm_(loss.parameters(), args.max_grad_norm)
                    optim.step()
                    optim.zero_grad()
            collector.update_policy_weights_()
        stats.update(parts, seconds=time.perf_counter() - t0)
        history.append(stats)
        print(
            f"iter {it:3d}  frames {frames:7d}  episodes {stats['episodes']:4d}  "
            f"return {stats['mean_return']:8.3f}  success {stats['success_rate']:.3f}  "
            f"collision {stats['collision_rate']:.3f}  critic {parts['loss_critic']:.3f}  "
            f"collect {data.numel() / collect_s:6.0f} frames/s "
            f"({data.numel() / collect_cpu_s:6.0f} per CPU s)  "
            f"{stats['seconds']:.1f}s",
            flush=True,
        )
        tc, cc = time.perf_counter(), time.process_time()
    collector.shutdown()
    env.close()
    return history


if __name__ == "__main__":
    main()
