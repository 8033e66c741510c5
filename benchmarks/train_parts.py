"""Where a training update's time goes, in process CPU time (robust beside other jobs).

    python benchmarks/train_parts.py [--network attngraph|multisoc] [--robots K] [--social proxemic]
        [--humans 15] [--updates 3]

A ``Trainer`` with the small preset's CPU settings (32 worlds x 64 steps, chunks of 16, 4 epochs x
4 minibatches, one torch / numba thread), one warm-up update, then ``--updates`` timed ones:
rollout and PPO update per 2048 env steps, and inside the rollout the env step, the policy's
acting pass, the R_p kernel, the buffer writes, GAE and the episode log. Times are
``time.process_time`` (this process's CPU time: other processes on the machine do not count,
though they still slow it through shared caches), so two trees compared in alternating processes
(``PYTHONPATH=<tree> python -P benchmarks/train_parts.py``) give robust ratios on a busy machine.
Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--network", default="attngraph", choices=["attngraph", "multisoc"])
    p.add_argument("--robots", type=int, default=1)
    p.add_argument("--humans", type=int, default=15)
    p.add_argument("--social", default="proxemic")
    p.add_argument("--updates", type=int, default=3)
    args = p.parse_args(argv)

    import torch

    import multiprox.reward.proxemic as proxemic
    from multiprox.config import load_config
    from multiprox.mappo.trainer import Trainer

    torch.set_num_threads(1)
    sets = {
        "policy.network": args.network, "policy.preset": "small", "env.num_humans": args.humans,
        "env.num_robots": args.robots, "reward.social": args.social, "train.num_worlds": 32,
        "train.rollout_steps": 64, "train.chunk_len": 16, "train.epochs": 4, "train.minibatches": 4,
        "train.value_norm": True, "train.torch_threads": 1, "train.update_threads": 1,
        "train.numba_threads": 1, "train.progress_bar": False, "train.tensorboard": False,
        "train.total_steps": 10**8,
    }  # fmt: skip
    cfg = load_config(None, overrides=[f"{k}={v}" for k, v in sets.items()])
    tr = Trainer(cfg, tempfile.mkdtemp(prefix="train_parts-"))
    parts: dict[str, float] = {}

    def timed(obj, name, key):
        f = getattr(obj, name)

        def g(*a, **k):
            t0 = time.process_time()
            r = f(*a, **k)
            parts[key] = parts.get(key, 0.0) + time.process_time() - t0
            return r

        setattr(obj, name, g)

    timed(tr.env, "step", "env_step")
    timed(tr.policy, "act", "policy_act")
    timed(tr.log, "record", "episode_log")
    timed(tr.buffer, "insert_policy_step", "buffer_policy")
    timed(tr.buffer, "insert_env_step", "buffer_env")
    timed(tr.buffer, "compute_returns", "gae")
    timed(proxemic, "_cost_iso", "rp_kernel")
    tr.collect_rollout()
    tr.update_policy()
    parts.clear()
    steps0, robot0 = tr.env_steps, tr.robot_steps
    rollout = update = 0.0
    for _ in range(args.updates):
        t0 = time.process_time()
        tr.collect_rollout()
        t1 = time.process_time()
        tr.update_policy()
        rollout += t1 - t0
        update += time.process_time() - t1
    n = args.updates
    env_steps, robot_steps = tr.env_steps - steps0, tr.robot_steps - robot0
    out = {
        **vars(args),
        "rollout_s": round(rollout / n, 4),
        "update_s": round(update / n, 4),
        "env_steps_per_cpu_s": round(env_steps / (rollout + update), 1),
        "robot_steps_per_cpu_s": round(robot_steps / (rollout + update), 1),
        "parts_s": {k: round(v / n, 4) for k, v in sorted(parts.items(), key=lambda kv: -kv[1])},
        "loadavg": os.getloadavg(),
    }
    tr.release()
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
