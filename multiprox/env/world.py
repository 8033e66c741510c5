"""The batched world: B independent crowd worlds stepped at once.

All state lives in :class:`WorldState` (numpy arrays with a leading world axis B). One step is a
sequence of compiled kernels over all worlds (``multiprox.env.step_kernels``, the human models'
and the social term's own), the same for every B, with no Python loop over worlds, humans or robots
on the hot path::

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
from multiprox.contract import EGO_DIM, flat_obs_dim
from multiprox.env import step_kernels as sk
from multiprox.env.orca import OrcaParams, orca_step, prepare_obstacles
from multiprox.env.scenarios import make_scenario
from multiprox.env.social_force import SocialForceParams, prepare_walls, social_force_velocities
from multiprox.env.sensing import other_robot_index
from multiprox.jit import run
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
        self._R = self._others.shape[1]
        self._obs_layout = sk.obs_layout(self.H, self._R)
        self._obs_dim = flat_obs_dim(self.H, self._R)
        self._walls_k = _wall_kernel_arrays(self._wall_edges)
        self._all_humans = np.ones((self.B, self.H), dtype=bool)
        self._time_limit = int(e.time_limit)
        self._heading_thr = float(e.robots.heading_speed_threshold)
        rc = cfg.reward
        self._reward_consts = (float(rc.collision), float(rc.success), float(rc.potential_weight))
        self._proxemic = cfg.reward.social.startswith("proxemic")
        self.social = make_social_term(cfg.reward.social, social_params(cfg), **social_options(cfg))
        self.frame = e.observation.frame
        gc = e.humans.random_goal_change  # period in whole steps, 0 = off
        self._goal_change_steps = max(1, round(gc.period / self.dt)) if gc.enabled else 0
        self.rngs: list[np.random.Generator] = []
        self.state: WorldState | None = None
        self.sensed: Sensed | None = None
        self._views = None  # the social term's velocity inputs of the last sensing (World._sense)
        self._orca_scratch = None  # World._orca's agent arrays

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
        sensed, views = self._sense(s, social=self.social.needs_inputs)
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
            inputs = self._social_inputs(s, sensed, views, rows)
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
        self.sensed, views = self._sense(s, social=self.social.needs_inputs)
        if self.social.needs_inputs:
            init = self.social.init(self._social_inputs(s, self.sensed, views))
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

        # robot kinematics: the action's norm clipped to v_pref, rotated from the observation frame
        # to the world (step_kernels.robot_velocities)
        v_robot = np.empty((B, K, 2))
        run(sk.robot_velocities, np.ascontiguousarray(actions, dtype=np.float64), s.robot_vpref,
            s.robot_frame, acting, v_robot)  # fmt: skip

        # humans: one joint ORCA / social-force step from the previous state
        v_human = self._human_velocities(s) if H > 0 else s.human_vel

        # positions, collisions along the step, goals after it, the new headings
        new_robot, theta, d_goal = np.empty((B, K, 2)), np.empty((B, K)), np.empty((B, K))
        collided, reached = np.empty((B, K), dtype=bool), np.empty((B, K), dtype=bool)
        hit = np.empty((B, K), dtype=np.int8)
        new_human, arrived = np.empty((B, H, 2)), np.empty((B, H), dtype=bool)
        any_arrived = run(sk.advance, s.robot_pos, v_robot, s.robot_goal, s.robot_radius, s.robot_theta,
                          acting, s.human_pos, v_human, s.human_goal, s.human_radius, dt, self._heading_thr,
                          *self._walls_k, new_robot, theta, d_goal, collided, reached, hit, new_human,
                          arrived)  # fmt: skip

        # commit the state
        s.robot_pos, s.robot_vel, s.robot_theta = new_robot, v_robot, theta
        if self.frame == "heading":
            s.robot_frame = theta.copy()
        s.human_pos, s.human_vel = new_human, v_human
        s.t = s.t + 1
        d_prev = s.d_goal
        if any_arrived:
            self._resample_human_goals(s, arrived)
        self._random_goal_changes(s)

        # sensing and rewards on the new state (robots that finished this step still sense, so
        # their final observation and reward are those of the pose they ended in)
        self.sensed, self._views = self._sense(s, acting, social=self.social.needs_inputs)
        r_social, carry = self._social_step(s, acting)
        carry_before = s.social_carry
        s.social_carry = np.where(_per_row(acting, carry), carry, carry_before)
        if self.social.pays_terminal:  # exact shaping: Phi(terminal) = 0 on a terminating step
            end = self.social.terminal_reward(carry_before.reshape(B * K, *self.social.carry_shape))
            end = end.reshape(B, K)
        else:
            end = r_social
        # the time-limit step ends every robot that acted in it (Gymnasium's TimeLimit convention):
        # a robot that also collided or arrived in it is terminated *and* truncated
        f = lambda dtype=np.float64: np.empty((B, K), dtype=dtype)  # noqa: E731
        reward, t_col, t_suc, t_pot, t_soc, outcome = f(), f(), f(), f(), f(), f(np.int64)
        terminated, truncated, active, d_kept = f(bool), f(bool), f(bool), f()
        run(sk.step_rewards, collided, reached, acting, s.t, self._time_limit, d_prev, d_goal, r_social, end,
            self.social.pays_terminal, *self._reward_consts, reward, t_col, t_suc, t_pot, t_soc, outcome,
            terminated, truncated, active, d_kept)  # fmt: skip
        s.robot_active, s.d_goal = active, d_kept
        terms = {"collision": t_col, "success": t_suc, "potential": t_pot, "social": t_soc}
        if self._proxemic:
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
        """New ORCA velocities of the humans (``compute_humans`` of them; the others keep theirs):
        the agent arrays built by ``step_kernels.orca_inputs`` (robots appended as agents when
        visible to humans), then the ORCA kernel without its argument checks."""
        B, H, K = self.B, self.H, self.K
        N = H + K if self.cfg.env.robots.visible_to_humans else H
        ch = self._all_humans if compute_humans is None else np.ascontiguousarray(compute_humans, dtype=bool)
        if self._orca_scratch is None:  # the agent arrays: the world's own, rewritten at every call
            e = np.empty
            self._orca_scratch = (e((B, N, 2)), e((B, N, 2)), e((B, N, 2)), e((B, N)), e((B, N)),
                                  e((B, N), dtype=bool), e((B, N), dtype=bool))  # fmt: skip
        pos, vel, pref, radius, vmax, compute, neighbor = self._orca_scratch
        run(sk.orca_inputs, s.human_pos, s.human_vel, s.human_goal, s.human_radius, s.human_vpref, ch,
            s.robot_pos, s.robot_vel, s.robot_radius, s.robot_vpref, s.robot_active, self._orca_pad,
            pos, vel, pref, radius, vmax, compute, neighbor)  # fmt: skip
        p, obstacles = self.orca_params, self.obstacles
        out = orca_step(pos, vel, pref, radius, vmax, compute, neighbor, p, self.dt, obstacles)
        return out[:, :H] if N > H else out

    def _resample_human_goals(self, s: WorldState, arrived: np.ndarray) -> None:
        """New goals for the humans ``arrived`` (B, H) (within their radius of their goal)."""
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

    def _sense(self, s: WorldState, visible: np.ndarray | None = None, social: bool = False):
        """Views of humans and robots in each robot's sensor frame (x along the heading, where the
        FOV aperture points; ``step_kernels.sense``). ``visible``: robots that others can see
        (default: the active ones). Returns the :class:`Sensed` and, when ``social``, the social
        term's velocity inputs ``(human_rel_vel (B, K, H, 2), robot_vel (B, K, 2))`` in that frame
        (else None)."""
        B, K, H, R = self.B, self.K, self.H, self._R
        vis = s.robot_active if visible is None else visible
        sen = Sensed(
            human_rel=np.empty((B, K, H, 2)),
            human_surface=np.empty((B, K, H)),
            human_detected=np.empty((B, K, H), dtype=bool),
            robot_rel=np.empty((B, K, R, 2)),
            robot_rel_vel=np.empty((B, K, R, 2)),
            robot_seen=np.empty((B, K, R), dtype=bool),
        )
        views = (np.empty((B, K, H, 2)), np.empty((B, K, 2))) if social else (_NO_HV, _NO_RV)
        run(sk.sense, s.robot_pos, s.robot_vel, s.robot_theta, s.robot_radius, vis, s.human_pos, s.human_vel,
            s.human_radius, self._others, self.fov_range, self.robot_range, self.fov_angle,
            sen.human_rel, sen.human_surface, sen.human_detected, sen.robot_rel, sen.robot_rel_vel,
            sen.robot_seen, *views)  # fmt: skip
        return sen, (views if social else None)

    def _social_step(self, s: WorldState, acting: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The social term's reward and new carry, (B, K) each, evaluated on the robots that were
        acting only (the world discards the others' values: their reward is 0, their carry
        kept); ``base`` builds no inputs at all. Every row is computed independently, so this
        is bit-identical to evaluating all B x K rows. Reads the velocity views of this step's
        sensing (``self._views``)."""
        views = self._views
        B, K = self.B, self.K
        if not self.social.needs_inputs:
            return np.zeros((B, K)), s.social_carry.copy()
        shape = self.social.carry_shape
        carry = s.social_carry.reshape(B * K, *shape).copy()
        flat = acting.reshape(-1)
        if flat.all():  # every row: views, no gather
            r, c = self.social(self._social_inputs(s, self.sensed, views), carry)
            return np.asarray(r, dtype=np.float64).reshape(B, K), np.asarray(c).reshape(B, K, *shape)
        reward = np.zeros(B * K)
        rows = np.flatnonzero(flat)
        if rows.size:
            r, c = self.social(self._social_inputs(s, self.sensed, views, robot_rows=rows), carry[rows])
            reward[rows], carry[rows] = r, c
        return reward.reshape(B, K), carry.reshape(B, K, *shape)

    def _social_inputs(
        self,
        s: WorldState,
        sen: Sensed,
        views,
        rows: np.ndarray | None = None,
        robot_rows: np.ndarray | None = None,
    ) -> SocialInputs:
        """The social term's inputs of the robots of worlds ``rows`` (all when None), or of the
        flat robot rows ``robot_rows`` (indices into B*K), in that order; ``views``: the velocity
        inputs returned by :meth:`_sense`."""
        B, K = self.B, self.K
        if rows is None and robot_rows is None:

            def take(a: np.ndarray) -> np.ndarray:
                return a.reshape(B * K, *a.shape[2:])

        else:
            if robot_rows is None:
                worlds = np.asarray(rows, dtype=np.int64)
                robot_rows = (worlds[:, None] * K + np.arange(K)).reshape(-1)
            robot_rows = np.asarray(robot_rows, dtype=np.int64)

            def take(a: np.ndarray) -> np.ndarray:
                return a.reshape(B * K, *a.shape[2:])[robot_rows]

        hv, rv = views
        th = take(s.robot_theta)
        pose = np.concatenate([take(s.robot_pos), th[:, None]], axis=1) if self.social.needs_pose else None
        return SocialInputs.trusted(  # the arrays of World._sense: float64 / bool of the right shapes
            human_rel_pos=take(sen.human_rel),
            human_rel_vel=take(hv),
            robot_vel=take(rv),
            surface_dist=take(sen.human_surface),
            detected=take(sen.human_detected),
            robot_pose=pose,
        )

    # ------------------------------------------------------------------------------------------
    # observations and global state
    # ------------------------------------------------------------------------------------------
    def observations(self) -> dict[str, np.ndarray]:
        """Per-robot observations, arrays with leading (B, K) (see multiprox.env.sensing), in each
        robot's observation frame ``robot_frame``; ``cos th, sin th`` give the heading
        (``step_kernels.observe``). Fresh arrays at every call."""
        B, K, H, R = self.B, self.K, self.H, self._R
        out = {
            "ego": np.empty((B, K, EGO_DIM), dtype=np.float32),
            "humans": np.empty((B, K, H, 2), dtype=np.float32),
            "human_mask": np.empty((B, K, H), dtype=bool),
            "robots": np.empty((B, K, R, 4), dtype=np.float32),
            "robot_mask": np.empty((B, K, R), dtype=bool),
        }
        self._observe(*out.values(), _NO_FLAT)
        return out

    def flat_observations(self) -> np.ndarray:
        """(B, K, D) float32: :meth:`observations` flattened as
        :func:`multiprox.env.sensing.flatten_obs` (the shells' vectors), written directly."""
        flat = np.empty((self.B, self.K, self._obs_dim), dtype=np.float32)
        self._observe(*_NO_DICT, flat)
        return flat

    def _observe(self, ego, humans, human_mask, robots, robot_mask, flat) -> None:
        s, sen = self.state, self.sensed
        run(sk.observe, s.robot_pos, s.robot_goal, s.robot_vel, s.robot_theta, s.robot_frame,
            s.robot_radius, s.robot_vpref, sen.human_rel, sen.human_detected, sen.robot_rel,
            sen.robot_rel_vel, sen.robot_seen, self._obs_layout, ego, humans, human_mask, robots,
            robot_mask, flat)  # fmt: skip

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
    """R_p's parameters of ``cfg`` (every ``reward.proxemic`` field, the sensing range and FOV)."""
    from multiprox.reward.proxemic import ProxemicParams

    return ProxemicParams.from_config(cfg)


# placeholders for the outputs a kernel call does not want (no rows)
_NO_HV, _NO_RV = np.empty((0, 1, 1, 2)), np.empty((0, 1, 2))
_NO_FLAT = np.empty((0, 1, 1), dtype=np.float32)
_NO_DICT = (
    np.empty((0, 1, EGO_DIM), dtype=np.float32),
    np.empty((0, 1, 1, 2), dtype=np.float32),
    np.empty((0, 1, 1), dtype=bool),
    np.empty((0, 1, 1, 4), dtype=np.float32),
    np.empty((0, 1, 1), dtype=bool),
)


def _wall_kernel_arrays(edges) -> tuple:
    """The wall edges as ``step_kernels.advance`` reads them: a (E, 2), b - a, |b - a|^2 (the
    numpy expressions of :func:`_wall_contact`, so the same bits), polygon index, polygon count."""
    if edges is None:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int64), 0
    a, b, poly_id, n_poly = edges
    ab = b - a
    return a, ab, np.einsum("ei,ei->e", ab, ab), poly_id.astype(np.int64), int(n_poly)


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
