"""Spawn stress test: resets at the edge of every capacity bound that validation accepts.

    python benchmarks/spawn_stress.py [--resets 10000] [--only corridor]

For each edge config (the most humans validation accepts, with 1 and 3 robots, with and
without ``randomize_attributes``, in both scenarios, plus the geometric edges: the largest
``min_start_goal`` and the narrowest / shallowest corridor) it runs ``--resets`` spawns through
``World.reset`` (100 worlds per reset), checks every spawn rule on every spawn, and prints the
failures (exceptions), rule violations, how often the fallback layout was used, and the time per
spawn. The numbers in docs/reliability.md come from this script.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from multiprox.config import ConfigError, load_config
from multiprox.env.scenarios import max_humans
from multiprox.env.world import World


def violations(w: World) -> int:
    """Spawns (worlds) of a freshly reset World that break a spawn rule."""
    e, s = w.cfg.env, w.state
    K = w.K
    gap = e.spawn_gap - 1e-9
    pts = np.concatenate([s.robot_pos, s.robot_goal, s.human_pos, s.human_goal], axis=1)  # (B, 2K+2H, 2)
    rad = np.concatenate([s.robot_radius, s.robot_radius, s.human_radius, s.human_radius], axis=1)
    H = w.H
    agent = np.concatenate([np.arange(K), np.arange(K), K + np.arange(H), K + np.arange(H)])
    is_goal = np.concatenate([np.zeros(K), np.ones(K), np.zeros(H), np.ones(H)]).astype(bool)
    robot = agent < K
    # pairs that the rule constrains: different agents; two robots only start-start / goal-goal
    ok_pair = agent[:, None] != agent[None]
    both_robots = robot[:, None] & robot[None]
    ok_pair &= ~both_robots | (is_goal[:, None] == is_goal[None])
    d = np.linalg.norm(pts[:, :, None] - pts[:, None], axis=-1)
    need = rad[:, :, None] + rad[:, None] + gap
    bad = ((d < need) & ok_pair[None]).any(axis=(1, 2))
    if e.scenario == "circle_crossing":
        c = e.circle_crossing
        rs, rg = s.robot_pos, s.robot_goal
        bad |= (np.abs(np.concatenate([rs, rg], 1)) > c.robot_square + 1e-9).any(axis=(1, 2))
        bad |= (np.linalg.norm(rs - rg, axis=-1) < c.min_start_goal - 1e-9).any(axis=1)
        bad |= ~np.isclose(s.human_goal, -s.human_pos).all(axis=(1, 2))
        r = np.linalg.norm(s.human_pos, axis=-1)
        bad |= (np.abs(r - c.circle_radius) > c.position_noise * math.sqrt(2) + 1e-9).any(axis=1)
    else:
        c = e.corridor
        for p, r, top in (
            (s.robot_pos, s.robot_radius, False),
            (s.robot_goal, s.robot_radius, True),
            (s.human_pos, s.human_radius, True),
            (s.human_goal, s.human_radius, False),
        ):
            y = p[..., 1] if top else -p[..., 1]
            bad |= (
                (np.abs(p[..., 0]) > c.width / 2 - r)
                | (y < c.length / 2 - c.band - 1e-9)
                | (y > c.length / 2 - r)
            ).any(axis=1)
    return int(bad.sum())


def edges() -> list[tuple[str, dict]]:
    out = []
    for sc in ("circle_crossing", "corridor"):
        for k in (1, 3):
            for rnd in (False, True):
                base = {"env.scenario": sc, "env.num_robots": k, "env.humans.randomize_attributes": rnd}
                h = max_humans(load_config(None, {**base, "env.num_humans": 0}).env)
                out.append((f"{sc} K={k} random_attr={rnd} H={h} (max)", {**base, "env.num_humans": h}))
    for rnd in (False, True):
        base = {
            "env.circle_crossing.min_start_goal": 12.0,
            "env.num_robots": 3,
            "env.humans.randomize_attributes": rnd,
        }
        h = max_humans(load_config(None, {**base, "env.num_humans": 0}).env)
        out.append(
            (
                f"circle_crossing min_start_goal=12 (max) K=3 random_attr={rnd} H={h} (max)",
                {**base, "env.num_humans": h},
            )
        )
        r = 0.5 if rnd else 0.3
        m = r + 0.1
        base = {
            "env.scenario": "corridor",
            "env.num_robots": 1,
            "env.humans.randomize_attributes": rnd,
            "env.corridor.width": 2 * m,
            "env.corridor.band": m,
        }
        h = max_humans(load_config(None, {**base, "env.num_humans": 0}).env)
        out.append(
            (
                f"corridor width={2 * m:g} band={m:g} (min) K=1 random_attr={rnd} H={h} (max)",
                {**base, "env.num_humans": h},
            )
        )
    # the crowds of issue 12 that validation still accepts
    for ov in (
        {"env.scenario": "corridor", "env.num_humans": 25, "env.num_robots": 3},
        {
            "env.scenario": "corridor",
            "env.num_humans": 15,
            "env.num_robots": 3,
            "env.humans.randomize_attributes": True,
        },
    ):
        out.append(("issue: " + " ".join(f"{k.split('.')[-1]}={v}" for k, v in ov.items()), ov))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resets", type=int, default=10_000)
    ap.add_argument("--only", default=None, help="run only the edges whose name contains this")
    args = ap.parse_args()
    B = 100
    print(
        f"{'config':<72} {'spawns':>7} {'fail':>5} {'bad':>4} {'fallback':>9} {'agents':>7} {'ms/spawn':>9}"
    )
    for name, ov in edges():
        if args.only and args.only not in name:
            continue
        try:
            cfg = load_config(None, ov)
        except ConfigError as e:
            print(f"{name:<72} refused: {e}")
            continue
        w = World(cfg, B)
        fails = bad = 0
        t0 = time.perf_counter()
        n = 0
        seed = 0
        while n < args.resets:
            try:
                w.reset(seed)
                bad += violations(w)
            except Exception as e:  # noqa: BLE001 -- counted, the point of the script
                fails += 1
                print(f"  seed {seed}: {type(e).__name__}: {e}")
            n += B
            seed += 1
        dt = time.perf_counter() - t0
        print(
            f"{name:<72} {n:>7} {fails:>5} {bad:>4} {w.scenario.fallbacks / n:>9.2%} "
            f"{w.scenario.fallback_agents / (n * (w.K + w.H)):>7.2%} {1e3 * dt / n:>9.3f}"
        )


if __name__ == "__main__":
    main()
