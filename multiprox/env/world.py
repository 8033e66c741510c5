"""The batched world: B independent crowd worlds stepped at once.

All state lives in :class:`WorldState` (numpy arrays with a leading world axis B). One step is a
sequence of array functions, with no Python loop over worlds, humans or robots on the hot path::

    actions -> robot kinematics -> humans (ORCA / social force) -> collisions / goals
            -> human goal resampling (arrivals, then random goal changes) -> sensing (FOV)
            -> reward terms -> observations

Order of evaluation (docs/environment.md): every new velocity (robots from their actions, humans from
one joint step of their model, ``env.human_model``) is computed from the state *before* the
step; then all positions advance by ``v * dt``; collisions, goals and rewards are evaluated on
the state *after* the action.

Collisions are checked continuously over the step: a robot collides with a human (or with another
active robot) when the minimum centre distance along their straight-line motion during the step
falls below the sum of radii, so fast crossings cannot tunnel through each other. Wall contact is
checked at the end of the step (walls are thicker than a step). Collision wins over success.

Frames (``multiprox.env.sensing``): sensing, the FOV and the reward inputs use each robot's
heading ``robot_theta``; observations and actions use ``robot_frame`` (``env.observation.frame``),
the one angle that both :meth:`World.observations` and :meth:`World.step` read.

Robots that collide or reach their goal are terminated and leave the world: they are frozen in
place, invisible to sensing, to collisions and to the humans, and their rewards are 0 from then on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from multiprox.config import Config
from multiprox.contract import OUTCOME_NAMES, Hit, Outcome  # noqa: F401  (re-exported)
from multiprox.env.orca import OrcaParams, compute_velocities, prepare_obstacles
from multiprox.env.scenarios import make_scenario
from multiprox.env.social_force import SocialForceParams, prepare_walls, social_force_velocities
from multiprox.env.sensing import in_fov, other_robot_index, rotate_from_frame, rotate_to_frame
from multiprox.reward.base import base_reward
from multiprox.reward.terms import SocialInputs, make_social_term


OUTCOME_NONE, OUTCOME_SUCCESS, OUTCOME_COLLISION, OUTCOME_TIMEOUT = (int(o) for o in Outcome)


@dataclass
class WorldState:
    """The complete simulator state of B worlds (K robots, H humans each)."""

    robot_pos: np.ndarray  # (B, K, 2)
    robot_vel: np.ndarray  # (B, K, 2) world frame
    robot_goal: np.ndarray  # (B, K, 2)
    robot_theta: np.ndarray  # (B, K) heading: the sensor's direction (FOV aperture, reward inputs)
    robot_frame: np.ndarray  # (B, K) angle of the observation / action frame (env.observation.frame)
    robot_radius: np.ndarray  # (B, K)
    robot_vpref: np.ndarray  # (B, K)
    robot_active: np.ndarray  # (B, K) bool
    human_pos: np.ndarray  # (B, H, 2)
    human_vel: np.ndarray  # (B, H, 2)
    human_goal: np.ndarray  # (B, H, 2)
    human_radius: np.ndarray  # (B, H)
    human_vpref: np.ndarray  # (B, H)
    t: np.ndarray  # (B,) steps taken in the current episode
    d_goal: np.ndarray  # (B, K) goal distance after the last step
    # (B, K, *social.carry_shape) the social term's carry (C_{t-1} for R_p; [C_{t-1}, x, y,
    # heading] of the previous step for its 'pose' reading)
    social_carry: np.ndarray
    # (B, H) bool: the human follows social force (else ORCA), fixed for an episode; None (a
    # state saved before human models existed) means ORCA for all
    human_sf: np.ndarray | None = field(default=None)

    def __post_init__(self) -> None:
        if self.human_sf is None:
            self.human_sf = np.zeros(self.human_radius.shape, dtype=bool)

    def copy(self) -> "WorldState":
        return WorldState(**{f.name: getattr(self, f.name).copy() for f in fields(self)})


@dataclass
class Sensed:
    """What every robot perceives after a step (all arrays over B, K)."""

    human_rel: np.ndarray  # (B, K, H, 2) human centres in the sensor (heading) frame
    human_surface: np.ndarray  # (B, K, H) surface distances
    human_detected: np.ndarray  # (B, K, H) bool
    robot_rel: np.ndarray  # (B, K, R, 2) other robots in the ego frame
    robot_rel_vel: np.ndarray  # (B, K, R, 2) other robots' velocities in the ego frame
    robot_seen: np.ndarray  # (B, K, R) bool


@dataclass
class StepResult:
    reward: np.ndarray  # (B, K), 0 for robots that were not acting
    terminated: np.ndarray  # (B, K) collided or reached its goal this step
    truncated: np.ndarray  # (B, K) acting in the time-limit step (also when terminated in it)
    outcome: np.ndarray  # (B, K) int codes OUTCOME_*
    acting: np.ndarray  # (B, K) robots that were active at the start of the step
    reward_terms: dict  # name -> (B, K)
    hit: np.ndarray | None = None  # (B, K) int codes Hit: what a robot that collided hit


class World:
    """B crowd worlds with identical configuration, stepped together."""

    def __init__(self, cfg: Config, num_worlds: int = 1):
        self.cfg = cfg
        self.B = check_num_worlds(num_worlds)
        e = cfg.env
        self.K, self.H = e.num_robots, e.num_humans
        self.dt = e.dt
        self.scenario = make_scenario(e)
        self.walls = self.scenario.walls()
        self.obstacles = prepare_obstacles(self.walls) if self.walls else None
        self._wall_edges = _wall_edges(self.walls)
        n_orca = self.H + (self.K if e.robots.visible_to_humans else 0)
        mn = e.orca.max_neighbors if e.orca.max_neighbors >= 0 else max(n_orca - 1, 0)
        self.orca_params = OrcaParams(
            neighbor_dist=e.orca.neighbor_dist,
            max_neighbors=mn,
            time_horizon=e.orca.time_horizon,
            time_horizon_obst=e.orca.time_horizon_obst,
        )
        self._orca_pad = e.orca.radius_pad + e.orca.safety_space
        self.human_model = e.human_model
        sf = e.social_force
        self.sf_params = SocialForceParams(A=sf.A, B=sf.B, KI=sf.KI, wall_A=sf.wall_A, wall_B=sf.wall_B)
        self._sf_walls = prepare_walls(self.walls)
        self.fov_range = e.sensing.fov_range
        self.fov_angle = math.radians(e.sensing.fov_angle)
        self.robot_range = e.sensing.robot_range if e.sensing.robot_range is not None else self.fov_range
        self._others = other_robot_index(self.K)
        self.social = make_social_term(cfg.reward.social, social_params(cfg), **social_options(cfg))
        self.frame = e.observation.frame
        gc = e.humans.random_goal_change  # period in whole steps, 0 = off
        self._goal_change_steps = max(1, round(gc.period / self.dt)) if gc.enabled else 0
        self.rngs: list[np.random.Generator] = []
        self.state: WorldState | None = None
        self.sensed: Sensed | None = None

    # ------------------------------------------------------------------------------------------
    # reset
    # ------------------------------------------------------------------------------------------
    def seed(self, seed: int | None) -> None:
        """Give every world its own generator, derived from ``seed`` (fresh entropy when None)."""
        ss = np.random.SeedSequence(seed)
        self.rngs = [np.random.Generator(np.random.PCG64(s)) for s in ss.spawn(self.B)]

    def reset(self, seed: int | None = None) -> None:
        if seed is not None or not self.rngs:
            self.seed(seed)
        B, K, H = self.B, self.K, self.H
        spawns = self._spawn_rows(np.arange(B))  # first, so that a failure changes nothing
        z2 = lambda n: np.zeros((B, n, 2))  # noqa: E731
        state = WorldState(
            robot_pos=z2(K),
            robot_vel=z2(K),
            robot_goal=z2(K),
            robot_theta=np.zeros((B, K)),
            robot_frame=np.zeros((B, K)),
            robot_radius=np.full((B, K), self.cfg.env.robots.radius),
            robot_vpref=np.full((B, K), self.cfg.env.robots.v_pref),
            robot_active=np.ones((B, K), dtype=bool),
            human_pos=z2(H),
            human_vel=z2(H),
            human_goal=z2(H),
            human_radius=np.zeros((B, H)),
            human_vpref=np.zeros((B, H)),
            t=np.zeros(B, dtype=np.int64),
            d_goal=np.zeros((B, K)),
            social_carry=np.zeros((B, K, *self.social.carry_shape)),
            human_sf=np.zeros((B, H), dtype=bool),
        )
        self._commit_rows(state, np.arange(B), spawns)
        self.state = state

    def reset_worlds(self, rows: np.ndarray) -> None:
        """Start a new episode in the worlds ``rows`` (each from its own generator).

        All-or-nothing: every row is spawned before any is written, so an exception leaves the
        state and every generator as they were."""
        rows = np.asarray(rows, dtype=np.int64)
        if rows.size == 0:
            return
        self._commit_rows(self.state, rows, self._spawn_rows(rows))

    def _spawn_rows(self, rows: np.ndarray) -> list:
        saved = [self.rngs[b].bit_generator.state for b in rows]
        try:
            return [(self.scenario.spawn(self.rngs[b]), self._draw_human_models(self.rngs[b])) for b in rows]
        except BaseException:
            for b, st in zip(rows, saved):
                self.rngs[b].bit_generator.state = st
            raise

    def _draw_human_models(self, rng: np.random.Generator) -> np.ndarray:
        """(H,) bool, the humans that follow social force this episode. Only ``mixed`` draws from
        the generator (so ORCA and social-force worlds keep the same episode sequence)."""
        if self.human_model == "mixed":
            return rng.random(self.H) < self.cfg.env.humans.social_force_fraction
        return np.full(self.H, self.human_model == "social_force")

    def _commit_rows(self, s: WorldState, rows: np.ndarray, spawns: list) -> None:
        for b, (sp, sf) in zip(rows, spawns):
            s.robot_pos[b], s.robot_goal[b] = sp.robot_pos, sp.robot_goal
            s.human_pos[b], s.human_goal[b] = sp.human_pos, sp.human_goal
            s.human_radius[b], s.human_vpref[b] = sp.human_radius, sp.human_vpref
            s.human_sf[b] = sf
        s.robot_vel[rows] = 0.0
        s.human_vel[rows] = 0.0
        s.robot_active[rows] = True
        s.t[rows] = 0
        to_goal = s.robot_goal[rows] - s.robot_pos[rows]
        s.robot_theta[rows] = np.arctan2(to_goal[..., 1], to_goal[..., 0])
        s.robot_frame[rows] = self._reset_frame(s.robot_theta[rows])
        s.d_goal[rows] = np.linalg.norm(to_goal, axis=-1)
        sensed = self._sense(s)
        if self.sensed is not None and rows.size < self.B:
            # a partial reset: the other worlds keep what their robots sensed in this step (robots
            # that finished in it stay visible to the others until the next step), so a world's
            # observation never depends on whether another world reset
            merged = {}
            for f in fields(Sensed):
                a = getattr(self.sensed, f.name).copy()
                a[rows] = getattr(sensed, f.name)[rows]
                merged[f.name] = a
            sensed = Sensed(**merged)
        if self.social.needs_inputs:
            inputs = self._social_inputs(s, sensed, rows)
            init = self.social.init(inputs)
            s.social_carry[rows] = init.reshape(len(rows), self.K, *self.social.carry_shape)
        else:
            s.social_carry[rows] = 0.0
        self.sensed = sensed

    def state_dict(self) -> dict:
        """Everything the next step depends on besides the config: the state of every world,
        what the robots sensed last and every world's generator state (arrays and plain
        values; :meth:`restore` takes it back)."""
        return {
            "state": dict(vars(self.state)),
            "sensed": dict(vars(self.sensed)),
            "rngs": [g.bit_generator.state for g in self.rngs],
        }

    def restore(self, state_dict: dict) -> None:
        """Continue from a :meth:`state_dict` of a world of the same config and world count
        (a ``ValueError`` names a generator count that does not match; missing or unknown
        fields are a ``TypeError``)."""
        rngs = state_dict["rngs"]
        if len(rngs) != len(self.rngs):
            raise ValueError(f"{len(rngs)} world generators saved, {len(self.rngs)} worlds now")
        self.state = WorldState(**state_dict["state"])
        self.sensed = Sensed(**state_dict["sensed"])
        for g, st in zip(self.rngs, rngs):
            g.bit_generator.state = st

    def refresh(self) -> None:
        """Recompute derived quantities (sensing, goal distances, the social carry) after the
        state arrays were edited by hand, as if the current state were an episode start."""
        s = self.state
        to_goal = s.robot_goal - s.robot_pos
        s.d_goal = np.linalg.norm(to_goal, axis=-1)
        if self.frame == "goal":
            s.robot_frame = np.arctan2(to_goal[..., 1], to_goal[..., 0])
        else:
            s.robot_frame = self._reset_frame(s.robot_theta)
        self.sensed = self._sense(s)
        if self.social.needs_inputs:
            init = self.social.init(self._social_inputs(s, self.sensed))
            s.social_carry = init.reshape(self.B, self.K, *self.social.carry_shape)
        else:
            s.social_carry = np.zeros((self.B, self.K, *self.social.carry_shape))

    # ------------------------------------------------------------------------------------------
    # step
    # ------------------------------------------------------------------------------------------
    def step(self, actions: np.ndarray) -> StepResult:
        """Advance every world by one step. ``actions``: (B, K, 2) velocities in each robot's
        observation frame (``robot_frame`` before the step), finite.

        Actions of inactive robots are ignored. Validation of user input belongs to the shells;
        this method only asserts the shape."""
        s = self.state
        B, K, H, dt = self.B, self.K, self.H, self.dt
        assert actions.shape == (B, K, 2)
        acting = s.robot_active.copy()

        # robot kinematics: clip the norm to v_pref, rotate from the observation frame to the
        # world. The norm is taken
        # of the action scaled by a power of two (exact), so huge finite actions cannot overflow.
        a = np.asarray(actions, dtype=np.float64)
        e = np.frexp(np.abs(a).max(axis=-1))[1]
        u = np.ldexp(a, -e[..., None])
        speed_u = np.linalg.norm(u, axis=-1)
        clip = np.ldexp(speed_u, e) > s.robot_vpref
        a = np.where(clip[..., None], u * (s.robot_vpref / np.maximum(speed_u, 1e-12))[..., None], a)
        v_robot = rotate_from_frame(a, s.robot_frame)
        v_robot[~acting] = 0.0

        # humans: one joint ORCA / social-force step from the previous state
        v_human = self._human_velocities(s) if H > 0 else s.human_vel

        old_robot, old_human = s.robot_pos, s.human_pos
        new_robot = old_robot + v_robot * dt
        new_human = old_human + v_human * dt

        # collisions along the step, goals after it
        collided, hit = self._collisions(old_robot, new_robot, old_human, new_human, s, acting)
        d_goal = np.linalg.norm(s.robot_goal - new_robot, axis=-1)
        reached = acting & ~collided & (d_goal < s.robot_radius)

        # commit the state
        s.robot_pos = np.where(acting[..., None], new_robot, old_robot)
        s.robot_vel = v_robot
        moving = np.linalg.norm(v_robot, axis=-1) > self.cfg.env.robots.heading_speed_threshold
        s.robot_theta = np.where(moving & acting, np.arctan2(v_robot[..., 1], v_robot[..., 0]), s.robot_theta)
        if self.frame == "heading":
            s.robot_frame = s.robot_theta.copy()
        s.human_pos, s.human_vel = new_human, v_human
        s.t = s.t + 1
        d_prev = s.d_goal
        s.d_goal = np.where(acting, d_goal, d_prev)
        self._resample_human_goals(s)
        self._random_goal_changes(s)

        terminated = collided | reached
        # the time-limit step ends every robot that acted in it (Gymnasium's TimeLimit convention):
        # a robot that also collided or arrived in it is terminated *and* truncated
        truncated = acting & (s.t >= self.cfg.env.time_limit)[:, None]
        s.robot_active = acting & ~terminated & ~truncated

        # sensing and rewards on the new state (robots that finished this step still sense, so
        # their final observation and reward are those of the pose they ended in)
        visible = acting
        self.sensed = self._sense(s, visible)
        r_social, carry = self._social_step(s, acting)
        carry_before = s.social_carry
        s.social_carry = np.where(_per_row(acting, carry), carry, carry_before)
        rc = self.cfg.reward
        r_base = base_reward(
            collided.reshape(-1),
            reached.reshape(-1),
            d_prev.reshape(-1),
            d_goal.reshape(-1),
            r_collision=rc.collision,
            r_success=rc.success,
            potential_weight=rc.potential_weight,
        ).reshape(B, K)
        r_social = np.where(acting & ~terminated, r_social, 0.0)
        if self.social.pays_terminal:  # exact shaping: Phi(terminal) = 0 on a terminating step
            end = self.social.terminal_reward(carry_before.reshape(B * K, *self.social.carry_shape))
            r_social = np.where(acting & terminated, end.reshape(B, K), r_social)
        reward = np.where(acting, r_base + r_social, 0.0)
        potential = np.where(acting & ~terminated, rc.potential_weight * (d_prev - d_goal), 0.0)
        outcome = np.zeros((B, K), dtype=np.int64)
        outcome[truncated] = Outcome.TIMEOUT
        outcome[reached] = Outcome.SUCCESS
        outcome[collided] = Outcome.COLLISION
        terms = {
            "collision": np.where(collided, rc.collision, 0.0),
            "success": np.where(reached, rc.success, 0.0),
            "potential": potential,
            "social": r_social,
        }
        if self.cfg.reward.social.startswith("proxemic"):
            terms["proxemic_cost"] = np.where(acting, self.social.current_cost(carry), 0.0)
        return StepResult(
            reward=reward,
            terminated=terminated,
            truncated=truncated,
            outcome=outcome,
            acting=acting,
            reward_terms=terms,
            hit=hit,
        )

    @property
    def reward_term_names(self) -> tuple[str, ...]:
        """The keys of ``StepResult.reward_terms`` (all but ``proxemic_cost`` sum to the reward)."""
        names = ("collision", "success", "potential", "social")
        return names + (("proxemic_cost",) if self.cfg.reward.social.startswith("proxemic") else ())

    def episode_done(self) -> np.ndarray:
        """(B,) worlds whose episode is over (no robot left, or the time limit)."""
        return ~self.state.robot_active.any(axis=1) | (self.state.t >= self.cfg.env.time_limit)

    # ------------------------------------------------------------------------------------------
    # pieces
    # ------------------------------------------------------------------------------------------
    def _reset_frame(self, theta: np.ndarray) -> np.ndarray:
        """The observation-frame angle at an episode start, from the heading there (which points
        at the goal): the heading itself for "heading" and "goal", 0 for "world"."""
        return np.zeros_like(theta) if self.frame == "world" else theta.copy()

    def _human_velocities(self, s: WorldState) -> np.ndarray:
        """New human velocities (B, H, 2) from the state before the step, each human by its model
        (``s.human_sf``); every human and every visible active robot is a neighbour of each."""
        if self.human_model == "orca":
            return self._orca(s)
        if self.human_model == "social_force":
            return self._social_force(s)
        sf = s.human_sf
        if not sf.any():
            return self._orca(s)
        if sf.all():
            return self._social_force(s)
        return np.where(sf[..., None], self._social_force(s, sf), self._orca(s, ~sf))

    def _social_force(self, s: WorldState, compute: np.ndarray | None = None) -> np.ndarray:
        if self.cfg.env.robots.visible_to_humans:
            j = np.concatenate
            cm, neighbor = self._joint_masks(s, compute)
            out = social_force_velocities(
                j([s.human_pos, s.robot_pos], axis=1),
                j([s.human_vel, s.robot_vel], axis=1),
                j([s.human_goal, s.robot_goal], axis=1),
                j([s.human_radius, s.robot_radius], axis=1),
                j([s.human_vpref, s.robot_vpref], axis=1),
                params=self.sf_params,
                dt=self.dt,
                walls=self._sf_walls,
                compute_mask=cm,
                neighbor_mask=neighbor,
            )
            return out[:, : self.H]
        return social_force_velocities(
            s.human_pos,
            s.human_vel,
            s.human_goal,
            s.human_radius,
            s.human_vpref,
            params=self.sf_params,
            dt=self.dt,
            walls=self._sf_walls,
            compute_mask=compute,
        )

    def _joint_masks(self, s: WorldState, compute_humans: np.ndarray | None):
        """For an agent set of humans then robots (robots visible to humans): which agents get a
        new velocity (the humans, or ``compute_humans`` of them) and which are neighbours (every
        human, the active robots)."""
        compute = np.zeros((self.B, self.H + self.K), dtype=bool)
        compute[:, : self.H] = True if compute_humans is None else compute_humans
        neighbor = np.concatenate([np.ones((self.B, self.H), dtype=bool), s.robot_active], axis=1)
        return compute, neighbor

    def _orca(self, s: WorldState, compute_humans: np.ndarray | None = None) -> np.ndarray:
        e = self.cfg.env
        to_goal = s.human_goal - s.human_pos
        dist = np.linalg.norm(to_goal, axis=-1, keepdims=True)
        pref = np.where(dist > 1.0, to_goal / np.maximum(dist, 1e-12) * s.human_vpref[..., None], to_goal)
        radius = s.human_radius + self._orca_pad
        if e.robots.visible_to_humans:
            j = np.concatenate
            compute, neighbor = self._joint_masks(s, compute_humans)
            out = compute_velocities(
                j([s.human_pos, s.robot_pos], axis=1),
                j([s.human_vel, s.robot_vel], axis=1),
                j([pref, s.robot_vel], axis=1),
                j([radius, s.robot_radius + self._orca_pad], axis=1),
                j([s.human_vpref, s.robot_vpref], axis=1),
                params=self.orca_params,
                dt=self.dt,
                obstacles=self.obstacles,
                compute_mask=compute,
                neighbor_mask=neighbor,
            )
            return out[:, : self.H]
        return compute_velocities(
            s.human_pos,
            s.human_vel,
            pref,
            radius,
            s.human_vpref,
            params=self.orca_params,
            dt=self.dt,
            obstacles=self.obstacles,
            compute_mask=compute_humans,
        )

    def _collisions(self, r0, r1, h0, h1, s: WorldState, acting: np.ndarray):
        """(collided (B, K) bool, hit (B, K) int8 Hit codes: human before robot before wall)."""
        rr = s.robot_radius
        hit = np.zeros(acting.shape, dtype=np.int8)
        if self.H > 0:
            d = _min_dist_along(r0[:, :, None, :] - h0[:, None, :, :], r1[:, :, None, :] - h1[:, None, :, :])
            hit[(d < rr[:, :, None] + s.human_radius[:, None, :]).any(axis=2)] = Hit.HUMAN
        if self.K > 1:
            d = _min_dist_along(r0[:, :, None, :] - r0[:, None, :, :], r1[:, :, None, :] - r1[:, None, :, :])
            pair = acting[:, :, None] & acting[:, None, :] & ~np.eye(self.K, dtype=bool)[None]
            hit[(hit == 0) & (pair & (d < rr[:, :, None] + rr[:, None, :])).any(axis=2)] = Hit.ROBOT
        if self._wall_edges is not None:
            hit[(hit == 0) & _wall_contact(r1, rr, *self._wall_edges)] = Hit.WALL
        hit[~acting] = Hit.NONE
        return hit > 0, hit

    def _resample_human_goals(self, s: WorldState) -> None:
        if self.H == 0:
            return
        arrived = np.linalg.norm(s.human_goal - s.human_pos, axis=-1) < s.human_radius
        if not arrived.any():
            return
        for b in np.flatnonzero(arrived.any(axis=1)):
            j = np.flatnonzero(arrived[b])
            s.human_goal[b, j] = self.scenario.new_human_goals(
                self.rngs[b], s.human_pos[b, j], s.human_goal[b, j]
            )

    def _random_goal_changes(self, s: WorldState) -> None:
        """CrowdNav++'s random goal changing: every ``period`` of simulated time since the episode
        start, each human takes a new goal with ``probability`` (draws from the world's generator,
        none at all when off)."""
        if self._goal_change_steps == 0 or self.H == 0:
            return
        p = self.cfg.env.humans.random_goal_change.probability
        for b in np.flatnonzero(s.t % self._goal_change_steps == 0):
            j = np.flatnonzero(self.rngs[b].random(self.H) < p)
            if j.size:
                s.human_goal[b, j] = self.scenario.changed_human_goals(
                    self.rngs[b], s.human_pos[b, j], s.human_goal[b, j]
                )

    def _sense(self, s: WorldState, visible: np.ndarray | None = None) -> Sensed:
        """Views of humans and robots in each robot's sensor frame (x along the heading, where the
        FOV aperture points). ``visible``: robots that others can see."""
        th = s.robot_theta
        rel_w = s.human_pos[:, None, :, :] - s.robot_pos[:, :, None, :]  # (B, K, H, 2)
        human_rel = rotate_to_frame(rel_w, th[:, :, None])
        surf = np.linalg.norm(rel_w, axis=-1) - s.robot_radius[:, :, None] - s.human_radius[:, None, :]
        det = in_fov(human_rel, surf, self.fov_range, self.fov_angle)
        if self.K > 1:
            o = self._others
            vis = s.robot_active if visible is None else visible
            rel_rw = s.robot_pos[:, o, :] - s.robot_pos[:, :, None, :]  # (B, K, R, 2)
            robot_rel = rotate_to_frame(rel_rw, th[:, :, None])
            robot_rel_vel = rotate_to_frame(s.robot_vel[:, o, :], th[:, :, None])
            rsurf = np.linalg.norm(rel_rw, axis=-1) - s.robot_radius[:, :, None] - s.robot_radius[:, o]
            seen = in_fov(robot_rel, rsurf, self.robot_range, self.fov_angle) & vis[:, o]
        else:
            robot_rel = np.zeros((self.B, self.K, 0, 2))
            robot_rel_vel = np.zeros((self.B, self.K, 0, 2))
            seen = np.zeros((self.B, self.K, 0), dtype=bool)
        return Sensed(human_rel, surf, det, robot_rel, robot_rel_vel, seen)

    def _social_step(self, s: WorldState, acting: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The social term's reward and new carry, (B, K) each, evaluated on the robots that were
        acting only (the world discards the others' values: their reward is 0, their carry
        kept); ``base`` builds no inputs at all. Every row is computed independently, so this
        is bit-identical to evaluating all B x K rows."""
        B, K = self.B, self.K
        if not self.social.needs_inputs:
            return np.zeros((B, K)), s.social_carry.copy()
        reward = np.zeros(B * K)
        shape = self.social.carry_shape
        carry = s.social_carry.reshape(B * K, *shape).copy()
        rows = np.flatnonzero(acting.reshape(-1))
        if rows.size:
            r, c = self.social(self._social_inputs(s, self.sensed, robot_rows=rows), carry[rows])
            reward[rows], carry[rows] = r, c
        return reward.reshape(B, K), carry.reshape(B, K, *shape)

    def _social_inputs(
        self, s: WorldState, sen: Sensed, rows: np.ndarray | None = None, robot_rows: np.ndarray | None = None
    ) -> SocialInputs:
        """The social term's inputs of the robots of worlds ``rows`` (all when None), or of the
        flat robot rows ``robot_rows`` (indices into B*K), in that order."""
        B, K = self.B, self.K
        if robot_rows is None:
            worlds = np.arange(B) if rows is None else np.asarray(rows, dtype=np.int64)
            robot_rows = (worlds[:, None] * K + np.arange(K)).reshape(-1)
        robot_rows = np.asarray(robot_rows, dtype=np.int64)

        def take(a: np.ndarray) -> np.ndarray:
            return a.reshape(B * K, *a.shape[2:])[robot_rows]

        th = take(s.robot_theta)
        hv = rotate_to_frame(s.human_vel[robot_rows // K], th[:, None])
        rv = rotate_to_frame(take(s.robot_vel), th)
        pose = np.concatenate([take(s.robot_pos), th[:, None]], axis=1) if self.social.needs_pose else None
        return SocialInputs(
            human_rel_pos=take(sen.human_rel),
            human_rel_vel=hv,
            robot_vel=rv,
            surface_dist=take(sen.human_surface),
            detected=take(sen.human_detected),
            robot_pose=pose,
        )

    # ------------------------------------------------------------------------------------------
    # observations and global state
    # ------------------------------------------------------------------------------------------
    def observations(self) -> dict[str, np.ndarray]:
        """Per-robot observations, arrays with leading (B, K) (see multiprox.env.sensing), in each
        robot's observation frame ``robot_frame``; ``cos th, sin th`` give the heading."""
        s, sen = self.state, self.sensed
        th, fr = s.robot_theta, s.robot_frame
        goal_r = rotate_to_frame(s.robot_goal - s.robot_pos, fr)
        vel_r = rotate_to_frame(s.robot_vel, fr)
        turn = (fr - th)[..., None]  # sensor frame -> observation frame (exactly 0 for "heading")
        human_rel = rotate_to_frame(sen.human_rel, turn)
        robot_rel = rotate_to_frame(sen.robot_rel, turn)
        robot_rel_vel = rotate_to_frame(sen.robot_rel_vel, turn)
        ego = np.concatenate(
            [
                s.robot_pos,
                s.robot_goal,
                goal_r,
                vel_r,
                np.cos(th)[..., None],
                np.sin(th)[..., None],
                s.robot_radius[..., None],
                s.robot_vpref[..., None],
            ],
            axis=-1,
        )
        det = sen.human_detected
        humans = np.where(det[..., None], human_rel, 0.0)
        seen = sen.robot_seen
        robots = np.where(seen[..., None], np.concatenate([robot_rel, robot_rel_vel], axis=-1), 0.0)
        return {
            "ego": ego.astype(np.float32),
            "humans": humans.astype(np.float32),
            "human_mask": det.copy(),
            "robots": robots.astype(np.float32),
            "robot_mask": seen.copy(),
        }

    @property
    def state_dim(self) -> int:
        return 8 * self.K + 4 * self.H

    def global_state(self) -> np.ndarray:
        """(B, 8K + 4H) float32: robots [pos, vel, goal, theta, active] then humans [pos, vel]."""
        s = self.state
        B = self.B
        robots = np.concatenate(
            [
                s.robot_pos,
                s.robot_vel,
                s.robot_goal,
                s.robot_theta[..., None],
                s.robot_active[..., None].astype(np.float64),
            ],
            axis=-1,
        )
        humans = np.concatenate([s.human_pos, s.human_vel], axis=-1)
        return np.concatenate([robots.reshape(B, -1), humans.reshape(B, -1)], axis=-1).astype(np.float32)


# ----------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------


def check_num_worlds(num_worlds) -> int:
    """``num_worlds`` as an int; a TypeError unless it is an integer, a ValueError unless >= 1."""
    if isinstance(num_worlds, (bool, np.bool_)) or not isinstance(num_worlds, (int, np.integer)):
        raise TypeError(f"num_worlds must be an integer, got {num_worlds!r}")
    if num_worlds < 1:
        raise ValueError(f"num_worlds must be >= 1, got {num_worlds}")
    return int(num_worlds)


def social_params(cfg: Config):
    """The reward term's parameter object built from the config (FOV from the sensing config)."""
    from multiprox.reward.baselines import DistanceParams, VelocityParams

    rc = cfg.reward
    name = rc.social
    if name == "distance":
        return DistanceParams(d_disc=rc.distance.d_disc, k_d=rc.distance.k_d)
    if name == "velocity":
        return VelocityParams(d_p=rc.velocity.d_p, k_v=rc.velocity.k_v)
    if name.startswith("proxemic"):
        return proxemic_params(cfg)
    return None


def social_options(cfg: Config) -> dict:
    """The social term's keyword options from the config: for R_p the reading of its difference
    (``reward.proxemic.difference``) and the discount it needs for exact shaping
    (``train.gamma``, the trainer's own); none for the other terms."""
    if cfg.reward.social.startswith("proxemic"):
        return {"difference": cfg.reward.proxemic.difference, "gamma": cfg.train.gamma}
    return {}


def _per_row(mask: np.ndarray, like: np.ndarray) -> np.ndarray:
    """``mask`` (B, K) with trailing unit axes to broadcast against ``like`` (B, K, ...)."""
    return mask.reshape(mask.shape + (1,) * (like.ndim - mask.ndim))


def proxemic_params(cfg: Config):
    from multiprox.reward.proxemic import ProxemicParams, ProxemicZone

    p, sc = cfg.reward.proxemic, cfg.env.sensing
    zones = tuple(ProxemicZone(name, float(z[0]), float(z[1]), float(z[2])) for name, z in p.zones.items())
    return ProxemicParams(
        zones=zones,
        fov_range=sc.fov_range,
        fov_angle=math.radians(sc.fov_angle),
        resolution=p.resolution,
        kernel_sigma=p.kernel_sigma,
        lam=p.lam,
        aniso_speed_threshold=p.aniso_speed_threshold,
    )


def _min_dist_along(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Minimum norm of the straight segment from offsets p0 to p1 (..., 2)."""
    dd = p1 - p0
    den = np.einsum("...i,...i->...", dd, dd)
    tau = np.clip(-np.einsum("...i,...i->...", p0, dd) / np.maximum(den, 1e-12), 0.0, 1.0)
    tau = np.where(den > 1e-12, tau, 0.0)
    closest = p0 + tau[..., None] * dd
    return np.linalg.norm(closest, axis=-1)


def _wall_edges(walls: list[np.ndarray]):
    if not walls:
        return None
    a, b, poly_id = [], [], []
    for i, w in enumerate(walls):
        w = np.asarray(w, dtype=np.float64)
        a.append(w)
        b.append(np.roll(w, -1, axis=0))
        poly_id.append(np.full(len(w), i))
    return np.concatenate(a), np.concatenate(b), np.concatenate(poly_id), len(walls)


def _wall_contact(p: np.ndarray, radius: np.ndarray, a, b, poly_id, n_poly) -> np.ndarray:
    """(B, K) robots whose disc touches or lies inside a (convex, counter-clockwise) wall polygon."""
    ab = b - a  # (E, 2)
    ap = p[..., None, :] - a  # (B, K, E, 2)
    tau = np.clip(np.einsum("...ei,ei->...e", ap, ab) / np.einsum("ei,ei->e", ab, ab), 0.0, 1.0)
    closest = a + tau[..., None] * ab
    dist = np.linalg.norm(p[..., None, :] - closest, axis=-1)  # (B, K, E)
    touch = (dist < radius[..., None]).any(axis=-1)
    cross = ab[:, 0] * ap[..., 1] - ab[:, 1] * ap[..., 0]  # >= 0 on the inner side of a CCW edge
    for i in range(n_poly):
        touch |= (cross[..., poly_id == i] >= 0).all(axis=-1)
    return touch
