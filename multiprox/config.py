"""Typed, validated configuration.

Every YAML file in ``configs/`` (:data:`CONFIG_DIR`) maps one to one onto :class:`Config`, a
tree of pydantic models (:class:`Section`). Unknown keys and invalid values raise a one-line
:class:`ConfigError` naming the dotted key (``env.num_humans must be an int >= 0, got -1``): each
field's type coerces and range-checks its value, each section's :meth:`Section.check` checks
across its fields. Configs are never mutated at run time by the simulator (per-agent random
attributes live in the world state arrays, not here).
"""

from __future__ import annotations

import copy
import math
import os
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Optional, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, PlainValidator, ValidationError, model_validator

from multiprox.contract import (
    DEFAULT_ZONES,
    HEADING_SPEED_THRESHOLD,
    HUMAN_MODELS,
    OBS_BOUND,
    SCENARIOS,
    SOCIAL_TERM_NAMES,
    ConfigError,
)
from multiprox.env.scenarios import check_capacity
from multiprox.env.social_force import check_force_bound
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
# Field types: one coercion and the range rules of a value, each error one line naming the key
# --------------------------------------------------------------------------------------------


class _Bad(ValueError):
    """A bad value, its message a template of the dotted key (``{k}``) and the shown value
    (``{v}``), filled in once pydantic knows where the value sits. ``typed``: a wrong type or
    an unknown key, reported before any out-of-range value; ``child``: the unknown key below
    ``{k}``."""

    def __init__(self, msg: str, shown: str = "", typed: bool = False, child: Any = None):
        super().__init__(msg)
        self.msg, self.shown, self.typed, self.child = msg, shown, typed, child

    def say(self, key: str) -> str:
        if self.child is not None:
            key = _show(_join(key, str(self.child)))
        return self.msg.replace("{k}", key or "config").replace("{v}", self.shown)


def _wrong(v, what: str):
    raise _Bad(f"{{k}} {what}, got {{v}}", _show(v), typed=True)


def _bool(v):
    return v if isinstance(v, bool) else _wrong(v, "must be true or false")


def _int(v):
    if isinstance(v, float) and v.is_integer():
        v = int(v)
    return _wrong(v, "must be an integer") if isinstance(v, bool) or not isinstance(v, int) else v


def _float(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _wrong(v, "must be a number")
    v = float(v)
    return v if math.isfinite(v) else _wrong(v, "must be finite")


def _str(v):
    return v if isinstance(v, str) else _wrong(v, "must be a string")


def _pair(v):
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        _wrong(v, "must be a list of 2 values")
    out = []
    for i, x in enumerate(v):
        try:
            out.append(_float(x))
        except _Bad as e:
            raise _Bad(e.msg.replace("{k}", f"{{k}}[{i}]"), e.shown, typed=True) from None
    return tuple(out)


def _mapping(v):
    return copy.deepcopy(v) if isinstance(v, dict) else _wrong(v, "must be a mapping")


def _value(coerce, *rules, optional: bool = False):
    """A field's validator: ``coerce`` (None kept if ``optional``), then each ``(test, what)``
    rule (error ``KEY what, got VALUE``; ``what`` may be a whole template of ``{k}``, ``{v}``)."""

    def check(v):
        if optional and v is None:
            return None
        v = coerce(v)
        for test, what in rules:
            if not test(v):
                raise _Bad(what if "{k}" in what else f"{{k}} {what}, got {{v}}", _show(v))
        return v

    return PlainValidator(check)


_GT0 = (lambda v: v > 0, "must be > 0")
_GE0 = (lambda v: v >= 0, "must be >= 0")
_UNIT = (lambda v: 0.0 <= v <= 1.0, "must be in [0, 1]")

Bool = Annotated[bool, _value(_bool)]
Str = Annotated[str, _value(_str)]
Float = Annotated[float, _value(_float)]
Pos = Annotated[float, _value(_float, _GT0)]
NonNeg = Annotated[float, _value(_float, _GE0)]
Unit = Annotated[float, _value(_float, _UNIT)]
OptPos = Annotated[Optional[float], _value(_float, _GT0, optional=True)]
Pair = Annotated[
    tuple[float, float], _value(_pair, (lambda v: 0 < v[0] <= v[1], "must be [lo, hi] with 0 < lo <= hi"))
]
AnyMapping = Annotated[dict, _value(_mapping)]
Seed = Annotated[int, _value(_int, (lambda v: 0 <= v < 2**32, "must be an int in [0, 2**32)"))]


def _int_from(low: int, note: str = ""):
    return Annotated[int, _value(_int, (lambda v: v >= low, f"must be an int >= {low}{note}"))]


def _one_of(choices: tuple, what: str | None = None):
    return Annotated[str, _value(_str, (lambda v: v in choices, what or f"must be one of {choices}"))]


Int0, Int1 = _int_from(0), _int_from(1)


class Section(BaseModel):
    """A config section: a mapping of known keys only; values through their field types; checks
    across fields in :meth:`check` (run by :meth:`Config.validate` once every field is valid;
    building or parsing a section runs the field checks only)."""

    model_config = ConfigDict(protected_namespaces=())

    @classmethod
    def parse(cls, data: Any) -> "Section":
        """``data`` (a mapping) as this section, or a one-line :class:`ConfigError` naming the key
        (relative to the section); the checks across fields are :meth:`check`'s."""
        try:
            return cls.model_validate(data)
        except ValidationError as e:
            raise _config_error(e) from None

    @model_validator(mode="before")
    @classmethod
    def _known_keys(cls, data: Any) -> Any:
        if isinstance(data, cls):
            return data
        if not isinstance(data, dict):
            raise _Bad(f"{{k}} must be a mapping, got {type(data).__name__}", typed=True)
        unknown = set(data) - set(cls.model_fields)
        if unknown:
            known = sorted(cls.model_fields)
            raise _Bad(f"unknown config key {{k}} (known: {known})", typed=True, child=sorted(unknown)[0])
        return data

    def check(self, p: str) -> None:
        """Checks across this section's fields (``p``: its dotted key)."""

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(self.model_dump())


def sub_section(cls: type, name: str) -> type | None:
    """The section class of field ``name`` of section ``cls`` (None for a value)."""
    tp = cls.model_fields[name].annotation
    return tp if isinstance(tp, type) and issubclass(tp, Section) else None


def _section(factory):
    return Field(default_factory=factory)


def _config_error(e: ValidationError) -> ConfigError:
    """The one-line error of pydantic's first error (a wrong type or key before a wrong range)."""
    errors = e.errors()
    typed = [x for x in errors if getattr(x.get("ctx", {}).get("error"), "typed", False)]
    x = (typed or errors)[0]
    key = ".".join(str(part) for part in x["loc"])
    bad = x.get("ctx", {}).get("error")
    return ConfigError(bad.say(key) if isinstance(bad, _Bad) else f"{key or 'config'}: {x['msg']}")


def _check_tree(section: Section, p: str) -> None:
    for name in type(section).model_fields:
        sub = getattr(section, name)
        if isinstance(sub, Section):
            _check_tree(sub, _join(p, name))
    section.check(p)


# --------------------------------------------------------------------------------------------
# Environment
# --------------------------------------------------------------------------------------------


#: The longest ``random_goal_change.period`` (s): a year of simulated time, far beyond any episode,
#: and small enough that the period in steps (period / dt) is an exact integer.
MAX_GOAL_CHANGE_PERIOD = 3.15e7

_PERIOD_TOO_LONG = (
    lambda v: v <= MAX_GOAL_CHANGE_PERIOD,
    f"{{k}} = {{v}} s is too long: at most {MAX_GOAL_CHANGE_PERIOD:g} s (the period is counted in "
    "whole steps; use enabled: false to turn goal changes off)",
)


class RandomGoalChangeConfig(Section):
    # CrowdNav++'s random_goal_changing: every `period` seconds of simulated time (rounded to whole
    # steps) each human, with probability `probability`, takes a new goal drawn like its scenario
    # draws goals (docs/environment.md). Off by default.
    enabled: Bool = False
    probability: Unit = 0.5
    period: Annotated[float, _value(_float, _GT0, _PERIOD_TOO_LONG)] = 5.0


class HumanConfig(Section):
    radius: Pos = 0.3
    v_pref: Pos = 1.0
    # Per-human attribute randomisation (CrowdNav++): v_pref ~ U(v_pref_range), radius ~ U(radius_range)
    randomize_attributes: Bool = False
    v_pref_range: Pair = (0.5, 1.5)
    radius_range: Pair = (0.3, 0.5)
    # env.human_model = mixed: each human follows social force with this probability (drawn per
    # human at every reset from the world's generator), ORCA otherwise
    social_force_fraction: Unit = 0.5
    random_goal_change: RandomGoalChangeConfig = _section(RandomGoalChangeConfig)


class RobotConfig(Section):
    radius: Pos = 0.3
    v_pref: Pos = 1.0
    # Robots are invisible to the humans by default (the CrowdNav++ / MultiSoc setting), whatever
    # env.human_model; visible robots repel social-force humans and are ORCA agents to ORCA ones.
    visible_to_humans: Bool = False
    # Speed under which the heading is kept (holonomic robots: heading = last non-negligible velocity).
    heading_speed_threshold: NonNeg = HEADING_SPEED_THRESHOLD


class OrcaConfig(Section):
    neighbor_dist: Pos = 10.0
    max_neighbors: _int_from(-1, " (-1 = all)") = -1  # -1: all agents of the world
    time_horizon: Pos = 5.0
    time_horizon_obst: Pos = 5.0
    safety_space: NonNeg = 0.15  # ORCA radius = radius + radius_pad + safety_space
    radius_pad: NonNeg = 0.01


class SocialForceConfig(Section):
    """Social-force humans (docs/humans.md). A, B, KI: CrowdNav's / MultiSoc's ``config.sf``."""

    A: NonNeg = 2.0  # m/s^2, repulsion strength between agents
    B: Pos = 1.0  # m, repulsion range
    KI: Pos = 1.0  # 1/s, inverse relaxation time of the goal attraction
    wall_A: NonNeg = 2.0  # m/s^2, wall repulsion strength
    wall_B: Pos = 0.2  # m, wall repulsion range


class SensingConfig(Section):
    fov_range: Pos = 5.0  # m, surface distance
    # degrees, full aperture centred on the heading
    fov_angle: Annotated[
        float, _value(_float, (lambda v: 0.0 < v <= 360.0, "must be in (0, 360] degrees"))
    ] = 360.0
    robot_range: OptPos = None  # range for seeing other robots; None = fov_range


OBSERVATION_FRAMES = ("heading", "world", "goal")


class ObservationConfig(Section):
    # The frame of observations and actions (docs/environment.md): "heading" turns with the
    # robot's heading (last non-negligible velocity), "world" keeps world-aligned axes centred on
    # the robot (CrowdNav++), "goal" points its x axis at the goal, fixed per episode at reset.
    frame: _one_of(OBSERVATION_FRAMES) = "heading"


class CircleCrossingConfig(Section):
    circle_radius: Pos = 6.0 * math.sqrt(2.0)
    position_noise: NonNeg = 0.5  # humans' spawn/goal noise, U(-noise, noise) per axis (A: v_pref-scaled)
    robot_square: Pos = 6.0  # robot start and goal ~ U[-6, 6]^2
    min_start_goal: NonNeg = 8.0

    def check(self, p: str) -> None:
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


class CorridorConfig(Section):
    width: Pos = 8.5  # free width between the walls (x in [-w/2, w/2])
    length: Pos = 17.0  # walls span y in [-length/2, length/2]
    wall_thickness: Pos = 0.5
    band: Pos = 5.0  # depth of the start/goal bands at each end (inside the corridor)

    def check(self, p: str) -> None:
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


class EnvConfig(Section):
    scenario: _one_of(SCENARIOS) = "circle_crossing"
    # How humans move: orca (RVO2), social_force (CrowdNav / MultiSoc's model, docs/humans.md) or
    # mixed (each human drawn at reset, env.humans.social_force_fraction social force)
    human_model: _one_of(HUMAN_MODELS) = "orca"
    num_humans: Int0 = 15
    num_robots: Int1 = 1
    dt: Pos = 0.25
    time_limit: Int1 = 100  # robot steps per episode
    spawn_gap: NonNeg = 0.25  # spawns keep r_i + r_j + spawn_gap from each other
    # PettingZoo shell only: finished robots stay in ``agents`` until the episode ends (fixed agent
    # set, zero observations, reward 0; docs/environment.md "Agent life cycle").
    keep_finished: Bool = False
    humans: HumanConfig = _section(HumanConfig)
    robots: RobotConfig = _section(RobotConfig)
    orca: OrcaConfig = _section(OrcaConfig)
    social_force: SocialForceConfig = _section(SocialForceConfig)
    sensing: SensingConfig = _section(SensingConfig)
    observation: ObservationConfig = _section(ObservationConfig)
    circle_crossing: CircleCrossingConfig = _section(CircleCrossingConfig)
    corridor: CorridorConfig = _section(CorridorConfig)

    def check(self, p: str) -> None:
        """Checks across sub-sections, run after each of them passed its own checks."""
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


def check_costmap(resolution: float, fov_range: float, key: str = "reward.proxemic.resolution") -> None:
    """The proxemic cost map's resolution against the sensing range: at most the range, and at
    most :data:`MAX_COSTMAP_HALF_CELLS` cells from the centre to the edge."""
    res, fov = resolution, fov_range
    if res > fov:
        raise ConfigError(f"{key} = {_show(res)} must be at most env.sensing.fov_range = {fov!r}")
    if fov / res > MAX_COSTMAP_HALF_CELLS:
        raise ConfigError(
            f"{key} = {_show(res)} is too fine for env.sensing.fov_range = {fov!r}: the cost "
            f"map would have {2 * round(fov / res) + 1} cells a side (at most "
            f"{2 * MAX_COSTMAP_HALF_CELLS + 1}); use >= {fov / MAX_COSTMAP_HALF_CELLS:.3g}"
        )


def _zones(zones):
    zones = _mapping(zones)
    if not zones:
        raise _Bad("{k} must hold at least one zone")
    for name, z in zones.items():
        if not (isinstance(z, (list, tuple)) and len(z) == 3):
            raise _Bad(f"{{k}}.{name} must be [mu, sigma, A], got {{v}}", _show(z))
        for v, what in zip(z, ("mu", "sigma", "A")):
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise _Bad(f"{{k}}.{name}[{what}] must be a number, got {{v}}", _show(v))
        for v, what, (test, text) in zip(z, ("mu", "sigma", "A"), (_GE0, _GT0, _GE0)):
            if not (math.isfinite(v) and test(v)):
                raise _Bad(f"{{k}}.{name}[{what}] {text}, got {{v}}", _show(v))
    return zones


class ProxemicConfig(Section):
    """R_p's parameters (the sensing range and aperture are ``env.sensing``'s); what
    :meth:`multiprox.reward.proxemic.ProxemicParams.from_config` builds the kernel's from."""

    lam: NonNeg = 15.0
    resolution: Pos = 0.1
    kernel_sigma: OptPos = None  # None: fov_range / 1.5
    zones: Annotated[dict, PlainValidator(_zones)] = Field(
        default_factory=lambda: {k: list(v) for k, v in DEFAULT_ZONES.items()}
    )
    aniso_speed_threshold: NonNeg = 0.05
    # proxemic_anisotropic: the front stretch f = 1 + aniso_front_gain |v| of a moving human
    aniso_front_gain: NonNeg = 1.0
    # C_{t-1} of r = -lam (C_t - C_{t-1}): "state" (the previous state, the default), "pose" (the
    # robot's previous pose on this step's humans) or "shaping" (exact potential-based shaping,
    # r = -lam (gamma C_t - C_{t-1}), gamma = train.gamma, Phi(terminal) = 0); docs/rewards.md
    difference: _one_of(("state", "pose", "shaping"), "must be 'state', 'pose' or 'shaping'") = "state"


class DistanceRewardConfig(Section):
    d_disc: NonNeg = 0.25
    k_d: NonNeg = 2.5


class VelocityRewardConfig(Section):
    d_p: Pos = 1.2
    k_v: NonNeg = 0.5


class RewardConfig(Section):
    social: _one_of(SOCIAL_TERM_NAMES) = "base"
    collision: Float = -10.0
    success: Float = 10.0
    potential_weight: Float = 1.0
    proxemic: ProxemicConfig = _section(ProxemicConfig)
    distance: DistanceRewardConfig = _section(DistanceRewardConfig)
    velocity: VelocityRewardConfig = _section(VelocityRewardConfig)


# --------------------------------------------------------------------------------------------
# Policy, training, evaluation
# --------------------------------------------------------------------------------------------

NETWORKS = ("attngraph", "multisoc")


def _sizes(sizes):
    sizes = _mapping(sizes)
    for k, v in sizes.items():  # the network checks the keys and their consistency
        if not isinstance(v, (bool, int, float)) or (isinstance(v, float) and not math.isfinite(v)):
            raise _Bad(f"{{k}}.{_show(k)} must be a finite number or true/false, got {{v}}", _show(v))
    return sizes


class PolicyConfig(Section):
    network: _one_of(NETWORKS) = "attngraph"
    preset: _one_of(("small", "paper"), "must be 'small' or 'paper'") = "small"
    # size overrides passed to the network
    sizes: Annotated[dict, PlainValidator(_sizes)] = Field(default_factory=dict)
    log_std_init: Float = -0.5

    def check(self, p: str) -> None:
        """The ``policy.sizes`` overrides of widths, depths and head counts (keys whose preset
        value is an integer) must be integers >= 1: a zero-width layer builds (GRU weights of
        shape (0, 64)) and trains to nothing."""
        if not self.sizes:
            return
        from multiprox.graph import NETWORKS  # (torch: imported when sizes are overridden)
        from multiprox.graph.common import COMMON_DEFAULTS

        cls = NETWORKS.get(self.network)
        if cls is None or self.preset not in cls.PRESETS:
            return
        defaults = {**COMMON_DEFAULTS, **cls.PRESETS[self.preset]}
        for k, v in self.sizes.items():
            d = defaults.get(k)
            if isinstance(d, int) and not isinstance(d, bool):
                count = not isinstance(v, bool) and (
                    isinstance(v, int) or (isinstance(v, float) and v.is_integer())
                )
                if not count or v < 1:
                    raise ConfigError(
                        f"{p}.sizes.{k} must be an integer >= 1 (a width or count), got {_show(v)}"
                    )


class TrainConfig(Section):
    # Paper defaults (P): lr 5e-5, gamma 0.99, GAE lambda 0.95, clip 0.07, 2 mini-batches,
    # 3 epochs, 1e7 environment steps, episode length 100.
    total_steps: Int1 = 10_000_000  # environment (world) steps summed over worlds
    num_worlds: Int1 = 16
    rollout_steps: Int1 = 128  # steps per world per update
    lr: Pos = 5e-5
    gamma: Unit = 0.99
    gae_lambda: Unit = 0.95
    clip: Pos = 0.07
    epochs: Int1 = 3
    minibatches: Int1 = 2
    chunk_len: Int1 = 16  # recurrent PPO sequence chunk length
    value_coef: NonNeg = 0.5
    clip_value_loss: Bool = False  # PPO-style clipped value loss (off: clip is in reward units)
    entropy_coef: NonNeg = 0.0
    max_grad_norm: Pos = 0.5
    critic: _one_of(("local", "centralised"), "must be 'local' or 'centralised'") = "local"
    value_norm: Bool = False
    anneal_lr: Bool = False
    # early stop of an update's epochs (SB3 / CleanRL style): before each gradient step, if that
    # minibatch's approximate KL to the rollout policy exceeds 1.5 x target_kl, the update stops
    # there. None: off (every epoch x minibatch step is taken).
    target_kl: OptPos = None
    device: _one_of(("cpu", "cuda", "auto"), "must be 'cpu', 'cuda' or 'auto'") = "cpu"
    # torch intra-op threads during the rollout (and evaluation). 1 by default: the policy works
    # on small matrices there, where OpenMP threads cost more than they give (measured: a 16x64
    # linear layer takes 13 us on one thread and up to 8 ms on two when the other core is busy,
    # e.g. with numba kernels). 0: leave torch's default.
    torch_threads: Int0 = 1
    # torch threads during the PPO update: 1 by default, like the rollout. On a machine with
    # other work on it (a browser, a second run, a test suite) a multi-threaded OpenMP region
    # waits at every barrier for a thread the OS has descheduled: measured on 2 cores beside one
    # busy process, MultiSoc 3 robots ran updates of 15-33 s where a quiet one takes 1.5 s with
    # 2 update threads, and 1.1-1.2k env steps/s steadily with 1 (docs/benchmarks.md, "Threads").
    # 0 = every core this process may use (capped by OMP_NUM_THREADS / MULTIPROX_MAX_THREADS, as
    # Ray and `multiprox sweep --workers N` set them): faster on a machine kept free for the run
    # (paper preset on 2 free cores: 1.4x); -1 = the same as torch_threads.
    update_threads: _int_from(-1, " (0: all cores, -1: as train.torch_threads)") = 1
    # numba threads of the simulator and the reward kernels; 0 = every core this process may
    # use (as update_threads). 1 by default: on a shared machine a numba kernel waits for its
    # slowest thread (measured under load: the env ran 3.5-4.3x slower with 2 threads than 1).
    numba_threads: _int_from(0, " (0: all cores)") = 1
    checkpoint_every: Int1 = 10  # updates
    # model-only snapshots (weights, network, config: what load_policy / `multiprox eval` read)
    # every N updates, kept in RUN/snapshots/update_NNNNNN.pt, for evaluating a run along its
    # training (a learning curve on the shared episode set, a collapse's before and after).
    # 0: off. A runtime key (it does not change the computation: a resumed run may turn it on).
    snapshot_every: _int_from(0, " (0: off)") = 0
    log_every: Int1 = 1  # updates
    tensorboard: Bool = True
    progress_bar: Bool = True

    def check(self, p: str) -> None:
        if self.rollout_steps % self.chunk_len != 0:
            raise ConfigError(
                f"{p}.rollout_steps ({self.rollout_steps}) must be a multiple of "
                f"{p}.chunk_len ({self.chunk_len})"
            )


class EvalConfig(Section):
    episodes: Int1 = 100
    seed: Seed = 10_000  # the shared, fixed evaluation episode set
    deterministic: Bool = True
    # TTC horizon (s): a step whose time to collision exceeds it counts as "no collision course"
    # (docs/metrics.md: pedestrians' interaction horizon, below ORCA's 5 s). None: keep every root.
    ttc_horizon: OptPos = 3.0


class Config(Section):
    seed: Seed = 0
    env: EnvConfig = _section(EnvConfig)
    reward: RewardConfig = _section(RewardConfig)
    policy: PolicyConfig = _section(PolicyConfig)
    train: TrainConfig = _section(TrainConfig)
    eval: EvalConfig = _section(EvalConfig)

    def check(self, p: str) -> None:
        check_costmap(
            self.reward.proxemic.resolution,
            self.env.sensing.fov_range,
            _join(p, "reward.proxemic.resolution"),
        )

    def validate(self, p: str = "") -> "Config":
        """Every check across fields (:meth:`Section.check`), children before their section."""
        _check_tree(self, p)
        return self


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
TERM_SECTIONS = tuple(f"reward.{n}" for n in RewardConfig.model_fields if sub_section(RewardConfig, n))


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
    return Config.parse(data).validate()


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
    cls: type | None = Config
    for i, part in enumerate(parts[:-1]):
        if cls is not None and part not in cls.model_fields:
            raise ConfigError(f"unknown config key {'.'.join(parts[: i + 1])!r}")
        cls = sub_section(cls, part) if cls is not None else None
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ConfigError(f"config key {'.'.join(parts[: i + 1])!r} is not a section")
    if cls is not None and parts[-1] not in cls.model_fields:
        raise ConfigError(f"unknown config key {_show(key)}")
    node[parts[-1]] = value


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
