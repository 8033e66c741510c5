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
  start in the top band (y in [L/2 - band, L/2], band 5 m) and walk to the bottom band; on arrival their new
  goal is drawn in the band at the other end, so they walk back (humans never teleport). Robots
  start in the bottom band and walk to the top band, against the initial flow.

With ``env.humans.random_goal_change`` on, a human may also change its goal on the way
(:meth:`Scenario.changed_human_goals`): in circle crossing to a new point on the circle (as
CrowdNav++), in the corridor to a new point in the band it is walking to.

Spawns use rejection sampling: every start keeps ``r_i + r_j + spawn_gap`` from every other start
and from every goal drawn so far (robots are placed first, then humans).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from multiprox.config import EnvConfig

_BATCH = 16
_MAX_BATCHES = 200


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
    # Candidates are drawn in batches and checked with one array operation each, so a reset costs
    # a few numpy calls per agent (resets happen often during training).
    def _robot_candidates(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        """n candidate (start, goal) pairs for a robot, each (n, 2), already satisfying the
        scenario's own rules (e.g. the minimum start-goal distance)."""
        raise NotImplementedError

    def _human_candidates(self, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError

    def new_human_goals(self, rng: np.random.Generator, pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """New goals for the humans at ``pos`` (n, 2) who reached ``goal`` (n, 2)."""
        raise NotImplementedError

    def changed_human_goals(self, rng: np.random.Generator, pos: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """New goals for the humans at ``pos`` (n, 2) who change their mind on the way to ``goal``
        (``env.humans.random_goal_change``). Default: drawn like the goal after an arrival."""
        return self.new_human_goals(rng, pos, goal)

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
        radii = np.concatenate([np.full(K, cfg.robots.radius), human_radius])
        out_s = np.empty((K + H, 2))
        out_g = np.empty((K + H, 2))
        placed = 0
        for _ in range(_MAX_BATCHES):
            # a batch of candidates for every agent still to place, then one greedy pass in order
            todo = K + H - placed
            n_r = max(K - placed, 0)
            cs = np.empty((todo, _BATCH, 2))
            cg = np.empty((todo, _BATCH, 2))
            if n_r:
                a, b = self._robot_candidates(rng, n_r * _BATCH)
                cs[:n_r], cg[:n_r] = a.reshape(n_r, _BATCH, 2), b.reshape(n_r, _BATCH, 2)
            if todo > n_r:
                a, b = self._human_candidates(rng, (todo - n_r) * _BATCH)
                cs[n_r:], cg[n_r:] = a.reshape(-1, _BATCH, 2), b.reshape(-1, _BATCH, 2)
            placed = _greedy_place(cs, cg, radii, K, cfg.spawn_gap, out_s, out_g, placed)
            if placed == K + H:
                return Spawn(out_s[:K], out_g[:K], out_s[K:], out_g[K:], human_radius, human_vpref)
        who = f"robot {placed}" if placed < K else f"human {placed - K}"
        raise RuntimeError(f"{self.name}: could not place {who} after {_MAX_BATCHES * _BATCH} tries; "
                           f"the scene is too crowded for its spawn area (num_humans={H}, num_robots={K})")


@njit(cache=True)
def _greedy_place(cs, cg, radii, K, gap, out_s, out_g, placed):
    """Place agents ``placed, placed+1, ...`` in order, each at its first candidate that keeps
    clear of everything placed so far (robot starts of robot starts and robot goals of robot
    goals; human starts and goals of every start and goal). Stops at the first agent with no
    valid candidate; returns the number of agents placed."""
    n_todo, n_cand = cs.shape[0], cs.shape[1]
    for a in range(n_todo):
        i = placed + a
        r = radii[i]
        robot = i < K
        found = -1
        for c in range(n_cand):
            ok = True
            for j in range(i):
                dmin = radii[j] + r + gap
                dmin2 = dmin * dmin
                for which in range(4):  # (candidate start|goal) x (placed start|goal)
                    cand_goal = which >= 2
                    other_goal = (which % 2) == 1
                    if robot and cand_goal != other_goal:
                        continue  # robots: starts vs starts, goals vs goals
                    px = cg[a, c, 0] if cand_goal else cs[a, c, 0]
                    py = cg[a, c, 1] if cand_goal else cs[a, c, 1]
                    qx = out_g[j, 0] if other_goal else out_s[j, 0]
                    qy = out_g[j, 1] if other_goal else out_s[j, 1]
                    if (px - qx) ** 2 + (py - qy) ** 2 < dmin2:
                        ok = False
                        break
                if not ok:
                    break
            if ok:
                found = c
                break
        if found < 0:
            return i
        out_s[i, 0], out_s[i, 1] = cs[a, found, 0], cs[a, found, 1]
        out_g[i, 0], out_g[i, 1] = cg[a, found, 0], cg[a, found, 1]
    return placed + n_todo


class CircleCrossing(Scenario):
    name = "circle_crossing"

    def bounds(self):
        R = self.cfg.circle_crossing.circle_radius + 1.5
        return (-R, R, -R, R)

    def _robot_candidates(self, rng, n):
        c = self.cfg.circle_crossing
        outs, outg, have = np.empty((n, 2)), np.empty((n, 2)), 0
        while have < n:
            s = rng.uniform(-c.robot_square, c.robot_square, size=(4 * n, 2))
            g = rng.uniform(-c.robot_square, c.robot_square, size=(4 * n, 2))
            far = ((s - g) ** 2).sum(-1) >= c.min_start_goal ** 2
            take = min(int(far.sum()), n - have)
            outs[have:have + take], outg[have:have + take] = s[far][:take], g[far][:take]
            have += take
        return outs, outg

    def _circle_point(self, rng, n):
        c = self.cfg.circle_crossing
        ang = rng.uniform(0.0, 2.0 * np.pi, size=n)
        noise = rng.uniform(-c.position_noise, c.position_noise, size=(n, 2))
        return c.circle_radius * np.stack([np.cos(ang), np.sin(ang)], axis=-1) + noise

    def _human_candidates(self, rng, n):
        s = self._circle_point(rng, n)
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

    def _robot_candidates(self, rng, n):
        r = self.cfg.robots.radius
        return self._band_point(rng, n, False, r), self._band_point(rng, n, True, r)

    def _human_candidates(self, rng, n):
        r = self.cfg.humans.radius_range[1] if self.cfg.humans.randomize_attributes else self.cfg.humans.radius
        return self._band_point(rng, n, True, r), self._band_point(rng, n, False, r)

    def new_human_goals(self, rng, pos, goal):
        r = self.cfg.humans.radius_range[1] if self.cfg.humans.randomize_attributes else self.cfg.humans.radius
        out = np.empty_like(goal)
        top = goal[:, 1] > 0  # arrived at the top band: walk back down, and vice versa
        nt = int(top.sum())
        out[top] = self._band_point(rng, nt, False, r)
        out[~top] = self._band_point(rng, len(goal) - nt, True, r)
        return out

    def changed_human_goals(self, rng, pos, goal):
        # a new point in the band the human is walking to (no U-turn in the middle of the corridor)
        return self.new_human_goals(rng, pos, -goal)


SCENARIO_CLASSES = {"circle_crossing": CircleCrossing, "corridor": Corridor}


def make_scenario(cfg: EnvConfig) -> Scenario:
    try:
        return SCENARIO_CLASSES[cfg.scenario](cfg)
    except KeyError:
        raise ValueError(f"unknown scenario {cfg.scenario!r}; known: {sorted(SCENARIO_CLASSES)}") from None
