"""Pictures of one scene (``multiprox render``): a frame after some steps of the straight
policy, the proxemic cost map of robot 0 (the paper's Figure 2), or a GIF of a whole episode."""

from __future__ import annotations

from multiprox.config import Config
from multiprox.env.world import World
from multiprox.eval.runner import StraightPolicy, run_suite


def render_scene(cfg: Config, out: str, seed: int = 0, steps: int = 20, costmap: bool = False) -> str:
    """Step one world of ``cfg`` (reset with ``seed``) ``steps`` times with the straight policy
    (or to the end of the episode), then write its frame, or with ``costmap`` its cost map, to
    ``out``; returns what was written."""
    world = World(cfg, 1)
    world.reset(seed)
    pol = StraightPolicy()
    for _ in range(steps):
        world.step(pol(world.observations(), world, None))
        if world.episode_done()[0]:
            break
    if costmap:
        from multiprox.env.render import save_costmap_figure  # matplotlib (import time)

        maps = save_costmap_figure(world, out)
        return f"{out} (C_t = {float(maps['C']):.4f})"
    from PIL import Image

    from multiprox.env.render import render_frame

    Image.fromarray(render_frame(world, 0)).save(out)
    return out


def render_episode_gif(cfg: Config, path: str, seed: int = 0) -> str:
    """An animated GIF of one episode of the straight policy."""
    from multiprox.eval.plots import animate_episode  # matplotlib (import time)

    ep = run_suite(cfg, StraightPolicy(), episodes=1, seed=seed, record=True)["trajectories"][0]
    animate_episode(ep, path, fov_range=ep["fov_range"], fov_angle=ep["fov_angle"])
    return path
