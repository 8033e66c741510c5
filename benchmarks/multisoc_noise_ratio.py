"""MultiSoc's PPO ratio at theta = theta_old: the update re-using the rollout's Gumbel noise (what
the trainer does) against the update drawing fresh noise (what it did before).

    python benchmarks/multisoc_noise_ratio.py --updates 20 --robots 3 --humans 15

Trains a MultiSoc (small) for ``--updates`` updates, then collects one more rollout and evaluates
its actions with the parameters that collected them, once with the stored noise and once with
fresh noise, and prints the fraction of acting robot-steps whose ratio leaves [1 - clip, 1 + clip]
for the paper's clip (0.07) and 0.2. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import tempfile

import torch


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--updates", type=int, default=20)
    ap.add_argument("--robots", type=int, default=3)
    ap.add_argument("--humans", type=int, default=15)
    ap.add_argument("--preset", default="small")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from multiprox.config import load_config
    from multiprox.mappo.trainer import Trainer

    torch.set_num_threads(1)
    cfg = load_config(
        None,
        {
            "policy.network": "multisoc",
            "policy.preset": args.preset,
            "env.num_robots": args.robots,
            "env.num_humans": args.humans,
            "train.num_worlds": 16,
            "train.rollout_steps": 64,
            "train.chunk_len": 16,
            "train.total_steps": 16 * 64 * (args.updates + 1),
            "seed": args.seed,
            "train.progress_bar": False,
        },
    )
    with tempfile.TemporaryDirectory() as d:
        tr = Trainer(cfg, d)
        tr.run(max_updates=args.updates)
        tr.policy.train()
        tr.collect_rollout()
        data = tr.buffer.chunked()
        acting = data["acting"]
        out = {
            "updates": args.updates,
            "robots": args.robots,
            "humans": args.humans,
            "preset": args.preset,
            "acting_steps": int(acting.sum()),
        }
        with torch.no_grad():
            for name, obs in (
                ("stored_noise", data["obs"]),
                ("fresh_noise", {k: v for k, v in data["obs"].items() if k != "gumbel"}),
            ):
                logp, _, _ = tr.policy.evaluate_actions(
                    obs, data["hidden"], data["resets"], data["actions"], data["state"]
                )
                ratio = (logp - data["log_probs"]).exp()[acting]
                out[name] = {
                    "max_abs_log_ratio": float((logp - data["log_probs"])[acting].abs().max()),
                    **{f"clip_frac_{c}": float(((ratio - 1).abs() > c).float().mean()) for c in (0.07, 0.2)},
                }
    print(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    main()
