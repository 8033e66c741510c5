"""Environment throughput: robot-steps/s of VectorEnv (no policy in the loop).

    python benchmarks/bench_env.py [--seconds 3] [--threads N] [--human-model orca|social_force|mixed]
                                   [--skip-throughput] [--skip-social] [--skip-human-models]

Prints JSON: for B in {1, 64}, 15 humans, 1 and 3 robots, base reward; at B = 64 with one robot,
every social term against base measured in the same run (overhead ratio); and at B = 64, one
robot, 15 humans, base reward, every human model against ORCA in the same run (``human_models``:
the models measured in turn, ``--repeats`` rounds, best of the rounds each, ratio to ORCA).
``--human-model`` picks the humans of the first two sections. Random actions (uniform in the
unit disc) drive the robots; auto-reset is included in the timing.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def measure(B, K, H, social="base", scenario="circle_crossing", seconds=3.0, seed=0, human_model="orca"):
    from multiprox.env import VectorEnv

    env = VectorEnv(B, scenario=scenario, num_robots=K, num_humans=H, social=social, human_model=human_model)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    acts = rng.uniform(-1, 1, size=(512, B, K, 2))
    for i in range(20):  # warm-up (numba compile, caches)
        env.step(acts[i % 512])
    n, robot_steps = 0, 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, _, _, info = env.step(acts[n % 512])
        robot_steps += int(info["acting"].sum())
        n += 1
    dt = time.perf_counter() - t0
    return {
        "B": B,
        "robots": K,
        "humans": H,
        "social": social,
        "scenario": scenario,
        "human_model": human_model,
        "vector_steps_per_s": n / dt,
        "world_steps_per_s": n * B / dt,
        "robot_steps_per_s": robot_steps / dt,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--threads", type=int, default=0, help="numba threads (0: default)")
    ap.add_argument("--skip-social", action="store_true")
    ap.add_argument("--skip-throughput", action="store_true")
    ap.add_argument("--skip-human-models", action="store_true")
    ap.add_argument("--human-model", default="orca", choices=("orca", "social_force", "mixed"))
    ap.add_argument("--repeats", type=int, default=3, help="rounds of the human-model comparison")
    args = ap.parse_args()
    hm = args.human_model
    import numba

    if args.threads:
        numba.set_num_threads(args.threads)
    out = {"numba_threads": numba.get_num_threads(), "throughput": [], "social_terms": [], "human_models": []}
    if not args.skip_throughput:
        for scenario in ("circle_crossing", "corridor"):
            for B in (1, 64):
                for K in (1, 3):
                    out["throughput"].append(
                        measure(B, K, 15, scenario=scenario, seconds=args.seconds, human_model=hm)
                    )
    if not args.skip_social:
        base = measure(64, 1, 15, "base", seconds=args.seconds, human_model=hm)
        for social in ("base", "distance", "velocity", "proxemic", "proxemic_anisotropic"):
            r = measure(64, 1, 15, social, seconds=args.seconds, human_model=hm)
            r["ratio_to_base"] = r["robot_steps_per_s"] / base["robot_steps_per_s"]
            out["social_terms"].append(r)
    if not args.skip_human_models:
        for scenario in ("circle_crossing", "corridor"):
            best = {}
            for _ in range(max(args.repeats, 1)):  # interleaved, so load drifts hit every model alike
                for model in ("orca", "social_force", "mixed"):
                    r = measure(64, 1, 15, scenario=scenario, seconds=args.seconds, human_model=model)
                    if model not in best or r["robot_steps_per_s"] > best[model]["robot_steps_per_s"]:
                        best[model] = r
            for r in best.values():
                r["ratio_to_orca"] = r["robot_steps_per_s"] / best["orca"]["robot_steps_per_s"]
                out["human_models"].append(r)
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
