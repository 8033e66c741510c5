"""Typed, validated configuration.

Every YAML file in ``configs/`` (:data:`CONFIG_DIR`) maps one to one onto :class:`Config`.
Unknown keys and invalid values raise :class:`ConfigError` naming the dotted key
(``env.num_humans``). Configs are plain dataclasses: they are never mutated at run time by the
simulator (per-agent random attributes live in the world state arrays, not here).
"""

from __future__ import annotations

import copy
import dataclasses
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

import yaml

from multiprox.contract import (
    DEFAULT_ZONES,
    HEADING_SPEED_THRESHOLD,
    HUMAN_MODELS,
    OBS_BOUND,
    SCENARIOS,
    SOCIAL_TERM_NAMES,
    ConfigError,
)
from multiprox.utils import atomic_write_text


#: Config keys that do not change what a run computes (threads, device, logging): a run may be
#: resumed, or a finished run reused by a sweep, with different values for them.
RUNTIME_KEYS = (
    "train.progress_bar",
    "train.tensorboard",
    "train.log_every",
    "train.checkpoint_every",
    "train.device",
    "train.torch_threads",
    "train.update_threads",
    "train.numba_threads",
    "train.snapshot_every",
)


#: The longest excerpt of a bad value an error message shows (a value may be huge: a long
#: ``--set`` list, a YAML structure of shared aliases whose full repr is exponential).
MAX_SHOWN = 120


def _show(value: Any) -> str:
    """A bounded excerpt of ``value``'s repr (:mod:`reprlib`: a few items per level, a few levels,
    at most :data:`MAX_SHOWN` characters), computed without walking the whole value."""
    import reprlib

    r = reprlib.Repr()
    r.maxlevel, r.maxlist, r.maxtuple, r.maxdict, r.maxset = 3, 6, 6, 6, 6
    r.maxstring, r.maxother, r.maxlong = 80, 80, 40
    try:
        text = r.repr(value)
    except Exception:  # noqa: BLE001 -- a value whose repr fails
        text = f"<{type(value).__name__}>"
    return text if len(text) <= MAX_SHOWN else text[: MAX_SHOWN - 3] + "..."


CONFIG_DIR = Path(__file__).resolve().parent / "configs"
"""The shipped configs (scenarios, quick start, the paper's runs, experiments). They live in
the package, so a regular (non-editable) install has them; a checkout's top-level
``configs/`` is a link to this folder."""


# --------------------------------------------------------------------------------------------
# Environment
# --------------------------------------------------------------------------------------------


#: The longest ``random_goal_change.period`` (s): a year of simulated time, far beyond any episode,
#: and small enough that the period in steps (period / dt) is an exact integer.
MAX_GOAL_CHANGE_PERIOD = 3.15e7


@dataclass
class RandomGoalChangeConfig:
    # CrowdNav++'s random_goal_changing: every `period` seconds of simulated time (rounded to whole
    # steps) each human, with probability `probability`, takes a new goal drawn like its scenario
    # draws goals (docs/environment.md). Off by default.
    enabled: bool = False
    probability: float = 0.5
    period: float = 5.0

    def validate(self, p: str) -> None:
        if not (isinstance(self.probability, (int, float)) and 0.0 <= self.probability <= 1.0):
            raise ConfigError(f"{p}.probability must be in [0, 1], got {_show(self.probability)}")
        _positive(self.period, f"{p}.period")
        if self.period > MAX_GOAL_CHANGE_PERIOD:
            raise ConfigError(
                f"{p}.period = {_show(self.period)} s is too long: at most {MAX_GOAL_CHANGE_PERIOD:g} s "
                "(the period is counted in whole steps; use enabled: false to turn goal changes off)"
            )


@dataclass
class HumanConfig:
    radius: float = 0.3
    v_pref: float = 1.0
    # Per-human attribute randomisation (CrowdNav++): v_pref ~ U(v_pref_range), radius ~ U(radius_range)
    randomize_attributes: bool = False
    v_pref_range: tuple[float, float] = (0.5, 1.5)
    radius_range: tuple[float, float] = (0.3, 0.5)
    # env.human_model = mixed: each human follows social force with this probability (drawn per
    # human at every reset from the world's generator), ORCA otherwise
    social_force_fraction: float = 0.5
    random_goal_change: RandomGoalChangeConfig = field(default_factory=RandomGoalChangeConfig)

    def validate(self, p: str) -> None:
        _positive(self.radius, f"{p}.radius")
        _positive(self.v_pref, f"{p}.v_pref")
        _range_pair(self.v_pref_range, f"{p}.v_pref_range")
        _range_pair(self.radius_range, f"{p}.radius_range")
        f = self.social_force_fraction
        if not (isinstance(f, (int, float)) and 0.0 <= f <= 1.0):
            raise ConfigError(f"{p}.social_force_fraction must be in [0, 1], got {_show(f)}")


@dataclass
class RobotConfig:
    radius: float = 0.3
    v_pref: float = 1.0
    # Robots are invisible to the humans by default (the CrowdNav++ / MultiSoc setting), whatever
    # env.human_model; visible robots repel social-force humans and are ORCA agents to ORCA ones.
    visible_to_humans: bool = False
    # Speed under which the heading is kept (holonomic robots: heading = last non-negligible velocity).
    heading_speed_threshold: float = HEADING_SPEED_THRESHOLD

    def validate(self, p: str) -> None:
        _positive(self.radius, f"{p}.radius")
        _positive(self.v_pref, f"{p}.v_pref")
        _nonneg(self.heading_speed_threshold, f"{p}.heading_speed_threshold")


@dataclass
class OrcaConfig:
    neighbor_dist: float = 10.0
    max_neighbors: int = -1  # -1: all agents of the world
    time_horizon: float = 5.0
    time_horizon_obst: float = 5.0
    safety_space: float = 0.15  # ORCA radius = radius + radius_pad + safety_space
    radius_pad: float = 0.01

    def validate(self, p: str) -> None:
        _positive(self.neighbor_dist, f"{p}.neighbor_dist")
        if not isinstance(self.max_neighbors, int) or self.max_neighbors < -1:
            raise ConfigError(
                f"{p}.max_neighbors must be an int >= -1 (-1 = all), got {_show(self.max_neighbors)}"
            )
        _positive(self.time_horizon, f"{p}.time_horizon")
        _positive(self.time_horizon_obst, f"{p}.time_horizon_obst")
        _nonneg(self.safety_space, f"{p}.safety_space")
        _nonneg(self.radius_pad, f"{p}.radius_pad")


@dataclass
class SocialForceConfig:
    """Social-force humans (docs/humans.md). A, B, KI: CrowdNav's / MultiSoc's ``config.sf``."""

    A: float = 2.0  # m/s^2, repulsion strength between agents
    B: float = 1.0  # m, repulsion range
    KI: float = 1.0  # 1/s, inverse relaxation time of the goal attraction
    wall_A: float = 2.0  # m/s^2, wall repulsion strength
    wall_B: float = 0.2  # m, wall repulsion range

    def validate(self, p: str) -> None:
        _nonneg(self.A, f"{p}.A")
        _positive(self.B, f"{p}.B")
        _positive(self.KI, f"{p}.KI")
        _nonneg(self.wall_A, f"{p}.wall_A")
        _positive(self.wall_B, f"{p}.wall_B")


@dataclass
class SensingConfig:
    fov_range: float = 5.0  # m, surface distance
    fov_angle: float = 360.0  # degrees, full aperture centred on the heading
    robot_range: float | None = None  # range for seeing other robots; None = fov_range

    def validate(self, p: str) -> None:
        _positive(self.fov_range, f"{p}.fov_range")
        if not (0.0 < self.fov_angle <= 360.0):
            raise ConfigError(f"{p}.fov_angle must be in (0, 360] degrees, got {_show(self.fov_angle)}")
        if self.robot_range is not None:
            _positive(self.robot_range, f"{p}.robot_range")


OBSERVATION_FRAMES = ("heading", "world", "goal")


@dataclass
class ObservationConfig:
    # The frame of observations and actions (docs/environment.md): "heading" turns with the
    # robot's heading (last non-negligible velocity), "world" keeps world-aligned axes centred on
    # the robot (CrowdNav++), "goal" points its x axis at the goal, fixed per episode at reset.
    frame: str = "heading"

    def validate(self, p: str) -> None:
        if self.frame not in OBSERVATION_FRAMES:
            raise ConfigError(f"{p}.frame must be one of {OBSERVATION_FRAMES}, got {_show(self.frame)}")


@dataclass
class CircleCrossingConfig:
    circle_radius: float = 6.0 * math.sqrt(2.0)
    position_noise: float = 0.5  # humans' spawn/goal noise, U(-noise, noise) per axis (A: v_pref-scaled)
    robot_square: float = 6.0  # robot start and goal ~ U[-6, 6]^2
    min_start_goal: float = 8.0

    def validate(self, p: str) -> None:
        _positive(self.circle_radius, f"{p}.circle_radius")
        _nonneg(self.position_noise, f"{p}.position_noise")
        _positive(self.robot_square, f"{p}.robot_square")
        _nonneg(self.min_start_goal, f"{p}.min_start_goal")
        # Robot start and goal are uniform in the square and redrawn until they are this far
        # apart. Up to the square's side a pair qualifies with probability >= 2.5% (measured
        # 0.0250 for side 1 over 1e7 pairs), so the bounded sampler cannot run dry; past it the
        # probability falls to 0 at the diagonal and the draws would never end.
        side = 2.0 * self.robot_square
        if self.min_start_goal > side:
            raise ConfigError(
                f"{p}.min_start_goal = {_show(self.min_start_goal)} must be at most the side of "
                f"the robots' square, 2 * {p}.robot_square = {side:g} (beyond it a uniform "
                f"start-goal pair is that far apart too rarely to be drawn)"
            )


@dataclass
class CorridorConfig:
    width: float = 8.5  # free width between the walls (x in [-w/2, w/2])
    length: float = 17.0  # walls span y in [-length/2, length/2]
    wall_thickness: float = 0.5
    band: float = 5.0  # depth of the start/goal bands at each end (inside the corridor)

    def validate(self, p: str) -> None:
        _positive(self.width, f"{p}.width")
        _positive(self.length, f"{p}.length")
        _positive(self.wall_thickness, f"{p}.wall_thickness")
        _positive(self.band, f"{p}.band")
        if 2 * self.band >= self.length:
            raise ConfigError(f"{p}.band must be less than half of the corridor length")

    def validate_agents(self, p: str, radius: float, gap: float) -> None:
        """The corridor must hold an agent of ``radius`` (spawned ``radius + 0.1`` from the walls
        and from the outer end of its band)."""
        margin = radius + 0.1
        if self.width < 2.0 * margin:
            raise ConfigError(
                f"{p}.width = {_show(self.width)} is too narrow: spawns keep radius + 0.1 = "
                f"{margin:g} m from each wall, so it must be at least {2 * margin:g}"
            )
        if self.band < margin:
            raise ConfigError(
                f"{p}.band = {_show(self.band)} is too shallow: spawns keep radius + 0.1 = "
                f"{margin:g} m from the band's outer end, so it must be at least {margin:g}"
            )
        if self.length < 2.0 * margin + 2.0 * radius + gap:
            raise ConfigError(
                f"{p}.length = {_show(self.length)} is too short for a start band and a goal "
                f"band {2 * radius + gap:g} m apart: at least "
                f"{2 * margin + 2 * radius + gap:g}"
            )


@dataclass
class EnvConfig:
    scenario: str = "circle_crossing"
    # How humans move: orca (RVO2), social_force (CrowdNav / MultiSoc's model, docs/humans.md) or
    # mixed (each human drawn at reset, env.humans.social_force_fraction social force)
    human_model: str = "orca"
    num_humans: int = 15
    num_robots: int = 1
    dt: float = 0.25
    time_limit: int = 100  # robot steps per episode
    spawn_gap: float = 0.25  # spawns keep r_i + r_j + spawn_gap from each other
    # PettingZoo shell only: finished robots stay in ``agents`` until the episode ends (fixed agent
    # set, zero observations, reward 0; docs/environment.md "Agent life cycle").
    keep_finished: bool = False
    humans: HumanConfig = field(default_factory=HumanConfig)
    robots: RobotConfig = field(default_factory=RobotConfig)
    orca: OrcaConfig = field(default_factory=OrcaConfig)
    social_force: SocialForceConfig = field(default_factory=SocialForceConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    circle_crossing: CircleCrossingConfig = field(default_factory=CircleCrossingConfig)
    corridor: CorridorConfig = field(default_factory=CorridorConfig)

    def validate(self, p: str) -> None:
        if self.scenario not in SCENARIOS:
            raise ConfigError(f"{p}.scenario must be one of {SCENARIOS}, got {_show(self.scenario)}")
        if self.human_model not in HUMAN_MODELS:
            raise ConfigError(f"{p}.human_model must be one of {HUMAN_MODELS}, got {_show(self.human_model)}")
        if not isinstance(self.num_humans, int) or self.num_humans < 0:
            raise ConfigError(f"{p}.num_humans must be an int >= 0, got {_show(self.num_humans)}")
        if not isinstance(self.num_robots, int) or self.num_robots < 1:
            raise ConfigError(f"{p}.num_robots must be an int >= 1, got {_show(self.num_robots)}")
        _positive(self.dt, f"{p}.dt")
        if not isinstance(self.time_limit, int) or self.time_limit < 1:
            raise ConfigError(f"{p}.time_limit must be an int >= 1, got {_show(self.time_limit)}")
        _nonneg(self.spawn_gap, f"{p}.spawn_gap")
        if not isinstance(self.keep_finished, bool):
            raise ConfigError(f"{p}.keep_finished must be true or false, got {_show(self.keep_finished)}")

    def validate_joint(self, p: str) -> None:
        """Checks across sub-sections, run after each of them passed its own validation."""
        hc = self.humans
        r_human = hc.radius_range[1] if hc.randomize_attributes else hc.radius
        if self.scenario == "corridor":
            self.corridor.validate_agents(f"{p}.corridor", max(self.robots.radius, r_human), self.spawn_gap)
        limit = max_dt(self)
        if self.dt > limit:
            v = _max_speed(self)
            far = _scene_extent(self) + v * self.dt * self.time_limit
            raise ConfigError(
                f"{p}.dt = {_show(self.dt)} is too large for {p}.time_limit = {self.time_limit}: at "
                f"{v:g} m/s an agent could end {far:.4g} m from the origin, and observations "
                f"(differences of two such positions) must stay within OBS_BOUND = {OBS_BOUND:g}; "
                f"the limit is {p}.dt <= {limit:.6g}"
            )
        steps = hc.random_goal_change.period / self.dt
        if not steps <= 2.0**53:  # the world counts the period in whole steps
            raise ConfigError(
                f"{p}.humans.random_goal_change.period = {_show(hc.random_goal_change.period)} s is "
                f"{steps:.3g} steps of {p}.dt = {_show(self.dt)}: at most 2**53 steps"
            )
        if self.human_model != "orca":
            # env modules are imported here, not at the top: importing any of them runs
            # multiprox/env/__init__.py, which builds the envs, which import this module
            from multiprox.env.social_force import check_force_bound

            try:
                check_force_bound(
                    self.social_force,
                    num_agents=self.num_humans + self.num_robots,
                    max_radius=max(self.robots.radius, r_human),
                    max_speed=_max_speed(self),
                    dt=self.dt,
                )
            except ValueError as e:
                raise ConfigError(f"{p}.social_force.{e}") from None
        from multiprox.env.scenarios import check_capacity  # (lazy: see check_force_bound above)

        check_capacity(self, p)


def _max_speed(e: EnvConfig) -> float:
    hc = e.humans
    return max(e.robots.v_pref, hc.v_pref_range[1] if hc.randomize_attributes else hc.v_pref)


def _scene_extent(e: EnvConfig) -> float:
    """The farthest from the origin that any spawn point or goal lies (m)."""
    if e.scenario == "corridor":
        return math.hypot(e.corridor.width / 2.0, e.corridor.length / 2.0)
    c = e.circle_crossing
    return max(c.circle_radius + math.sqrt(2.0) * c.position_noise, math.sqrt(2.0) * c.robot_square)


def max_dt(e: EnvConfig) -> float:
    """The largest ``env.dt`` for which observations stay inside their Box, ``+-OBS_BOUND``.

    Every agent starts and every goal lies within the scene extent E of the origin, and no agent
    moves faster than the largest v_pref (robot actions are clipped to it; ORCA and social force
    cap human speeds at theirs), so after ``time_limit`` steps an agent is within E + v dt T of
    the origin. Every observed quantity is a position, a goal, a difference of two of them (at
    most 2 (E + v dt T)), a velocity or a bounded constant, so ``2 (E + v dt T) <= OBS_BOUND``
    keeps all of them inside.
    """
    return (OBS_BOUND / 2.0 - _scene_extent(e)) / (_max_speed(e) * e.time_limit)


# --------------------------------------------------------------------------------------------
# Rewards
# --------------------------------------------------------------------------------------------


# The proxemic cost map has (2 n + 1)^2 cells per robot with n = fov_range / resolution: 1001^2
# float64 cells are 8 MB per robot and step, the most a training batch can hold.
MAX_COSTMAP_HALF_CELLS = 500


@dataclass
class ProxemicConfig:
    lam: float = 15.0
    resolution: float = 0.1
    kernel_sigma: float | None = None  # None: fov_range / 1.5
    zones: dict[str, list[float]] = field(
        default_factory=lambda: {k: list(v) for k, v in DEFAULT_ZONES.items()}
    )
    aniso_speed_threshold: float = 0.05
    # C_{t-1} of r = -lam (C_t - C_{t-1}): "state" (the previous state, the default), "pose" (the
    # robot's previous pose on this step's humans) or "shaping" (exact potential-based shaping,
    # r = -lam (gamma C_t - C_{t-1}), gamma = train.gamma, Phi(terminal) = 0); docs/rewards.md
    difference: str = "state"

    def validate(self, p: str) -> None:
        if self.difference not in ("state", "pose", "shaping"):
            raise ConfigError(
                f"{p}.difference must be 'state', 'pose' or 'shaping', got {_show(self.difference)}"
            )
        _nonneg(self.lam, f"{p}.lam")
        _positive(self.resolution, f"{p}.resolution")
        if self.kernel_sigma is not None:
            _positive(self.kernel_sigma, f"{p}.kernel_sigma")
        if not self.zones:
            raise ConfigError(f"{p}.zones must hold at least one zone")
        for name, z in self.zones.items():
            if not (isinstance(z, (list, tuple)) and len(z) == 3):
                raise ConfigError(f"{p}.zones.{name} must be [mu, sigma, A], got {_show(z)}")
            for v, what in zip(z, ("mu", "sigma", "A")):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ConfigError(f"{p}.zones.{name}[{what}] must be a number, got {_show(v)}")
            _nonneg(z[0], f"{p}.zones.{name}[mu]")
            _positive(z[1], f"{p}.zones.{name}[sigma]")
            _nonneg(z[2], f"{p}.zones.{name}[A]")
        _nonneg(self.aniso_speed_threshold, f"{p}.aniso_speed_threshold")


@dataclass
class DistanceRewardConfig:
    d_disc: float = 0.25
    k_d: float = 2.5

    def validate(self, p: str) -> None:
        _nonneg(self.d_disc, f"{p}.d_disc")
        _nonneg(self.k_d, f"{p}.k_d")


@dataclass
class VelocityRewardConfig:
    d_p: float = 1.2
    k_v: float = 0.5

    def validate(self, p: str) -> None:
        _positive(self.d_p, f"{p}.d_p")
        _nonneg(self.k_v, f"{p}.k_v")


@dataclass
class RewardConfig:
    social: str = "base"
    collision: float = -10.0
    success: float = 10.0
    potential_weight: float = 1.0
    proxemic: ProxemicConfig = field(default_factory=ProxemicConfig)
    distance: DistanceRewardConfig = field(default_factory=DistanceRewardConfig)
    velocity: VelocityRewardConfig = field(default_factory=VelocityRewardConfig)

    def validate(self, p: str) -> None:
        if self.social not in SOCIAL_TERM_NAMES:
            raise ConfigError(f"{p}.social must be one of {SOCIAL_TERM_NAMES}, got {_show(self.social)}")
        for k in ("collision", "success", "potential_weight"):
            _finite(getattr(self, k), f"{p}.{k}")


# --------------------------------------------------------------------------------------------
# Policy, training, evaluation
# --------------------------------------------------------------------------------------------

NETWORKS = ("attngraph", "multisoc")


@dataclass
class PolicyConfig:
    network: str = "attngraph"
    preset: str = "small"
    sizes: dict[str, Any] = field(default_factory=dict)  # size overrides passed to the network
    log_std_init: float = -0.5

    def validate(self, p: str) -> None:
        if self.network not in NETWORKS:
            raise ConfigError(f"{p}.network must be one of {NETWORKS}, got {_show(self.network)}")
        if self.preset not in ("small", "paper"):
            raise ConfigError(f"{p}.preset must be 'small' or 'paper', got {_show(self.preset)}")
        _finite(self.log_std_init, f"{p}.log_std_init")
        for k, v in self.sizes.items():  # the network checks the keys and their consistency
            if not isinstance(v, (bool, int, float)) or (isinstance(v, float) and not math.isfinite(v)):
                raise ConfigError(
                    f"{p}.sizes.{_show(k)} must be a finite number or true/false, got {_show(v)}"
                )
        if self.sizes:
            _check_size_counts(self, p)


def _check_size_counts(pc: PolicyConfig, p: str) -> None:
    """The ``policy.sizes`` overrides of widths, depths and head counts (keys whose preset value
    is an integer) must be integers >= 1: a zero-width layer builds (GRU weights of shape
    (0, 64)) and trains to nothing."""
    from multiprox.graph import NETWORKS
    from multiprox.graph.common import COMMON_DEFAULTS

    cls = NETWORKS.get(pc.network)
    if cls is None or pc.preset not in cls.PRESETS:
        return
    defaults = {**COMMON_DEFAULTS, **cls.PRESETS[pc.preset]}
    for k, v in pc.sizes.items():
        d = defaults.get(k)
        if isinstance(d, int) and not isinstance(d, bool):
            if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
                raise ConfigError(f"{p}.sizes.{k} must be an integer >= 1 (a width or count), got {_show(v)}")
            if v < 1:
                raise ConfigError(f"{p}.sizes.{k} must be an integer >= 1 (a width or count), got {_show(v)}")


@dataclass
class TrainConfig:
    # Paper defaults (P): lr 5e-5, gamma 0.99, GAE lambda 0.95, clip 0.07, 2 mini-batches,
    # 3 epochs, 1e7 environment steps, episode length 100.
    total_steps: int = 10_000_000  # environment (world) steps summed over worlds
    num_worlds: int = 16
    rollout_steps: int = 128  # steps per world per update
    lr: float = 5e-5
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.07
    epochs: int = 3
    minibatches: int = 2
    chunk_len: int = 16  # recurrent PPO sequence chunk length
    value_coef: float = 0.5
    clip_value_loss: bool = False  # PPO-style clipped value loss (off: clip is in reward units)
    entropy_coef: float = 0.0
    max_grad_norm: float = 0.5
    critic: str = "local"  # "local" | "centralised"
    value_norm: bool = False
    anneal_lr: bool = False
    # early stop of an update's epochs (SB3 / CleanRL style): before each gradient step, if that
    # minibatch's approximate KL to the rollout policy exceeds 1.5 x target_kl, the update stops
    # there. None: off (every epoch x minibatch step is taken).
    target_kl: float | None = None
    device: str = "cpu"  # "cpu" | "cuda" | "auto"
    # torch intra-op threads during the rollout (and evaluation). 1 by default: the policy works
    # on small matrices there, where OpenMP threads cost more than they give (measured: a 16x64
    # linear layer takes 13 us on one thread and up to 8 ms on two when the other core is busy,
    # e.g. with numba kernels). 0: leave torch's default.
    torch_threads: int = 1
    # torch threads during the PPO update: 1 by default, like the rollout. On a machine with
    # other work on it (a browser, a second run, a test suite) a multi-threaded OpenMP region
    # waits at every barrier for a thread the OS has descheduled: measured on 2 cores beside one
    # busy process, MultiSoc 3 robots ran updates of 15-33 s where a quiet one takes 1.5 s with
    # 2 update threads, and 1.1-1.2k env steps/s steadily with 1 (docs/benchmarks.md, "Threads").
    # 0 = every core this process may use (capped by OMP_NUM_THREADS / MULTIPROX_MAX_THREADS, as
    # Ray and `multiprox sweep --workers N` set them): faster on a machine kept free for the run
    # (paper preset on 2 free cores: 1.4x); -1 = the same as torch_threads.
    update_threads: int = 1
    # numba threads of the simulator and the reward kernels; 0 = every core this process may
    # use (as update_threads). 1 by default: on a shared machine a numba kernel waits for its
    # slowest thread (measured under load: the env ran 3.5-4.3x slower with 2 threads than 1).
    numba_threads: int = 1
    checkpoint_every: int = 10  # updates
    # model-only snapshots (weights, network, config: what load_policy / `multiprox eval` read)
    # every N updates, kept in RUN/snapshots/update_NNNNNN.pt, for evaluating a run along its
    # training (a learning curve on the shared episode set, a collapse's before and after).
    # 0: off. A runtime key (it does not change the computation: a resumed run may turn it on).
    snapshot_every: int = 0
    log_every: int = 1  # updates
    tensorboard: bool = True
    progress_bar: bool = True

    def validate(self, p: str) -> None:
        for k in (
            "total_steps",
            "num_worlds",
            "rollout_steps",
            "epochs",
            "minibatches",
            "chunk_len",
            "checkpoint_every",
            "log_every",
        ):
            v = getattr(self, k)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{p}.{k} must be an int >= 1, got {_show(v)}")
        if self.rollout_steps % self.chunk_len != 0:
            raise ConfigError(
                f"{p}.rollout_steps ({self.rollout_steps}) must be a multiple of "
                f"{p}.chunk_len ({self.chunk_len})"
            )
        _positive(self.lr, f"{p}.lr")
        for k in ("gamma", "gae_lambda"):
            v = getattr(self, k)
            if not (0.0 <= v <= 1.0):
                raise ConfigError(f"{p}.{k} must be in [0, 1], got {_show(v)}")
        _positive(self.clip, f"{p}.clip")
        _nonneg(self.value_coef, f"{p}.value_coef")
        _nonneg(self.entropy_coef, f"{p}.entropy_coef")
        _positive(self.max_grad_norm, f"{p}.max_grad_norm")
        if self.target_kl is not None:
            _positive(self.target_kl, f"{p}.target_kl")
        if self.critic not in ("local", "centralised"):
            raise ConfigError(f"{p}.critic must be 'local' or 'centralised', got {_show(self.critic)}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise ConfigError(f"{p}.device must be 'cpu', 'cuda' or 'auto', got {_show(self.device)}")
        if not isinstance(self.snapshot_every, int) or self.snapshot_every < 0:
            raise ConfigError(
                f"{p}.snapshot_every must be an int >= 0 (0: off), got {_show(self.snapshot_every)}"
            )
        if not isinstance(self.torch_threads, int) or self.torch_threads < 0:
            raise ConfigError(f"{p}.torch_threads must be an int >= 0")
        if not isinstance(self.update_threads, int) or self.update_threads < -1:
            raise ConfigError(
                f"{p}.update_threads must be an int >= -1 (0: all cores, -1: as "
                f"{p}.torch_threads), got {_show(self.update_threads)}"
            )
        if not isinstance(self.numba_threads, int) or self.numba_threads < 0:
            raise ConfigError(
                f"{p}.numba_threads must be an int >= 0 (0: all cores), got {_show(self.numba_threads)}"
            )


@dataclass
class EvalConfig:
    episodes: int = 100
    seed: int = 10_000  # the shared, fixed evaluation episode set
    deterministic: bool = True
    # TTC horizon (s): a step whose time to collision exceeds it counts as "no collision course"
    # (docs/metrics.md: pedestrians' interaction horizon, below ORCA's 5 s). None: keep every root.
    ttc_horizon: float | None = 3.0

    def validate(self, p: str) -> None:
        if not isinstance(self.episodes, int) or self.episodes < 1:
            raise ConfigError(f"{p}.episodes must be an int >= 1, got {_show(self.episodes)}")
        _seed(self.seed, f"{p}.seed")
        if self.ttc_horizon is not None:
            _positive(self.ttc_horizon, f"{p}.ttc_horizon")


@dataclass
class Config:
    seed: int = 0
    env: EnvConfig = field(default_factory=EnvConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def validate(self, p: str = "") -> "Config":
        _seed(self.seed, _join(p, "seed"))
        _validate_tree(self, p)
        # the proxemic cost map: (2 n + 1)^2 cells per robot, n = fov_range / resolution
        res, fov = self.reward.proxemic.resolution, self.env.sensing.fov_range
        key = _join(p, "reward.proxemic.resolution")
        if res > fov:
            raise ConfigError(f"{key} = {_show(res)} must be at most env.sensing.fov_range = {fov!r}")
        if fov / res > MAX_COSTMAP_HALF_CELLS:
            raise ConfigError(
                f"{key} = {_show(res)} is too fine for env.sensing.fov_range = {fov!r}: the cost "
                f"map would have {2 * round(fov / res) + 1} cells a side (at most "
                f"{2 * MAX_COSTMAP_HALF_CELLS + 1}); use >= {fov / MAX_COSTMAP_HALF_CELLS:.3g}"
            )
        return self

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(dataclasses.asdict(self))


#: Dotted keys whose values are kept whole by :func:`flat_config` (mappings that are one value).
_WHOLE_VALUES = ("policy.sizes", "reward.proxemic.zones")


def flat_config(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """A config dict (``Config.to_dict()``) as ``{dotted key: value}``; ``policy.sizes`` and the
    proxemic zones stay one value each."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, Mapping) and key not in _WHOLE_VALUES:
            out.update(flat_config(v, key))
        else:
            out[key] = v
    return out


#: The ``reward`` sections that parameterise one social term (``reward.proxemic`` ...): a term's
#: parameters, not a setting two runs of different terms must share.
TERM_SECTIONS = tuple(
    f"reward.{f.name}"
    for f in dataclasses.fields(RewardConfig)
    if f.default_factory is not dataclasses.MISSING
)


def _term_section(social: str) -> str | None:
    """The ``reward`` section the social term ``social`` reads (None for base)."""
    for t in TERM_SECTIONS:
        if social.startswith(t.split(".", 1)[1]):
            return t
    return None


def inactive_sections(cfg: Config) -> tuple[str, ...]:
    """Config sections that do not affect a run: the other social terms' parameters, the other
    scenario's geometry, and the social-force parameters of an ORCA crowd."""
    active = _term_section(cfg.reward.social)
    out = [t for t in TERM_SECTIONS if t != active]
    out += [f"env.{sc}" for sc in SCENARIOS if sc != cfg.env.scenario]
    if cfg.env.human_model == "orca":
        out.append("env.social_force")
    return tuple(out)


def training_settings(cfg: Config, shared: bool = False) -> dict[str, Any]:
    """What a trained policy was made with, as ``{dotted key: value}``: the whole config except
    the seed, ``eval.*``, :data:`RUNTIME_KEYS` and :func:`inactive_sections`. Two runs with equal
    settings are seeds of one model. ``shared=True`` also leaves out the social term
    (:func:`without_social_term`): what a run must share with the base run it is compared with."""
    skip = inactive_sections(cfg)
    out = {
        k: v
        for k, v in flat_config(cfg.to_dict()).items()
        if k != "seed"
        and not k.startswith("eval.")
        and k not in RUNTIME_KEYS
        and not k.startswith(tuple(t + "." for t in skip))
    }
    return without_social_term(out) if shared else out


def without_social_term(settings: Mapping[str, Any]) -> dict[str, Any]:
    """Flat settings without ``reward.social`` and every :data:`TERM_SECTIONS` parameter."""
    drop = tuple(t + "." for t in TERM_SECTIONS)
    return {k: v for k, v in settings.items() if k != "reward.social" and not k.startswith(drop)}


# --------------------------------------------------------------------------------------------
# Loading, overrides, saving
# --------------------------------------------------------------------------------------------

ConfigLike = Union[Config, str, os.PathLike, dict, None]


def load_config(source: ConfigLike = None, overrides: dict[str, Any] | list[str] | None = None) -> Config:
    """Build a validated :class:`Config` from a Config, a YAML path, a dict or None (defaults).

    ``overrides``: a dict of dotted keys (``{"env.num_humans": 5}``) or ``["key=value", ...]``
    strings (values parsed as YAML scalars).
    """
    if source is None:
        data: dict[str, Any] = {}
    elif isinstance(source, Config):
        data = source.to_dict()
    elif isinstance(source, dict):
        data = copy.deepcopy(source)
    else:
        path = Path(source)
        if not path.is_file():
            raise ConfigError(f"config file not found: {path}")
        data = load_yaml(path)
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"config file {path} must hold a mapping at the top level")
    data.pop("_meta", None)
    for key, value in parse_overrides(overrides).items():
        _set_dotted(data, key, value)
    cfg = _from_dict(Config, data, "")
    return cfg.validate()


class _UniqueKeyLoader(yaml.SafeLoader):
    """yaml's safe loader, except that a key given twice in one mapping is an error (PyYAML
    silently keeps the last value)."""


def _construct_unique_mapping(loader, node, deep=False):
    seen = {}
    for key_node, _ in node.value:
        if key_node.tag == "tag:yaml.org,2002:merge":  # "<<: *anchor" may be overridden
            continue
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, f"unhashable key {_show(key)}", key_node.start_mark
            ) from None
        if key in seen:
            path = ".".join(str(k) for k in _key_path(loader, node) + [key])
            raise _DuplicateKey(path, seen[key] + 1, key_node.start_mark.line + 1)
        seen[key] = key_node.start_mark.line
    return loader.construct_mapping(node, deep=deep)


def _key_path(loader, node) -> list:
    """The keys leading from the document root to mapping ``node``."""

    def walk(cur, path):
        if cur is node:
            return path
        if isinstance(cur, yaml.MappingNode):
            for k, v in cur.value:
                found = walk(v, path + [getattr(k, "value", "?")])
                if found is not None:
                    return found
        elif isinstance(cur, yaml.SequenceNode):
            for i, v in enumerate(cur.value):
                found = walk(v, path + [i])
                if found is not None:
                    return found
        return None

    root = getattr(loader, "_root_node", None)
    return (walk(root, []) if root is not None else None) or []


class _DuplicateKey(yaml.YAMLError):
    def __init__(self, path, first, second):
        super().__init__(path)
        self.path, self.first, self.second = path, first, second


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping)

# YAML 1.2 numbers that YAML 1.1 (PyYAML) reads as strings: an exponent without a dot or without
# a sign (3e-4, 1e7, 5E-1, 1.0e5, .5e3); a quoted '3e-4' stays a string
_UniqueKeyLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."),
)

#: The most nodes a YAML document may expand to, every alias counted as a copy of its anchor's
#: node (a config is a few hundred; "billion laughs" documents of nested aliases expand to
#: billions from a few hundred bytes).
MAX_YAML_NODES = 100_000


def _expanded_size(root) -> int:
    """The number of nodes of ``root`` with every alias expanded, counted without expanding
    (each distinct node once, memoised); stops counting past :data:`MAX_YAML_NODES`. A node
    that contains itself (a recursive alias) counts as too many."""
    size: dict[int, int] = {}
    on_path: set[int] = set()
    stack = [(root, False)]
    while stack:
        node, done = stack.pop()
        k = id(node)
        if done:
            on_path.discard(k)
            kids = _children(node)
            size[k] = min(1 + sum(size[id(c)] for c in kids), MAX_YAML_NODES + 1)
            continue
        if k in size:
            continue
        if k in on_path:
            return MAX_YAML_NODES + 1
        on_path.add(k)
        stack.append((node, True))
        for c in _children(node):
            if id(c) in on_path:
                return MAX_YAML_NODES + 1
            if id(c) not in size:
                stack.append((c, False))
    return size[id(root)]


def _children(node) -> list:
    if isinstance(node, yaml.MappingNode):
        return [x for kv in node.value for x in kv]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def yaml_load(text: str, source: str = "<string>"):
    """Parse YAML like ``yaml.safe_load``, refusing duplicate keys; errors are one-line
    :class:`ConfigError` naming ``source`` and the line."""
    loader = _UniqueKeyLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        if _expanded_size(node) > MAX_YAML_NODES:
            raise ConfigError(
                f"{source}: the YAML document expands to more than {MAX_YAML_NODES} values "
                "(nested or recursive aliases, &anchor / *alias); write the values out"
            )
        loader._root_node = node
        return loader.construct_document(node)
    except _DuplicateKey as e:
        raise ConfigError(
            f"duplicate key {e.path!r} in {source} (line {e.first} and line {e.second}); "
            "a mapping may hold each key once"
        ) from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{source}: invalid YAML: {_yaml_error_line(e)}") from None
    finally:
        loader.dispose()


def load_yaml(path: str | os.PathLike):
    """A YAML file through :func:`yaml_load` (unreadable or binary files are ConfigErrors too)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not a text (UTF-8) YAML file ({e.reason} at byte {e.start})") from None
    except OSError as e:
        raise ConfigError(f"cannot read {path}: {e.strerror or e}") from None
    return yaml_load(text, str(path))


def _yaml_error_line(e: yaml.YAMLError) -> str:
    mark = getattr(e, "problem_mark", None) or getattr(e, "context_mark", None)
    what = " ".join(str(x) for x in (getattr(e, "context", None), getattr(e, "problem", None)) if x)
    what = what or str(e)
    where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else ""
    return " ".join(what.split()) + where


def parse_overrides(overrides) -> dict[str, Any]:
    """A dict of dotted keys, or ``["key=value", ...]`` parsed with :func:`parse_scalar`."""
    if overrides is None:
        return {}
    if isinstance(overrides, dict):
        return dict(overrides)
    out = {}
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {_show(item)} must look like key=value")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_scalar(v, k.strip())
    return out


def parse_scalar(text: str, key: str = "value") -> Any:
    """A command-line value as YAML, except that numbers YAML 1.1 leaves as strings (``3e-4``,
    ``1e7``) become floats. YAML errors (e.g. a tag such as ``!!python/object``) are
    :class:`ConfigError` naming ``key``."""
    try:
        value = yaml_load(text, f"override {key}")
    except ConfigError as e:
        raise ConfigError(f"{e} (value {_show(text)})") from None
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def _set_dotted(data: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    node = data
    cls: Any = Config
    for i, part in enumerate(parts[:-1]):
        hints = get_type_hints(cls) if dataclasses.is_dataclass(cls) else {}
        if dataclasses.is_dataclass(cls) and part not in hints:
            raise ConfigError(f"unknown config key {'.'.join(parts[: i + 1])!r}")
        cls = hints.get(part, dict)
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"config key {'.'.join(parts[: i + 1])!r} is not a section")
    if dataclasses.is_dataclass(cls) and parts[-1] not in get_type_hints(cls):
        raise ConfigError(f"unknown config key {_show(key)}")
    node[parts[-1]] = value


def _from_dict(cls, data: Any, prefix: str):
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'} must be a mapping, got {type(data).__name__}")
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        k = sorted(unknown)[0]
        raise ConfigError(f"unknown config key {_show(_join(prefix, str(k)))} (known: {sorted(names)})")
    kwargs = {}
    for name in names:
        if name not in data:
            continue
        kwargs[name] = _coerce(hints[name], data[name], _join(prefix, name))
    return cls(**kwargs)


def _coerce(tp, value, key):
    origin = get_origin(tp)
    args = get_args(tp)
    if dataclasses.is_dataclass(tp):
        return _from_dict(tp, value, key)
    if origin is Union or (origin is not None and str(origin) == "<class 'types.UnionType'>"):
        if value is None and type(None) in args:
            return None
        inner = [a for a in args if a is not type(None)]
        return _coerce(inner[0], value, key)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key} must be true or false, got {_show(value)}")
        return value
    if tp is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer, got {_show(value)}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {_show(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be finite, got {_show(value)}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {_show(value)}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{key} must be a list of {len(args)} values, got {_show(value)}")
        return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be a mapping, got {_show(value)}")
        return copy.deepcopy(value)
    return value


def _validate_tree(obj, prefix: str) -> None:
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            sub = _join(prefix, f.name)
            if hasattr(v, "validate"):
                v.validate(sub)
            _validate_tree(v, sub)
            if hasattr(v, "validate_joint"):  # checks that need the sub-sections validated
                v.validate_joint(sub)


def _join(prefix: str, name: str) -> str:
    return f"{prefix}.{name}" if prefix else name


def _to_plain(x):
    if isinstance(x, dict):
        return {k: _to_plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_to_plain(v) for v in x]
    return x


def save_config(cfg: Config, path: str | os.PathLike) -> None:
    """Write the resolved config as YAML, atomically."""
    atomic_write_text(path, yaml.safe_dump(cfg.to_dict(), sort_keys=False))


def _positive(v, key):
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ConfigError(f"{key} must be > 0, got {_show(v)}")


def _nonneg(v, key):
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
        raise ConfigError(f"{key} must be >= 0, got {_show(v)}")


def _finite(v, key):
    if not (isinstance(v, (int, float)) and math.isfinite(v)):
        raise ConfigError(f"{key} must be a finite number, got {_show(v)}")


def _seed(v, key):
    # numpy's legacy global seed (np.random.seed) takes 0 <= seed < 2**32
    if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**32:
        raise ConfigError(f"{key} must be an int in [0, 2**32), got {_show(v)}")


def _range_pair(v, key):
    lo, hi = v
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ConfigError(f"{key} must be [lo, hi] with 0 < lo <= hi, got {_show(v)}")
