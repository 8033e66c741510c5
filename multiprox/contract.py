"""The contracts shared by the simulator, the rewards, the networks and the evaluation, defined
once: the observation layout, the names of scenarios and social terms, outcome codes, and the
constants more than one module reads. A leaf module (it imports nothing from multiprox), so every
layer can depend on it.

Observation layout (identical spaces for every robot, so one shared policy serves all):

* ``ego`` (EGO_DIM = 12): ``EGO_FIELDS`` -- the paper's w_t = [p, v, g, theta, rho] with the goal
  offset and the velocity also given in the observation frame (suffix ``_r``);
* ``humans`` (H, HUMAN_DIM = 2): detected humans' centre positions in the observation frame, 0
  where not detected; ``human_mask`` (H,) bool;
* ``robots`` (R = K-1, ROBOT_DIM = 4): the other robots' ``[x, y, vx, vy]`` in the ego frame,
  0 where not seen; ``robot_mask`` (R,) bool.

The flat vector of the PettingZoo / Gymnasium shells is ``ego | humans | human_mask | robots |
robot_mask`` (:func:`flat_obs_dim` features).
"""

from __future__ import annotations

from enum import IntEnum

EGO_FIELDS = (
    "px",
    "py",
    "gx",
    "gy",
    "gx_r",
    "gy_r",
    "vx_r",
    "vy_r",
    "cos_theta",
    "sin_theta",
    "radius",
    "v_pref",
)
EGO_DIM = len(EGO_FIELDS)
EGO_INDEX = {name: i for i, name in enumerate(EGO_FIELDS)}
EGO_PX, EGO_PY = EGO_INDEX["px"], EGO_INDEX["py"]  # world position
EGO_GX, EGO_GY = EGO_INDEX["gx"], EGO_INDEX["gy"]  # world goal
EGO_GXR, EGO_GYR = EGO_INDEX["gx_r"], EGO_INDEX["gy_r"]  # goal offset, observation frame
EGO_VXR, EGO_VYR = EGO_INDEX["vx_r"], EGO_INDEX["vy_r"]  # velocity, observation frame
EGO_COS, EGO_SIN = EGO_INDEX["cos_theta"], EGO_INDEX["sin_theta"]  # frame angle
EGO_RADIUS, EGO_VPREF = EGO_INDEX["radius"], EGO_INDEX["v_pref"]
HUMAN_DIM = 2  # observation-frame position
ROBOT_DIM = 4  # observation-frame position and velocity
OBS_KEYS = ("ego", "humans", "human_mask", "robots", "robot_mask")
# Bound of the flat observation spaces (m, m/s): far beyond anything an episode can reach.
OBS_BOUND = 1.0e3


def flat_obs_dim(num_humans: int, num_other_robots: int) -> int:
    """Features of the flat observation vector."""
    return EGO_DIM + (HUMAN_DIM + 1) * num_humans + (ROBOT_DIM + 1) * num_other_robots


SCENARIOS = ("circle_crossing", "corridor")
HUMAN_MODELS = ("orca", "social_force", "mixed")
SOCIAL_TERM_NAMES = ("base", "distance", "velocity", "proxemic", "proxemic_anisotropic")

# Speed (m/s) under which a holonomic robot keeps its heading (and plots draw no heading arrow).
HEADING_SPEED_THRESHOLD = 0.05

# The proxemic zones of the paper (Table "proxemic parameters"): name -> (mu m, sigma m, A).
DEFAULT_ZONES = {
    "intimate": (0.00, 0.20, 0.50),
    "personal": (0.45, 0.30, 0.30),
    "social": (1.00, 0.50, 0.15),
    "public": (2.60, 0.90, 0.05),
}


# Evaluation metrics, one spelling (the keys of :func:`multiprox.eval.metrics.aggregate`): the
# outcome rates, then the per-episode values (means over the successful episodes). Table columns
# and file names spell the dotted ones without the dot (:data:`METRIC_FILE_NAMES`: the CSV columns
# of the paper's Table I, ``SC045``); display names are in :data:`METRIC_DISPLAY`.
RATE_METRICS = ("SR", "CR", "TO")
VALUE_METRICS = ("TL", "TT", "MD", "SC_0.25", "SC_0.45", "SC_0.45_front", "SC_0.45_back", "TTC", "JE")
AGGREGATE_METRICS = RATE_METRICS + VALUE_METRICS
METRIC_FILE_NAMES = {
    "SC_0.25": "SC025",
    "SC_0.45": "SC045",
    "SC_0.45_front": "SC045_front",
    "SC_0.45_back": "SC045_back",
}
#: metric -> (Markdown, LaTeX) column head, where it is not the metric's name
METRIC_DISPLAY = {
    "SC_0.25": ("SC0.25", "SC$_{0.25}$"),
    "SC_0.45": ("SC0.45", "SC$_{0.45}$"),
    "SC_0.45_front": ("SC0.45 F", "SC$^{F}_{0.45}$"),
    "SC_0.45_back": ("SC0.45 B", "SC$^{B}_{0.45}$"),
}
#: the metrics of the paper's Table I, in order, and the two shown only when a row has them
TABLE_METRICS = ("SR", "CR", "TO", "TL", "TT", "MD", "SC_0.25", "SC_0.45", "TTC", "JE")
OPTIONAL_TABLE_METRICS = ("SC_0.45_front", "SC_0.45_back")
#: with several robots (per robot-episode): the collision rate split by what was hit, and the
#: minimum surface distance to the other robots (mean over successful episodes); recorded only
#: when a world has more than one robot, shown in the multi-robot table (not in Table I)
MULTI_ROBOT_METRICS = ("CR_human", "CR_robot", "CR_wall", "MD_robot")
#: the metrics a one-line summary shows (the sweep's progress lines, the zoo table)
HEADLINE_METRICS = ("SR", "MD", "SC_0.45")
#: the default metrics of snapshot curves, of experiment curves, and a zoo entry's evaluation
SNAPSHOT_METRICS = ("SR", "CR", "TO", "MD", "SC_0.45")
CURVE_METRICS = ("SR", "MD", "SC_0.45", "TTC")
ZOO_METRICS = ("SR", "CR", "TO", "TT", "MD", "SC_0.45", "TTC", "JE")


def metric_file_name(metric: str) -> str:
    """The table-column / file-name spelling of a metric (``SC_0.45`` -> ``SC045``)."""
    return METRIC_FILE_NAMES.get(metric, metric)


def metric_key(name: str) -> str:
    """A metric given in either spelling, as its key (``SC045`` -> ``SC_0.45``)."""
    for key, file_name in METRIC_FILE_NAMES.items():
        if name == file_name:
            return key
    return name


class ConfigError(ValueError):
    """A configuration key is unknown or its value is invalid (re-exported by
    :mod:`multiprox.config`; here so that modules below the config, e.g. the scenarios' capacity
    check, raise it without importing the config)."""


class Outcome(IntEnum):
    """How a robot's episode ended (``StepResult.outcome``, ``infos["outcome"]``)."""

    NONE = 0  # still running (or finished in an earlier step)
    SUCCESS = 1  # reached its goal
    COLLISION = 2  # hit a human, another robot or a wall (wins over success in the same step)
    TIMEOUT = 3  # still running at the time limit


OUTCOME_NAMES = {int(o): o.name.lower() for o in Outcome if o is not Outcome.NONE}


class Hit(IntEnum):
    """What a colliding robot hit (``StepResult.hit``); when several, the first of human, robot,
    wall."""

    NONE = 0
    HUMAN = 1
    ROBOT = 2
    WALL = 3


HIT_NAMES = {int(h): h.name.lower() for h in Hit if h is not Hit.NONE}


def run_group(run_name: str) -> str:
    """The group of a run folder name: the name without its trailing ``-s<seed>`` (the seeds of
    one configuration, which curves and tables average over)."""
    import re

    return re.sub(r"-s\d+$", "", run_name)
