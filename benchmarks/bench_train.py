"""Training throughput: env (world) steps per second including the PPO updates.

    python benchmarks/bench_train.py [--worlds 32] [--rollout 64] [--updates 3] [--humans 5]
                                     [--robots 1] [--threads 0] [--quick]

For each network (attngraph, multisoc) x preset (small, paper) x reward (base, proxemic) it runs
one warm-up update (numba / torch warm-up), then times ``--updates`` full updates (rollout + PPO)
and reports the steps/s of the fastest one (robust to other processes on a shared machine) and
of the median one, the rollout / update split, and the ratio to the first case
(attngraph/small/base) measured in the same run. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import tempfile
import time

import torch

from multiprox.config import load_config
from multiprox.mappo.ppo import ppo_update
from multiprox.mappo.trainer import Trainer


def bench_case(network: str, preset: str, social: str, args) -> dict:
    over = {"policy.network": network, "policy.preset": preset, "reward.social": social,
            "env.num_humans": args.humans, "env.num_robots": args.robots,
            "train.num_worlds": args.worlds, "train.rollout_steps": args.rollout,
            "train.chunk_len": min(16, args.rollout), "train.total_steps": 10 ** 9,
            "train.tensorboard": False, "train.progress_bar": False,
            "train.torch_threads": args.threads}
    cfg = load_config(None, over)
    with tempfile.TemporaryDirectory() as d:
        tr = Trainer(cfg, d)
        tr.collect_rollout()
        ppo_update(tr.policy, tr.optimizer, tr.buffer, cfg.train, tr.value_norm)
        rolls, upds = [], []
        for _ in range(args.updates):
            t0 = time.perf_counter()
            tr.collect_rollout()
            t1 = time.perf_counter()
            ppo_update(tr.policy, tr.optimizer, tr.buffer, cfg.train, tr.value_norm)
            t2 = time.perf_counter()
            rolls.append(t1 - t0)
            upds.append(t2 - t1)
    # best of the timed updates: robust to other processes on a shared machine
    steps = tr.steps_per_update
    i = min(range(len(rolls)), key=lambda j: rolls[j] + upds[j])
    med = statistics.median(r + u for r, u in zip(rolls, upds))
    return {"network": network, "preset": preset, "reward": social,
            "params": tr.net.num_parameters(),
            "steps_per_s": round(steps / (rolls[i] + upds[i]), 1),
            "steps_per_s_median": round(steps / med, 1),
            "rollout_steps_per_s": round(steps / min(rolls), 1),
            "rollout_s": round(min(rolls), 3), "update_s": round(min(upds), 3)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worlds", type=int, default=32)
    p.add_argument("--rollout", type=int, default=64)
    p.add_argument("--updates", type=int, default=3)
    p.add_argument("--humans", type=int, default=5)
    p.add_argument("--robots", type=int, default=1)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--quick", action="store_true", help="small preset only")
    args = p.parse_args()
    presets = ["small"] if args.quick else ["small", "paper"]
    results = []
    for network in ("attngraph", "multisoc"):
        for preset in presets:
            for social in ("base", "proxemic"):
                try:
                    results.append(bench_case(network, preset, social, args))
                except Exception as e:  # report the failing case, keep measuring the others
                    results.append({"network": network, "preset": preset, "reward": social,
                                    "error": f"{type(e).__name__}: {e}"})
    base = results[0].get("steps_per_s")
    for r in results:
        if base and "steps_per_s" in r:
            r["ratio_vs_attngraph_small_base"] = round(r["steps_per_s"] / base, 3)
    print(json.dumps({"machine": {"cpu": platform.processor() or platform.machine(),
                                  "torch_threads": torch.get_num_threads(),
                                  "torch": torch.__version__},
                      "settings": vars(args), "results": results}, indent=2))


if __name__ == "__main__":
    main()
