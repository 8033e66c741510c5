"""Regenerate the check figures in docs/img/ from synthetic data (no simulator, no training).

python docs/img/make_figures.py
"""

import math
import os

import numpy as np

from multiprox.eval.metrics import surface_distances
from multiprox.eval.plots import (
    animate_episode,
    plot_heatmaps,
    plot_metrics_vs_param,
    plot_trajectories,
)

HERE = os.path.dirname(os.path.abspath(__file__))
DT = 0.25


def arc_path(start, goal, bulge, speed=1.0):
    """Robot path start -> goal bending sideways by `bulge` m, walked at `speed`."""
    s = np.linspace(0, 1, 400)
    a, b = np.asarray(start, float), np.asarray(goal, float)
    d = b - a
    n = np.array([-d[1], d[0]]) / np.linalg.norm(d)
    pts = a + s[:, None] * d + (bulge * np.sin(np.pi * s))[:, None] * n
    seg = np.r_[0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
    steps = np.arange(0, seg[-1], speed * DT)
    xy = np.stack([np.interp(steps, seg, pts[:, 0]), np.interp(steps, seg, pts[:, 1])], -1)
    return np.vstack([xy, b])


def walkers(starts, goals, n_steps, speed=1.0):
    out = np.zeros((n_steps, len(starts), 2))
    p = np.array(starts, float)
    g = np.array(goals, float)
    for t in range(n_steps):
        out[t] = p
        d = g - p
        dist = np.linalg.norm(d, axis=1, keepdims=True)
        v = np.where(dist > 1e-9, d / np.maximum(dist, 1e-9), 0) * np.minimum(speed, dist / DT)
        p = p + v * DT
    return out


def detected_mask(robot, hum, rng=4.0):
    return surface_distances(robot, hum, 0.3, 0.3) <= rng


def circle_episode(bulge, label, seed=0):
    r = np.random.default_rng(seed)
    robot = arc_path((0.0, -6.0), (0.0, 6.0), bulge)
    ang = r.uniform(0, 2 * np.pi, 8)
    rad = 6 * math.sqrt(2) * 0.6
    starts = np.stack([rad * np.cos(ang), rad * np.sin(ang)], -1)
    hum = walkers(starts, -starts, len(robot), speed=0.7)
    return {
        "robot_xy": robot,
        "human_xy": hum,
        "detected": detected_mask(robot, hum),
        "goal": (0.0, 6.0),
        "outcome": "success",
        "label": label,
    }


def corridor_episode(bulge, label):
    half_w, half_l = 4.25, 8.5
    walls = [
        np.array(
            [
                [-half_w - 0.3, -half_l],
                [-half_w, -half_l],
                [-half_w, half_l],
                [-half_w - 0.3, half_l],
            ]
        ),
        np.array([[half_w, -half_l], [half_w + 0.3, -half_l], [half_w + 0.3, half_l], [half_w, half_l]]),
    ]
    robot = arc_path((0.5, -7.5), (0.5, 7.5), bulge)
    xs = np.array([-3.0, -1.5, 0.0, 1.5, 3.0, -2.2, 0.8, 2.4])
    ys = np.array([7.5, 6.8, 7.9, 7.0, 6.5, 5.5, 5.2, 5.8])
    starts = np.stack([xs, ys], -1)
    goals = np.stack([xs, np.full_like(xs, -8.0)], -1)
    hum = walkers(starts, goals, len(robot), speed=0.8)
    return {
        "robot_xy": robot,
        "human_xy": hum,
        "detected": detected_mask(robot, hum),
        "goal": (0.5, 7.5),
        "outcome": "success",
        "label": label,
        "walls": walls,
    }


def main():
    names = ["Base", "R_d", "R_v", "R_p"]
    bulges = [0.3, 1.0, 1.6, 3.0]
    eps = [circle_episode(b, n) for b, n in zip(bulges, names)]
    eps += [corridor_episode(b * 0.8, n) for b, n in zip(bulges, names)]
    plot_trajectories(eps, os.path.join(HERE, "trajectories.png"), ncols=4, dpi=72)

    ep = circle_episode(2.0, "R_p")
    ep["detected"] = None
    ep = dict(ep)
    from multiprox.eval.plots import normalise_episode

    ne = normalise_episode(ep)
    # 120 deg FOV, 4 m range: detected = inside the sector
    rel = ne["human_xy"] - ne["robot_xy"]
    bearing = np.arctan2(rel[..., 1], rel[..., 0]) - ne["robot_heading"]
    bearing = (bearing + np.pi) % (2 * np.pi) - np.pi
    d = surface_distances(ne["robot_xy"][:, 0], ne["human_xy"])
    ep["detected"] = (d <= 4.0) & (np.abs(bearing) <= np.radians(60))
    animate_episode(
        ep,
        os.path.join(HERE, "episode.gif"),
        fov_range=4.0,
        fov_angle=np.radians(120),
        stride=2,
        dpi=72,
        figsize=(4.0, 4.0),
    )

    rng = np.random.default_rng(1)
    n_h = np.array([5, 10, 15, 20, 25])

    def seeds(base, slope, noise):
        return base + slope * n_h[None, :] + noise * rng.standard_normal((3, len(n_h)))

    curves = {
        "SR": {"base": seeds(0.98, -0.012, 0.02), "R_p": seeds(0.99, -0.010, 0.02)},
        "MD (m)": {"base": seeds(0.62, -0.010, 0.02), "R_p": seeds(0.80, -0.010, 0.02)},
        "SC$_{0.45}$ (%)": {"base": seeds(2.0, 0.6, 0.8), "R_p": seeds(1.0, 0.4, 0.6)},
        "TTC (s)": {"base": seeds(2.6, -0.05, 0.1), "R_p": seeds(3.2, -0.05, 0.1)},
    }
    plot_metrics_vs_param(
        n_h, curves, os.path.join(HERE, "crowd_size.png"), xlabel="number of humans", dpi=80
    )

    angles = np.radians([90, 180, 270, 360])
    ranges = np.array([2.0, 3.0, 4.0, 5.0])
    A, R = np.meshgrid(angles / (2 * np.pi), ranges / 5.0, indexing="ij")
    sr = 0.6 + 0.3 * A * R + 0.02 * rng.standard_normal(A.shape)
    md = 0.3 + 0.35 * A * R + 0.02 * rng.standard_normal(A.shape)
    plot_heatmaps(angles, ranges, sr, md, os.path.join(HERE, "fov_heatmaps.png"), dpi=80)


if __name__ == "__main__":
    main()
