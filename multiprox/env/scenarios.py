"""Scenarios: how a world is laid out and how its agents are spawned.

A scenario only makes and resets worlds (the PettingZoo MPE style): it draws start positions,
goals and per-agent attributes for one world from that world's ``numpy.random.Generator``, tells
where walls are, and draws a new goal for a human that arrived. The world step and the API shells
live elsewhere.

Geometry (all in metres, world frame):

* ``circle_crossing`` (CrowdNav++): humans spawn at angle ~ U[0, 2 pi) on a circle of radius
  ``circle_radius`` (6 sqrt 2) plus U(-noise, noise) per axis; the goal is the antipode of the
  noisy spawn. On arrival a human gets a new goal on the circle (uniform angle, same noise).
  Robots: start and goal ~ U[-6, 6]^2 with ``|start - goal| >= 8``.
* ``corridor`` (MultiSoc-like): a vertical corridor of free width ``width`` (8.5) between two
  wall rectangles (``wall_thickness`` 0.5) spanning y in [-length/2, length/2] (17 m). Humans
  start in the top band (y in [L/2 - band, L/2]) and walk to the bottom band; on arrival their new
  goal is drawn in the band at the other end, so they walk back (humans never teleport). Robots
  start in the bottom band and walk to the top band, against the initial flow.

Spawns use rejection sampling: every start keeps ``r_i + r_j + spawn_gap`` from every other start
and from every goal drawn so far (robots are placed first, then humans).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from multiprox.config import EnvConfig

_MAX_TRIES = 2000


@dataclass
class Spawn:
    """One world's initial layout."""

    robot_pos: np.ndarray  # (K, 2)
    robot_goal: np.ndarray  # (K, 2)
    human_pos: np.ndarray  # (H, 2)
    human_goal: np.ndarray  # (H, 2)
    human_radius: np.ndarray  # (H,)
    human_vpref: np.ndarray  # (H,)


class Scenario:
    name = "base"

    def __init__(self, cfg: EnvConfig):
        self.cfg = cfg

    # --- geometry ----------------------------------------------------------------------------
    def walls(self) -> list[np.ndarray]:
        """Static obstacles as counter-clockwise polygons (RVO2 order). Empty: none."""
        return []

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) for rendering."""
        raise NotImplementedError

    # --- sampling ----------------------------------------------------------------------------
    def _robot_start_goal(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def _human_start_goal(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def new_human_goals(self, rng: np.random.Generator, pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """New goals for the humans at ``pos`` (n, 2) who reached ``goal`` (n, 2)."""
        raise NotImplementedError

    def spawn(self, rng: np.random.Generator) -> Spawn:
        cfg = self.cfg
        K, H = cfg.num_robots, cfg.num_humans
        hc = cfg.humans
        if hc.randomize_attributes:
            human_vpref = rng.uniform(*hc.v_pref_range, size=H)
            human_radius = rng.uniform(*hc.radius_range, size=H)
        else:
            human_vpref = np.full(H, hc.v_pref)
            human_radius = np.full(H, hc.radius)
        r_robot = cfg.robots.radius
        gap = cfg.spawn_gap
        starts: list[np.ndarray] = []
        start_r: list[float] = []
        goals: list[np.ndarray] = []
        goal_r: list[float] = []

        def ok(p, r, pts, rads):
            if not pts:
                return True
            d = np.linalg.norm(np.asarray(pts) - p, axis=1)
            return bool(np.all(d >= np.asarray(rads) + r + gap))

        robot_pos = np.zeros((K, 2))
        robot_goal = np.zeros((K, 2))
        for k in range(K):
            for _ in range(_MAX_TRIES):
                s, g = self._robot_start_goal(rng)
                if ok(s, r_robot, starts, start_r) and ok(g, r_robot, goals, goal_r):
                    break
            else:
                raise RuntimeError(f"{self.name}: could not place robot {k} after {_MAX_TRIES} tries; "
                                   "the scene is too crowded for its spawn rules")
            robot_pos[k], robot_goal[k] = s, g
            starts.append(s), start_r.append(r_robot), goals.append(g), goal_r.append(r_robot)
        human_pos = np.zeros((H, 2))
        human_goal = np.zeros((H, 2))
        for j in range(H):
            r = float(human_radius[j])
            for _ in range(_MAX_TRIES):
                s, g = self._human_start_goal(rng)
                if ok(s, r, starts + goals, start_r + goal_r) and ok(g, r, starts + goals, start_r + goal_r):
                    break
            else:
                raise RuntimeError(f"{self.name}: could not place human {j} after {_MAX_TRIES} tries; "
                                   f"num_humans={H} is too many for this scenario's spawn area")
            human_pos[j], human_goal[j] = s, g
            starts.append(s), start_r.append(r), goals.append(g), goal_r.append(r)
        return Spawn(robot_pos, robot_goal, human_pos, human_goal, human_radius, human_vpref)


class CircleCrossing(Scenario):
    name = "circle_crossing"

    def bounds(self):
        R = self.cfg.circle_crossing.circle_radius + 1.5
        return (-R, R, -R, R)

    def _robot_start_goal(self, rng):
        c = self.cfg.circle_crossing
        while True:
            s = rng.uniform(-c.robot_square, c.robot_square, size=2)
            g = rng.uniform(-c.robot_square, c.robot_square, size=2)
            if np.linalg.norm(s - g) >= c.min_start_goal:
                return s, g

    def _circle_point(self, rng, n):
        c = self.cfg.circle_crossing
        ang = rng.uniform(0.0, 2.0 * np.pi, size=n)
        noise = rng.uniform(-c.position_noise, c.position_noise, size=(n, 2))
        return c.circle_radius * np.stack([np.cos(ang), np.sin(ang)], axis=-1) + noise

    def _human_start_goal(self, rng):
        s = self._circle_point(rng, 1)[0]
        return s, -s

    def new_human_goals(self, rng, pos, goal):
        return self._circle_point(rng, len(pos))


class Corridor(Scenario):
    name = "corridor"

    def walls(self):
        c = self.cfg.corridor
        x0, t, hl = c.width / 2.0, c.wall_thickness, c.length / 2.0
        left = np.array([[-x0 - t, hl], [-x0 - t, -hl], [-x0, -hl], [-x0, hl]])  # counter-clockwise
        right = np.array([[x0, hl], [x0, -hl], [x0 + t, -hl], [x0 + t, hl]])
        return [left, right]

    def bounds(self):
        c = self.cfg.corridor
        w = c.width / 2.0 + c.wall_thickness + 0.5
        h = c.length / 2.0 + 1.0
        return (-w, w, -h, h)

    def _band_point(self, rng, n, top: bool, radius: float):
        c = self.cfg.corridor
        margin = radius + 0.1
        x = rng.uniform(-c.width / 2.0 + margin, c.width / 2.0 - margin, size=n)
        y = rng.uniform(c.length / 2.0 - c.band, c.length / 2.0 - margin, size=n)
        y = y if top else -y
        return np.stack([x, y], axis=-1)

    def _robot_start_goal(self, rng):
        r = self.cfg.robots.radius
        return self._band_point(rng, 1, False, r)[0], self._band_point(rng, 1, True, r)[0]

    def _human_start_goal(self, rng):
        r = self.cfg.humans.radius_range[1] if self.cfg.humans.randomize_attributes else self.cfg.humans.radius
        return self._band_point(rng, 1, True, r)[0], self._band_point(rng, 1, False, r)[0]

    def new_human_goals(self, rng, pos, goal):
        r = self.cfg.humans.radius_range[1] if self.cfg.humans.randomize_attributes else self.cfg.humans.radius
        out = np.empty_like(goal)
        top = goal[:, 1] > 0  # arrived at the top band: walk back down, and vice versa
        nt = int(top.sum())
        out[top] = self._band_point(rng, nt, False, r)
        out[~top] = self._band_point(rng, len(goal) - nt, True, r)
        return out


SCENARIO_CLASSES = {"circle_crossing": CircleCrossing, "corridor": Corridor}


def make_scenario(cfg: EnvConfig) -> Scenario:
    try:
        return SCENARIO_CLASSES[cfg.scenario](cfg)
    except KeyError:
        raise ValueError(f"unknown scenario {cfg.scenario!r}; known: {sorted(SCENARIO_CLASSES)}") from None
