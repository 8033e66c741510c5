"""Rendering: a top-down RGB frame of one world (PIL, fast enough for every step), a window for
``render_mode="human"``, and the proxemic cost-map picture of the paper's Figure 2."""

from __future__ import annotations

import math

import numpy as np
from PIL import Image, ImageDraw

from multiprox.env.sensing import rotate_to_frame
from multiprox.reward.proxemic import ProxemicParams, proxemic_maps

ROBOT = (31, 119, 180)
HUMAN_SEEN = (214, 39, 40)
HUMAN_UNSEEN = (150, 150, 150)
GOAL = (44, 160, 44)
WALL = (60, 60, 60)
FOV = (220, 232, 245)


def render_frame(world, b: int = 0, size: int = 512, robot: int | None = None) -> np.ndarray:
    """(size, size, 3) uint8 picture of world ``b``. Humans detected by any robot (or by
    ``robot`` if given) are red, the others grey; each active robot's FOV is shaded."""
    s, sen = world.state, world.sensed
    xmin, xmax, ymin, ymax = world.scenario.bounds()
    span = max(xmax - xmin, ymax - ymin)
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    scale = size / span

    def px(p):
        return ((p[0] - cx) * scale + size / 2, size / 2 - (p[1] - cy) * scale)

    img = Image.new("RGB", (size, size), (255, 255, 255))
    d = ImageDraw.Draw(img)
    fov_r = world.fov_range
    for k in range(world.K):
        if not s.robot_active[b, k]:
            continue
        c = px(s.robot_pos[b, k])
        r = (fov_r + s.robot_radius[b, k]) * scale
        box = [c[0] - r, c[1] - r, c[0] + r, c[1] + r]
        if world.fov_angle >= 2 * math.pi - 1e-9:
            d.ellipse(box, fill=FOV)
        else:
            th = -math.degrees(s.robot_theta[b, k])  # PIL angles run clockwise in image space
            half = math.degrees(world.fov_angle) / 2
            d.pieslice(box, th - half, th + half, fill=FOV)
    for wall in world.walls:
        d.polygon([px(p) for p in wall], fill=WALL)
    for k in range(world.K):
        g = px(s.robot_goal[b, k])
        d.line([g[0] - 6, g[1] - 6, g[0] + 6, g[1] + 6], fill=GOAL, width=3)
        d.line([g[0] - 6, g[1] + 6, g[0] + 6, g[1] - 6], fill=GOAL, width=3)
    det = sen.human_detected[b] if robot is None else sen.human_detected[b, robot : robot + 1]
    seen = det.any(axis=0) if det.size else np.zeros(world.H, dtype=bool)
    for j in range(world.H):
        c, r = px(s.human_pos[b, j]), s.human_radius[b, j] * scale
        d.ellipse(
            [c[0] - r, c[1] - r, c[0] + r, c[1] + r],
            outline=(0, 0, 0),
            fill=HUMAN_SEEN if seen[j] else HUMAN_UNSEEN,
        )
    for k in range(world.K):
        c, r = px(s.robot_pos[b, k]), s.robot_radius[b, k] * scale
        fill = ROBOT if s.robot_active[b, k] else (170, 190, 210)
        d.ellipse([c[0] - r, c[1] - r, c[0] + r, c[1] + r], outline=(0, 0, 0), fill=fill)
        th = s.robot_theta[b, k]
        tip = px(s.robot_pos[b, k] + s.robot_radius[b, k] * np.array([math.cos(th), math.sin(th)]))
        d.line([c, tip], fill=(255, 255, 255), width=2)
    d.text((6, 6), f"t = {int(s.t[b])}", fill=(0, 0, 0))
    return np.asarray(img, dtype=np.uint8)


def show_frame(frame: np.ndarray, viewer=None):
    """Show a frame in a matplotlib window (render_mode="human"). Returns the viewer handle."""
    import matplotlib.pyplot as plt

    if viewer is None:
        plt.ion()
        fig, ax = plt.subplots(figsize=(6, 6))
        ax.axis("off")
        im = ax.imshow(frame)
        viewer = (fig, im)
    else:
        viewer[1].set_data(frame)
    viewer[0].canvas.draw_idle()
    plt.pause(0.001)
    return viewer


def render_mode_output(world, render_mode, viewer):
    """What a shell's ``render()`` returns for ``render_mode`` (None, "rgb_array" or "human")
    for world 0, and the (possibly new) viewer handle."""
    if render_mode is None:
        return None, viewer
    frame = render_frame(world, 0)
    if render_mode == "rgb_array":
        return frame, viewer
    return None, show_frame(frame, viewer)


def save_costmap_figure(world, path, b: int = 0, k: int = 0, anisotropic: bool | None = None) -> dict:
    """The paper's Figure 2 for robot ``k`` of world ``b``: its cost map M_t, kernel and FOV."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from multiprox.reward.plot import plot_costmap  # matplotlib (import time)

    params = ProxemicParams.from_config(world.cfg)
    if anisotropic is None:
        anisotropic = world.cfg.reward.social == "proxemic_anisotropic"
    sen, s = world.sensed, world.state

    hv = rotate_to_frame(s.human_vel[b], s.robot_theta[b, k])
    maps = proxemic_maps(
        sen.human_rel[b, k], sen.human_detected[b, k], params, human_vel=hv, anisotropic=anisotropic
    )
    fig = plot_costmap(maps, human_xy=sen.human_rel[b, k], mask=sen.human_detected[b, k])
    fig = fig if hasattr(fig, "savefig") else plt.gcf()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return maps
