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

Capacity. Every scenario has a *fallback layout*, built from its geometry with the largest radii
the config allows: robots and humans on a lattice that keeps the spacing rule by construction
(circle crossing: humans on evenly spaced, antipodal slot pairs of the spawn circle, robots on a
grid in the robots' square; corridor: a lattice in each band). :meth:`Scenario.max_humans` and
:meth:`Scenario.max_robots` count what that layout holds, and config validation rejects crowds
beyond it (:func:`check_capacity`). When the random tries fail, a spawn uses the fallback layout
under a random symmetry, assignment and jitter, so spawning never fails for a validated config.
Every loop that draws random candidates is bounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from multiprox.contract import ConfigError
from multiprox.jit import kernel, run

if TYPE_CHECKING:  # annotations only: the config validates capacities through this module
    from multiprox.config import EnvConfig

_BATCH = 16
_MAX_BATCHES = 200
_MAX_ROUNDS = 64  # rounds of 4 n draws for n robot start-goal pairs (circle crossing)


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
        self.fallbacks = 0  # spawns that used the fallback layout (diagnostics)
        self.fallback_agents = 0  # agents those spawns placed on it
        self._memo: dict = {}

    def _cached(self, key, fn):
        if key not in self._memo:
            self._memo[key] = fn()
        return self._memo[key]

    # --- capacity ----------------------------------------------------------------------------
    def _radii(self) -> tuple[float, float, float]:
        """(robot radius, largest human radius, spawn gap)."""
        e = self.cfg
        rh = e.humans.radius_range[1] if e.humans.randomize_attributes else e.humans.radius
        return e.robots.radius, rh, e.spawn_gap

    def max_robots(self) -> int:
        """The most robots the fallback layout holds (with no human)."""
        raise NotImplementedError

    def max_humans(self) -> int:
        """The most humans the fallback layout holds beside ``num_robots`` robots (-1: the robots
        alone do not fit)."""
        raise NotImplementedError

    def capacity_note(self) -> str:
        """How the capacity follows from the geometry (for error messages)."""
        return ""

    def _fill(
        self, rng: np.random.Generator, radii: np.ndarray, K: int, H: int, ps: np.ndarray, pg: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Keep the p = len(ps) agents placed at random (starts ``ps``, goals ``pg``) and put the
        others on free places of the fallback layout; the (K + H, 2) starts and goals, or None if
        the free places do not suffice. With p = 0 it must succeed within the capacity."""
        raise NotImplementedError

    def _blocked(
        self, cells: np.ndarray, ps: np.ndarray, pg: np.ndarray, radii: np.ndarray, r_new: float
    ) -> np.ndarray:
        """(n,) cells closer to a placed start or goal than the spacing rule allows for an agent of
        radius up to ``r_new``."""
        p = len(ps)
        if p == 0:
            return np.zeros(len(cells), dtype=bool)
        pts = np.concatenate([ps, pg])
        need = np.concatenate([radii[:p], radii[:p]]) + r_new + self.cfg.spawn_gap
        return (np.linalg.norm(cells[:, None] - pts[None], axis=-1) < need[None] + 1e-9).any(axis=1)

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
        why = ""
        try:
            placed = self._random_place(rng, radii, K, H, out_s, out_g)
        except _Exhausted as e:
            placed, why = -1, f" ({e})"
        if placed < K + H:
            self.fallbacks += 1
            if K > self.max_robots() or H > self.max_humans():
                who = (
                    f"robot {placed}"
                    if 0 <= placed < K
                    else f"the robots{why}"
                    if placed < 0
                    else f"human {placed - K}"
                )
                limit = (
                    f"at most {self.max_robots()} robots"
                    if K > self.max_robots()
                    else f"at most {self.max_humans()} humans beside {K} robot(s)"
                )
                raise RuntimeError(
                    f"{self.name}: could not place {who}, and num_humans={H}, num_robots={K} exceed the "
                    f"capacity of the scenario ({limit}: {self.capacity_note()}); config validation "
                    "rejects such a config"
                )

            # keep as many random placements as leave room (bisection: fewer kept agents only
            # free places); keeping none always fits within the capacity
            def fill(p):
                return self._fill(rng, radii, K, H, out_s[:p].copy(), out_g[:p].copy())

            lo, hi = 0, max(placed, 0)
            best = fill(hi)
            if best is None:
                while hi - lo > 1:
                    mid = (lo + hi) // 2
                    got = fill(mid)
                    if got is None:
                        hi = mid
                    else:
                        lo, best = mid, got
                if best is None:
                    best = fill(0)
            else:
                lo = hi
            if best is None:  # unreachable within the capacity
                raise RuntimeError(
                    f"{self.name}: the fallback layout did not fit num_humans={H}, "
                    f"num_robots={K} ({self.capacity_note()})"
                )
            out_s, out_g = best
            self.fallback_agents += K + H - lo
        return Spawn(out_s[:K], out_g[:K], out_s[K:], out_g[K:], human_radius, human_vpref)

    def _random_place(self, rng, radii, K, H, out_s, out_g) -> int:
        """Rejection sampling in batches; returns the number of agents placed (K + H: all)."""
        cfg = self.cfg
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
            placed = run(_greedy_place, cs, cg, radii, K, cfg.spawn_gap, out_s, out_g, placed)
            if placed == K + H:
                break
        return placed


class _Exhausted(Exception):
    """A bounded candidate sampler ran out of draws."""


def check_capacity(cfg: EnvConfig, p: str = "env") -> None:
    """Raise :class:`multiprox.config.ConfigError` if ``cfg`` holds more robots or humans than
    its scenario's fallback layout (the limit and its geometry are in the message)."""
    sc = make_scenario(cfg)
    kmax = sc.max_robots()
    if cfg.num_robots > kmax:
        raise ConfigError(
            f"{p}.num_robots = {cfg.num_robots} is more than the {sc.name} scenario can "
            f"spawn reliably: at most {kmax} robots ({sc.capacity_note()})"
        )
    hmax = sc.max_humans()
    if cfg.num_humans > hmax:
        raise ConfigError(
            f"{p}.num_humans = {cfg.num_humans} is more than the {sc.name} scenario can "
            f"spawn reliably: at most {hmax} humans beside {cfg.num_robots} robot(s) "
            f"({sc.capacity_note()})"
        )


def max_humans(cfg: EnvConfig) -> int:
    """The most humans ``cfg``'s scenario spawns reliably beside ``cfg.num_robots`` robots."""
    return make_scenario(cfg).max_humans()


def max_robots(cfg: EnvConfig) -> int:
    return make_scenario(cfg).max_robots()


def _lattice(lo: float, hi: float, d: float) -> tuple[np.ndarray, float]:
    """Points in [lo, hi] at spacing >= d, and the jitter j each may take (+-j per point keeps
    both the spacing and the interval): n = floor((hi - lo) / d) + 1 points; none if hi < lo."""
    if hi < lo:
        return np.empty(0), 0.0
    n = int(math.floor((hi - lo) / d)) + 1
    step = (hi - lo + d) / n  # >= d since n <= (hi - lo) / d + 1
    j = 0.5 * (step - d)
    return lo + j + step * np.arange(n), j


@kernel()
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
        for _ in range(_MAX_ROUNDS):  # validation keeps min_start_goal <= the square's side,
            # where a uniform pair is far enough apart with probability >= 2.5%
            s = rng.uniform(-c.robot_square, c.robot_square, size=(4 * n, 2))
            g = rng.uniform(-c.robot_square, c.robot_square, size=(4 * n, 2))
            far = ((s - g) ** 2).sum(-1) >= c.min_start_goal**2
            take = min(int(far.sum()), n - have)
            outs[have : have + take], outg[have : have + take] = s[far][:take], g[far][:take]
            have += take
            if have == n:
                return outs, outg
        raise _Exhausted(
            f"no robot start-goal pair min_start_goal = {c.min_start_goal} apart in "
            f"{_MAX_ROUNDS * 4 * n} draws"
        )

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

    # --- the fallback layout -----------------------------------------------------------------
    # Robots: goal (x, y), start (x, -y) on a grid of spacing 2 r_robot + gap with
    # y >= min_start_goal / 2 inside the square, nearest to the centre first. Humans: M evenly
    # spaced slots on the spawn circle (chord >= 2 r_human + gap), a human on each antipodal pair
    # that keeps r_robot + r_human + gap from every robot start and goal.
    def _robot_cells(self) -> np.ndarray:
        return self._cached("cells", self._compute_robot_cells)

    def _compute_robot_cells(self) -> np.ndarray:
        c = self.cfg.circle_crossing
        rr, _, gap = self._radii()
        a = c.robot_square
        xs, _ = _lattice(-a, a, 2 * rr + gap)
        ys = c.min_start_goal / 2.0 + (2 * rr + gap) * np.arange(
            max(int(math.floor((a - c.min_start_goal / 2.0) / (2 * rr + gap))) + 1, 0)
        )
        if not len(xs) or not len(ys):
            return np.empty((0, 2))
        cells = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
        order = np.lexsort((cells[:, 0], cells[:, 1], np.round(np.hypot(cells[:, 0], cells[:, 1]), 9)))
        return cells[order]

    def _slots(self) -> int:
        c = self.cfg.circle_crossing
        _, rh, gap = self._radii()
        d, R = 2 * rh + gap, c.circle_radius
        m = int(math.floor(math.pi / math.asin(min(1.0, d / (2.0 * R)))))
        while m > 2 and 2.0 * R * math.sin(math.pi / m) < d:  # rounding; at most a step or two
            m -= 1
        return m - (m % 2)

    def _free_pairs(self, K: int) -> tuple[np.ndarray, float]:
        """Angles of the slot pairs free of the first K robot cells (best ring offset)."""
        return self._cached(("pairs", K), lambda: self._compute_free_pairs(K))

    def _compute_free_pairs(self, K: int) -> tuple[np.ndarray, float]:
        c = self.cfg.circle_crossing
        rr, rh, gap = self._radii()
        cells = self._robot_cells()[:K]
        pts = np.concatenate([cells, cells * [1.0, -1.0]]) if K else np.empty((0, 2))
        M = self._slots()
        best, best_off = np.empty(0), 0.0
        for q in range(16):
            off = q / 16.0 * 2.0 * np.pi / M
            ang = off + 2.0 * np.pi * np.arange(M) / M
            xy = c.circle_radius * np.stack([np.cos(ang), np.sin(ang)], -1)
            if len(pts):
                blocked = (np.linalg.norm(xy[:, None] - pts[None], axis=-1) < rr + rh + gap + 1e-9).any(1)
            else:
                blocked = np.zeros(M, dtype=bool)
            half = M // 2
            free = ~blocked[:half] & ~blocked[half:]
            if free.sum() > len(best):
                best, best_off = ang[:half][free], off
        return best, best_off

    def max_robots(self) -> int:
        return len(self._robot_cells())

    def max_humans(self) -> int:
        K = self.cfg.num_robots
        if K > self.max_robots():
            return -1
        return len(self._free_pairs(K)[0])

    def capacity_note(self) -> str:
        c = self.cfg.circle_crossing
        rr, rh, gap = self._radii()
        return (
            f"circle_radius {c.circle_radius:g} holds {self._slots()} spawn slots at spacing "
            f"2 * {rh:g} (largest human radius) + {gap:g} (spawn_gap), two per human (start and "
            f"antipodal goal), less those within reach of the robots; robot_square {c.robot_square:g} "
            f"holds {self.max_robots()} robot start-goal pairs {c.min_start_goal:g} apart at "
            f"spacing 2 * {rr:g} + {gap:g}"
        )

    def _fill(self, rng, radii, K, H, ps, pg):
        p = len(ps)
        R = self.cfg.circle_crossing.circle_radius
        _, rh, _ = self._radii()
        if p == 0:  # the whole layout, under a random symmetry of the square and the circle
            cells = self._robot_cells()[:K][rng.permutation(K)]
            ang, _ = self._free_pairs(K)
            a = ang[rng.permutation(len(ang))[:H]] + np.pi * rng.integers(0, 2, size=H)  # start|goal swap
            hs = R * np.stack([np.cos(a), np.sin(a)], -1)
            starts = np.concatenate([cells * [1.0, -1.0], hs])
            goals = np.concatenate([cells, -hs])
            k, mirror = int(rng.integers(4)), bool(rng.integers(2))
            rot = np.array([[0.0, -1.0], [1.0, 0.0]])
            T = np.linalg.matrix_power(rot, k) @ (np.diag([-1.0, 1.0]) if mirror else np.eye(2))
            return starts @ T.T, goals @ T.T
        if p < K:
            return None
        # the robots and the first humans as drawn; the others on free antipodal slot pairs of the
        # spawn circle (randomly rotated)
        M = self._slots()
        ang = rng.uniform(0.0, 2.0 * np.pi / M) + 2.0 * np.pi * np.arange(M) / M
        xy = R * np.stack([np.cos(ang), np.sin(ang)], -1)
        blocked = self._blocked(xy, ps, pg, radii, rh)
        free = np.flatnonzero(~blocked[: M // 2] & ~blocked[M // 2 :])
        n = K + H - p
        if len(free) < n:
            return None
        a = ang[free[rng.permutation(len(free))[:n]]] + np.pi * rng.integers(0, 2, size=n)
        hs = R * np.stack([np.cos(a), np.sin(a)], -1)
        return np.concatenate([ps, hs]), np.concatenate([pg, -hs])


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
        r = self._radii()[1]
        return self._band_point(rng, n, True, r), self._band_point(rng, n, False, r)

    def new_human_goals(self, rng, pos, goal):
        r = self._radii()[1]
        out = np.empty_like(goal)
        top = goal[:, 1] > 0  # arrived at the top band: walk back down, and vice versa
        nt = int(top.sum())
        out[top] = self._band_point(rng, nt, False, r)
        out[~top] = self._band_point(rng, len(goal) - nt, True, r)
        return out

    # --- the fallback layout: a lattice in each band -----------------------------------------
    # Spacing d = 2 max(r_robot, r_human) + gap, kept inside the bands' margins, and rows at
    # |y| >= d / 2 so that the two bands keep d from each other. The top band takes the robots'
    # goals and the humans' starts, the bottom band the robots' starts and the humans' goals.
    def _lattice(self):
        return self._cached("lattice", self._compute_lattice)

    def _compute_lattice(self):
        c = self.cfg.corridor
        rr, rh, gap = self._radii()
        d = 2 * max(rr, rh) + gap
        m = max(rr, rh) + 0.1
        xs, jx = _lattice(-c.width / 2.0 + m, c.width / 2.0 - m, d)
        ys, jy = _lattice(max(c.length / 2.0 - c.band, d / 2.0), c.length / 2.0 - m, d)
        return xs, ys, jx, jy, d

    def max_robots(self) -> int:
        xs, ys, *_ = self._lattice()
        return len(xs) * len(ys)

    def max_humans(self) -> int:
        return self.max_robots() - self.cfg.num_robots

    def capacity_note(self) -> str:
        c = self.cfg.corridor
        xs, ys, _, _, d = self._lattice()
        return (
            f"each band of width {c.width:g} and depth {c.band:g} holds a {len(xs)} x {len(ys)} "
            f"lattice at spacing {d:g} = 2 * largest radius + spawn_gap, inside a margin of "
            f"radius + 0.1 from the walls; a band takes every robot and every human once"
        )

    def _fill(self, rng, radii, K, H, ps, pg):
        xs, ys, jx, jy, _ = self._lattice()
        rr, rh, _ = self._radii()
        cells = np.stack(np.meshgrid(xs, ys, indexing="ij"), axis=-1).reshape(-1, 2)
        n = K + H - len(ps)

        def band(top):  # n free lattice cells in random order, jittered within their slack
            c = cells + rng.uniform(-1.0, 1.0, size=cells.shape) * [jx, jy]
            c = c if top else c * [1.0, -1.0]
            free = np.flatnonzero(~self._blocked(c, ps, pg, radii, max(rr, rh)))
            return c[free[rng.permutation(len(free))[:n]]] if len(free) >= n else None

        top, bottom = band(True), band(False)
        if top is None or bottom is None:
            return None
        r = max(K - len(ps), 0)  # robots still to place: start at the bottom, goal at the top
        starts = np.concatenate([ps, bottom[:r], top[r:]])
        goals = np.concatenate([pg, top[:r], bottom[r:]])
        return starts, goals

    def changed_human_goals(self, rng, pos, goal):
        # a new point in the band the human is walking to (no U-turn in the middle of the corridor)
        return self.new_human_goals(rng, pos, -goal)


SCENARIO_CLASSES = {"circle_crossing": CircleCrossing, "corridor": Corridor}


def make_scenario(cfg: EnvConfig) -> Scenario:
    try:
        return SCENARIO_CLASSES[cfg.scenario](cfg)
    except KeyError:
        raise ValueError(f"unknown scenario {cfg.scenario!r}; known: {sorted(SCENARIO_CLASSES)}") from None
