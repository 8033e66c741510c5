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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Union, get_args, get_origin, get_type_hints

import yaml


class ConfigError(ValueError):
    """A configuration key is unknown or its value is invalid."""


CONFIG_DIR = Path(__file__).resolve().parent / "configs"
"""The shipped configs (scenarios, quick start, the paper's runs, experiments). They live in
the package, so a regular (non-editable) install has them; a checkout's top-level
``configs/`` is a link to this folder."""


# --------------------------------------------------------------------------------------------
# Environment
# --------------------------------------------------------------------------------------------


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
            raise ConfigError(f"{p}.probability must be in [0, 1], got {self.probability!r}")
        _positive(self.period, f"{p}.period")


@dataclass
class HumanConfig:
    radius: float = 0.3
    v_pref: float = 1.0
    # Per-human attribute randomisation (CrowdNav++): v_pref ~ U(v_pref_range), radius ~ U(radius_range)
    randomize_attributes: bool = False
    v_pref_range: tuple[float, float] = (0.5, 1.5)
    radius_range: tuple[float, float] = (0.3, 0.5)
    random_goal_change: RandomGoalChangeConfig = field(default_factory=RandomGoalChangeConfig)

    def validate(self, p: str) -> None:
        _positive(self.radius, f"{p}.radius")
        _positive(self.v_pref, f"{p}.v_pref")
        _range_pair(self.v_pref_range, f"{p}.v_pref_range")
        _range_pair(self.radius_range, f"{p}.radius_range")


@dataclass
class RobotConfig:
    radius: float = 0.3
    v_pref: float = 1.0
    # Robots are invisible to the ORCA humans by default (the CrowdNav++ / MultiSoc setting).
    visible_to_humans: bool = False
    # Speed under which the heading is kept (holonomic robots: heading = last non-negligible velocity).
    heading_speed_threshold: float = 0.05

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
            raise ConfigError(f"{p}.max_neighbors must be an int >= -1 (-1 = all), got {self.max_neighbors!r}")
        _positive(self.time_horizon, f"{p}.time_horizon")
        _positive(self.time_horizon_obst, f"{p}.time_horizon_obst")
        _nonneg(self.safety_space, f"{p}.safety_space")
        _nonneg(self.radius_pad, f"{p}.radius_pad")


@dataclass
class SensingConfig:
    fov_range: float = 5.0  # m, surface distance
    fov_angle: float = 360.0  # degrees, full aperture centred on the heading
    robot_range: float | None = None  # range for seeing other robots; None = fov_range

    def validate(self, p: str) -> None:
        _positive(self.fov_range, f"{p}.fov_range")
        if not (0.0 < self.fov_angle <= 360.0):
            raise ConfigError(f"{p}.fov_angle must be in (0, 360] degrees, got {self.fov_angle!r}")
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
            raise ConfigError(f"{p}.frame must be one of {OBSERVATION_FRAMES}, got {self.frame!r}")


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
        if self.min_start_goal >= 2.0 * math.sqrt(2.0) * self.robot_square:
            raise ConfigError(f"{p}.min_start_goal is unreachable inside robot_square")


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


@dataclass
class EnvConfig:
    scenario: str = "circle_crossing"
    num_humans: int = 15
    num_robots: int = 1
    dt: float = 0.25
    time_limit: int = 100  # robot steps per episode
    spawn_gap: float = 0.25  # spawns keep r_i + r_j + spawn_gap from each other
    humans: HumanConfig = field(default_factory=HumanConfig)
    robots: RobotConfig = field(default_factory=RobotConfig)
    orca: OrcaConfig = field(default_factory=OrcaConfig)
    sensing: SensingConfig = field(default_factory=SensingConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    circle_crossing: CircleCrossingConfig = field(default_factory=CircleCrossingConfig)
    corridor: CorridorConfig = field(default_factory=CorridorConfig)

    def validate(self, p: str) -> None:
        if self.scenario not in SCENARIOS:
            raise ConfigError(f"{p}.scenario must be one of {SCENARIOS}, got {self.scenario!r}")
        if not isinstance(self.num_humans, int) or self.num_humans < 0:
            raise ConfigError(f"{p}.num_humans must be an int >= 0, got {self.num_humans!r}")
        if not isinstance(self.num_robots, int) or self.num_robots < 1:
            raise ConfigError(f"{p}.num_robots must be an int >= 1, got {self.num_robots!r}")
        _positive(self.dt, f"{p}.dt")
        if not isinstance(self.time_limit, int) or self.time_limit < 1:
            raise ConfigError(f"{p}.time_limit must be an int >= 1, got {self.time_limit!r}")
        _nonneg(self.spawn_gap, f"{p}.spawn_gap")


SCENARIOS = ("circle_crossing", "corridor")

# --------------------------------------------------------------------------------------------
# Rewards
# --------------------------------------------------------------------------------------------

DEFAULT_ZONES = {
    # name: [mu (m), sigma (m), A]  (paper, Table "proxemic parameters")
    "intimate": [0.00, 0.20, 0.50],
    "personal": [0.45, 0.30, 0.30],
    "social": [1.00, 0.50, 0.15],
    "public": [2.60, 0.90, 0.05],
}


@dataclass
class ProxemicConfig:
    lam: float = 15.0
    resolution: float = 0.1
    kernel_sigma: float | None = None  # None: fov_range / 1.5
    zones: dict[str, list[float]] = field(default_factory=lambda: copy.deepcopy(DEFAULT_ZONES))
    aniso_speed_threshold: float = 0.05

    def validate(self, p: str) -> None:
        _nonneg(self.lam, f"{p}.lam")
        _positive(self.resolution, f"{p}.resolution")
        if self.kernel_sigma is not None:
            _positive(self.kernel_sigma, f"{p}.kernel_sigma")
        if not self.zones:
            raise ConfigError(f"{p}.zones must hold at least one zone")
        for name, z in self.zones.items():
            if not (isinstance(z, (list, tuple)) and len(z) == 3):
                raise ConfigError(f"{p}.zones.{name} must be [mu, sigma, A], got {z!r}")
            _nonneg(float(z[0]), f"{p}.zones.{name}[mu]")
            _positive(float(z[1]), f"{p}.zones.{name}[sigma]")
            _nonneg(float(z[2]), f"{p}.zones.{name}[A]")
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


SOCIAL_TERM_NAMES = ("base", "distance", "velocity", "proxemic", "proxemic_anisotropic")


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
            raise ConfigError(f"{p}.social must be one of {SOCIAL_TERM_NAMES}, got {self.social!r}")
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
            raise ConfigError(f"{p}.network must be one of {NETWORKS}, got {self.network!r}")
        if self.preset not in ("small", "paper"):
            raise ConfigError(f"{p}.preset must be 'small' or 'paper', got {self.preset!r}")
        _finite(self.log_std_init, f"{p}.log_std_init")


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
    device: str = "cpu"  # "cpu" | "cuda" | "auto"
    # torch intra-op threads. 1 by default: the policy networks work on small matrices, where
    # OpenMP threads cost more than they give (measured: a 16x64 linear layer takes 13 us on one
    # thread and up to 8 ms on two when the other core is busy, e.g. with numba kernels).
    # 0: leave torch's default.
    torch_threads: int = 1
    checkpoint_every: int = 10  # updates
    log_every: int = 1  # updates
    tensorboard: bool = True
    progress_bar: bool = True

    def validate(self, p: str) -> None:
        for k in ("total_steps", "num_worlds", "rollout_steps", "epochs", "minibatches", "chunk_len",
                  "checkpoint_every", "log_every"):
            v = getattr(self, k)
            if not isinstance(v, int) or v < 1:
                raise ConfigError(f"{p}.{k} must be an int >= 1, got {v!r}")
        if self.rollout_steps % self.chunk_len != 0:
            raise ConfigError(f"{p}.rollout_steps ({self.rollout_steps}) must be a multiple of "
                              f"{p}.chunk_len ({self.chunk_len})")
        _positive(self.lr, f"{p}.lr")
        for k in ("gamma", "gae_lambda"):
            v = getattr(self, k)
            if not (0.0 <= v <= 1.0):
                raise ConfigError(f"{p}.{k} must be in [0, 1], got {v!r}")
        _positive(self.clip, f"{p}.clip")
        _nonneg(self.value_coef, f"{p}.value_coef")
        _nonneg(self.entropy_coef, f"{p}.entropy_coef")
        _positive(self.max_grad_norm, f"{p}.max_grad_norm")
        if self.critic not in ("local", "centralised"):
            raise ConfigError(f"{p}.critic must be 'local' or 'centralised', got {self.critic!r}")
        if self.device not in ("cpu", "cuda", "auto"):
            raise ConfigError(f"{p}.device must be 'cpu', 'cuda' or 'auto', got {self.device!r}")
        if not isinstance(self.torch_threads, int) or self.torch_threads < 0:
            raise ConfigError(f"{p}.torch_threads must be an int >= 0")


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
            raise ConfigError(f"{p}.episodes must be an int >= 1, got {self.episodes!r}")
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
        if not isinstance(self.seed, int):
            raise ConfigError(f"seed must be an int, got {self.seed!r}")
        _validate_tree(self, p)
        return self

    def to_dict(self) -> dict[str, Any]:
        return _to_plain(dataclasses.asdict(self))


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
        with open(path) as f:
            data = yaml.safe_load(f) or {}
        if not isinstance(data, dict):
            raise ConfigError(f"config file {path} must hold a mapping at the top level")
    data.pop("_meta", None)
    for key, value in parse_overrides(overrides).items():
        _set_dotted(data, key, value)
    cfg = _from_dict(Config, data, "")
    return cfg.validate()


def parse_overrides(overrides) -> dict[str, Any]:
    """A dict of dotted keys, or ``["key=value", ...]`` parsed with :func:`parse_scalar`."""
    if overrides is None:
        return {}
    if isinstance(overrides, dict):
        return dict(overrides)
    out = {}
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like key=value")
        k, v = item.split("=", 1)
        out[k.strip()] = parse_scalar(v)
    return out


def parse_scalar(text: str) -> Any:
    """A command-line value as YAML, except that numbers YAML 1.1 leaves as strings (``3e-4``,
    ``1e7``) become floats."""
    value = yaml.safe_load(text)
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
        raise ConfigError(f"unknown config key {key!r}")
    node[parts[-1]] = value


def _from_dict(cls, data: Any, prefix: str):
    if not isinstance(data, dict):
        raise ConfigError(f"{prefix or 'config'} must be a mapping, got {type(data).__name__}")
    hints = get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(data) - names
    if unknown:
        k = sorted(unknown)[0]
        raise ConfigError(f"unknown config key {_join(prefix, k)!r} (known: {sorted(names)})")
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
            raise ConfigError(f"{key} must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key} must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key} must be a number, got {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise ConfigError(f"{key} must be finite, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key} must be a string, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, (list, tuple)) or len(value) != len(args):
            raise ConfigError(f"{key} must be a list of {len(args)} values, got {value!r}")
        return tuple(_coerce(a, v, f"{key}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{key} must be a mapping, got {value!r}")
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
    from multiprox.utils import atomic_write_text

    atomic_write_text(path, yaml.safe_dump(cfg.to_dict(), sort_keys=False))


def _positive(v, key):
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ConfigError(f"{key} must be > 0, got {v!r}")


def _nonneg(v, key):
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
        raise ConfigError(f"{key} must be >= 0, got {v!r}")


def _finite(v, key):
    if not (isinstance(v, (int, float)) and math.isfinite(v)):
        raise ConfigError(f"{key} must be a finite number, got {v!r}")


def _range_pair(v, key):
    lo, hi = v
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ConfigError(f"{key} must be [lo, hi] with 0 < lo <= hi, got {v!r}")
