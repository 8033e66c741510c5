"""TTC of the reference policies against the TTC horizon (docs/metrics.md, "Why a horizon").

    python benchmarks/ttc_horizon.py [--episodes 500] [--seed 10000]

For each scenario config and reference policy: the per-step TTC distribution on successful
episodes without a horizon, then for each horizon the suite value (mean over the successful
episodes with a value) with its std over those episodes and their number. The episodes run once;
the metrics are recomputed from the recorded trajectories for every horizon.
"""

from __future__ import annotations

import argparse

import numpy as np

HORIZONS = (None, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0)


def per_step_ttc(tr, dt):
    from multiprox.eval.metrics import surface_distances, time_to_collision

    r, h, hv = tr["robot_xy"], tr["human_xy"], tr["human_vel"]
    d = surface_distances(r, h, tr["robot_radius"], tr["human_radius"])[1:]
    near = np.argmin(d, axis=1)
    i = np.arange(len(near))
    t = time_to_collision(
        h[1:][i, near] - r[1:],
        hv[1:][i, near] - np.diff(r, axis=0) / dt,
        tr["robot_radius"] + tr["human_radius"][near],
    )
    return t[np.isfinite(t)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--seed", type=int, default=10_000)
    args = ap.parse_args(argv)
    from multiprox.config import CONFIG_DIR, load_config
    from multiprox.eval.metrics import episode_metrics
    from multiprox.eval.runner import REFERENCE_POLICIES, run_suite

    for sc in ("circle_crossing", "corridor"):
        cfg = load_config(CONFIG_DIR / f"{sc}.yaml")
        for name, cls in sorted(REFERENCE_POLICIES.items()):
            out = run_suite(cfg, cls(), episodes=args.episodes, seed=args.seed, record=True)
            ok = [t for t in out["trajectories"] if t["outcome"] == "success"]
            steps = np.concatenate([per_step_ttc(t, cfg.env.dt) for t in ok] or [np.zeros(0)])
            print(
                f"{sc} / {name}: {len(ok)} successes of {args.episodes}, {steps.size} steps on a "
                "collision course"
            )
            if steps.size:
                q = np.quantile(steps, [0.5, 0.9, 0.99, 1.0])
                print("  per-step TTC median / p90 / p99 / max: " + " / ".join(f"{x:.2f}" for x in q))
            for hz in HORIZONS:
                v = np.array(
                    [
                        episode_metrics(
                            t["robot_xy"],
                            t["human_xy"],
                            dt=cfg.env.dt,
                            robot_radius=t["robot_radius"],
                            human_radius=t["human_radius"],
                            outcome="success",
                            human_vel=t["human_vel"],
                            ttc_horizon=hz,
                        )["TTC"]
                        for t in ok
                    ]
                )
                v = v[np.isfinite(v)]
                val = f"{v.mean():.2f} ± {v.std():.2f} (n {v.size})" if v.size else "- (n 0)"
                print(f"  horizon {hz}: {val}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
