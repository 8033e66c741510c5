"""Registry of the social reward terms r_soc (eqs. 1-6, docs/rewards.md): base, distance, velocity,
proxemic, proxemic_anisotropic.

Interface (the world calls exactly this)::

    term = make_social_term(name, params, **options)  # params: the term's dataclass, or None
    carry = term.init(inputs)                # (M, *term.carry_shape) float64 state at reset
    r, carry = term(inputs, carry)           # reward (M,) and the new carry
    r_end = term.terminal_reward(carry)      # (M,) reward of a terminating step (if pays_terminal)

``options`` are the term's keyword options (``difference`` and ``gamma`` for the proxemic
terms; none for the others).

Terms are pure: no hidden state, the carry is the only memory and is returned, never
mutated.  For ``proxemic``/``proxemic_anisotropic`` the carry is C_{t-1} (C_0 from
``init``) and ``r = -lam * (C_t - C_{t-1})`` (eq. 5); for the other terms it is zeros.
The carry of a row is a float64 array of shape ``term.carry_shape`` (``()`` for every term but
the ``pose`` reading of R_p, whose carry is ``[C_t, x, y, heading]``, shape ``(4,)``).

The three readings of R_p's difference (``difference``, config ``reward.proxemic.difference``;
docs/rewards.md derives what each does to the discounted return):

* ``state`` (default, eq. 5 as implemented since the start): ``r = -lam (C_t - C_{t-1})`` with
  ``C_{t-1}`` the cost of the previous state (previous pose, previous humans).
* ``pose``: ``r = -lam (C(pose_t, H_t) - C(pose_{t-1}, H_t))``: the humans of this step seen
  from the robot's previous pose (previous position *and* heading, with the detection rule --
  range on the surface distance, aperture on the bearing -- applied from that pose, as the world
  applies it: :func:`fov_mask`).  Only the robot's own motion changes the cost, so a human who
  walks into a standing robot gives exactly 0.  Needs ``SocialInputs.robot_pose``.
* ``shaping``: exact potential-based shaping with ``Phi = -lam C`` (Ng et al. 1999):
  ``r = -lam (gamma C_t - C_{t-1})`` and, on a step that *terminates* the robot (collision or
  goal: no bootstrap), ``Phi(terminal) = 0``, i.e. ``r = lam C_{t-1}`` (:meth:`terminal_reward`,
  paid by the world instead of the usual 0).  A time-limit truncation is bootstrapped by the
  trainer, so it pays the ordinary ``-lam (gamma C_T - C_{T-1})`` and refunds nothing.
  ``gamma`` is the trainer's discount (``train.gamma``, passed by the world).

Resetting part of a batch: when some worlds reset, the world calls ``init`` on the *post-reset*
inputs of just those rows and writes the result into their carry, so the first step after a
reset measures C_1 - C_0 of the new episode and never a jump across episodes
(tests/test_world_rewards.py checks it through an auto-reset).

Which humans each term sees: ``proxemic`` uses only the humans the robot detects
(``detected``, the paper's partial-observability setting); ``distance`` and
``velocity`` use every human of the world (simulator ground truth, as in the original
papers).  Rewards may use ground truth because they exist only at training time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .baselines import DistanceParams, VelocityParams, distance_reward, velocity_reward
from .proxemic import ProxemicParams, proxemic_cost, proxemic_cost_reference

__all__ = [
    "PROXEMIC_DIFFERENCES",
    "SOCIAL_TERMS",
    "BaseTerm",
    "DistanceParams",
    "DistanceTerm",
    "ProxemicParams",
    "ProxemicTerm",
    "SocialInputs",
    "SocialTerm",
    "VelocityParams",
    "VelocityTerm",
    "fov_mask",
    "make_social_term",
    "previous_pose_view",
    "proxemic_reward_reference",
]

#: The readings of R_p's difference (``reward.proxemic.difference``); the first is the default.
PROXEMIC_DIFFERENCES = ("state", "pose", "shaping")


@dataclass(frozen=True)
class SocialInputs:
    """Per-robot inputs of the social terms; M = flattened worlds x robots, H = max humans."""

    human_rel_pos: np.ndarray  # (M, H, 2) human centres in the robot (sensor, heading) frame
    human_rel_vel: np.ndarray  # (M, H, 2) human velocities in that frame (ground truth)
    robot_vel: np.ndarray  # (M, 2) robot velocity in that frame
    surface_dist: np.ndarray  # (M, H) centre distance minus both radii (may be negative)
    detected: np.ndarray  # (M, H) bool, humans inside this robot's FOV
    # (M, 3) [x, y, heading] of the robot in the world frame; only the ``pose`` reading of R_p
    # reads it (the world fills it for terms with ``needs_pose``), None otherwise
    robot_pose: np.ndarray | None = None

    def __post_init__(self) -> None:
        pos = np.asarray(self.human_rel_pos, dtype=np.float64)
        if pos.ndim != 3 or pos.shape[-1] != 2:
            raise ValueError(f"human_rel_pos must have shape (M, H, 2), got {pos.shape}")
        M, H = pos.shape[:2]
        checks = {
            "human_rel_vel": ((M, H, 2), np.float64),
            "robot_vel": ((M, 2), np.float64),
            "surface_dist": ((M, H), np.float64),
            "detected": ((M, H), bool),
        }
        object.__setattr__(self, "human_rel_pos", pos)
        for name, (shape, dt) in checks.items():
            a = np.asarray(getattr(self, name), dtype=dt)
            if a.shape != shape:
                raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
            object.__setattr__(self, name, a)
        if self.robot_pose is not None:
            a = np.asarray(self.robot_pose, dtype=np.float64)
            if a.shape != (M, 3):
                raise ValueError(f"robot_pose must have shape {(M, 3)}, got {a.shape}")
            object.__setattr__(self, "robot_pose", a)

    @classmethod
    def trusted(cls, human_rel_pos, human_rel_vel, robot_vel, surface_dist, detected, robot_pose=None):
        """The inputs without the checks and conversions of the constructor, for a caller whose
        arrays already have the documented shapes and dtypes (float64, ``detected`` bool): the
        world's own step."""
        self = object.__new__(cls)
        for name, value in (("human_rel_pos", human_rel_pos), ("human_rel_vel", human_rel_vel),
                            ("robot_vel", robot_vel), ("surface_dist", surface_dist), ("detected", detected),
                            ("robot_pose", robot_pose)):  # fmt: skip
            object.__setattr__(self, name, value)
        return self

    @property
    def n_rows(self) -> int:
        return self.human_rel_pos.shape[0]

    @property
    def n_humans(self) -> int:
        return self.human_rel_pos.shape[1]


class SocialTerm:
    """Base class: a pure reward term with an (M,) float64 carry."""

    name: str = ""
    params_type: type | None = None
    #: False for a term that reads nothing of its inputs (``base``): the world then builds none.
    needs_inputs: bool = True
    #: True for a term that reads ``SocialInputs.robot_pose`` (the world fills it only then).
    needs_pose: bool = False
    #: True for a term that pays :meth:`terminal_reward` on a terminating step (the world pays no
    #: social reward there otherwise).
    pays_terminal: bool = False
    #: shape of one row's carry
    carry_shape: tuple[int, ...] = ()

    def __init__(self, params=None) -> None:
        if self.params_type is None:
            if params is not None:
                raise TypeError(f"social term {self.name!r} takes no params, got {params!r}")
        elif params is None:
            params = self.params_type()
        elif not isinstance(params, self.params_type):
            raise TypeError(
                f"social term {self.name!r} needs {self.params_type.__name__}, got {type(params).__name__}"
            )
        self.params = params

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, params={self.params!r})"

    def init(self, inputs: SocialInputs) -> np.ndarray:
        return np.zeros(inputs.n_rows)

    def reward(self, inputs: SocialInputs) -> np.ndarray:
        raise NotImplementedError

    def __call__(self, inputs: SocialInputs, carry: np.ndarray):
        carry = _check_carry(carry, inputs.n_rows)
        return self.reward(inputs), carry.copy()

    def terminal_reward(self, carry: np.ndarray) -> np.ndarray:
        """The social reward of a step that terminates the robot, from the carry before that
        step (read by the world only when ``pays_terminal``): 0 here."""
        return np.zeros(np.shape(carry)[0])


def _check_carry(carry, n: int, shape: tuple[int, ...] = ()) -> np.ndarray:
    c = np.asarray(carry, dtype=np.float64)
    if c.shape != (n, *shape):
        raise ValueError(f"carry must have shape {(n, *shape)}, got {c.shape}")
    return c


class BaseTerm(SocialTerm):
    """r_soc = 0."""

    name = "base"
    needs_inputs = False

    def reward(self, inputs):
        return np.zeros(inputs.n_rows)


class DistanceTerm(SocialTerm):
    """R_d (see :mod:`multiprox.reward.baselines`), over all humans."""

    name = "distance"
    params_type = DistanceParams

    def reward(self, inputs):
        p = self.params
        return distance_reward(inputs.surface_dist, p.d_disc, p.k_d)


class VelocityTerm(SocialTerm):
    """R_v (see :mod:`multiprox.reward.baselines`), over all humans."""

    name = "velocity"
    params_type = VelocityParams

    def reward(self, inputs):
        p = self.params
        return velocity_reward(
            inputs.human_rel_pos, inputs.human_rel_vel, inputs.robot_vel, inputs.surface_dist, p.d_p, p.k_v
        )


class ProxemicTerm(SocialTerm):
    """R_p over detected humans, in one of three readings (``difference``, see the module
    docstring): ``state`` ``r = -lam (C_t - C_{t-1})``, carry C_{t-1}; ``pose``
    ``r = -lam (C_t - C(pose_{t-1}, H_t))``, carry ``[C_{t-1}, x, y, heading]`` of the previous
    step; ``shaping`` ``r = -lam (gamma C_t - C_{t-1})`` with ``Phi(terminal) = 0``, carry
    C_{t-1}."""

    name = "proxemic"
    params_type = ProxemicParams
    anisotropic = False

    def __init__(self, params=None, difference: str = "state", gamma: float | None = None) -> None:
        super().__init__(params)
        if difference not in PROXEMIC_DIFFERENCES:
            raise ValueError(f"difference must be one of {PROXEMIC_DIFFERENCES}, got {difference!r}")
        if difference == "shaping":
            if gamma is None or isinstance(gamma, bool) or not (0.0 < float(gamma) <= 1.0):
                raise ValueError(f"difference 'shaping' needs the discount gamma in (0, 1], got {gamma!r}")
            gamma = float(gamma)
        self.difference = difference
        self.gamma = gamma
        self.needs_pose = difference == "pose"
        self.pays_terminal = difference == "shaping"
        self.carry_shape = (4,) if difference == "pose" else ()

    def __repr__(self) -> str:
        extra = f", difference={self.difference!r}" if self.difference != "state" else ""
        extra += f", gamma={self.gamma!r}" if self.difference == "shaping" else ""
        return f"{type(self).__name__}(name={self.name!r}, params={self.params!r}{extra})"

    def _cost(self, pos: np.ndarray, det: np.ndarray, vel: np.ndarray) -> np.ndarray:
        return proxemic_cost(
            pos, det, self.params,
            human_vel=vel if self.anisotropic else None,
            anisotropic=self.anisotropic,
        )  # fmt: skip

    def cost(self, inputs: SocialInputs) -> np.ndarray:
        """C_t of every row (the humans it detects, in its frame)."""
        return self._cost(inputs.human_rel_pos, inputs.detected, inputs.human_rel_vel)

    def init(self, inputs):
        c = self.cost(inputs)
        if self.difference == "pose":
            return np.concatenate([c[:, None], _robot_pose(inputs)], axis=1)
        return c

    def current_cost(self, carry: np.ndarray) -> np.ndarray:
        """C_t from a carry returned by this term (any leading shape)."""
        carry = np.asarray(carry, dtype=np.float64)
        return carry[..., 0] if self.difference == "pose" else carry

    def __call__(self, inputs, carry):
        carry = _check_carry(carry, inputs.n_rows, self.carry_shape)
        lam = self.params.lam
        if self.difference == "state":
            c = self.cost(inputs)
            return -lam * (c - carry), c
        if self.difference == "shaping":
            c = self.cost(inputs)
            return -lam * (self.gamma * c - carry), c
        # pose: C_t and C(pose_{t-1}, H_t) in one kernel call; rows whose pose did not change
        # see exactly the same humans, so their previous-pose cost *is* C_t (r = 0 exactly)
        pose = _robot_pose(inputs)
        M = inputs.n_rows
        pos, vel, det, same = previous_pose_view(inputs, carry[:, 1:], self.params)
        moved = np.flatnonzero(~same)
        both = self._cost(
            np.concatenate([inputs.human_rel_pos, pos[moved]]),
            np.concatenate([inputs.detected, det[moved]]),
            np.concatenate([inputs.human_rel_vel, vel[moved]]),
        )
        c = both[:M]
        c_prev = c.copy()
        c_prev[moved] = both[M:]
        return -lam * (c - c_prev), np.concatenate([c[:, None], pose], axis=1)

    def terminal_reward(self, carry):
        """``shaping``: ``gamma Phi(terminal) - Phi(s_{t-1})`` with ``Phi = -lam C`` and
        ``Phi(terminal) = 0``, i.e. ``-lam (0 - C_{t-1}) = lam C_{t-1}``; the other readings pay
        nothing on a terminating step."""
        carry = np.asarray(carry, dtype=np.float64)
        if self.difference == "shaping":
            return -self.params.lam * (0.0 - carry)
        return np.zeros(carry.shape[0])


def _robot_pose(inputs: SocialInputs) -> np.ndarray:
    if inputs.robot_pose is None:
        raise ValueError("the 'pose' reading of R_p needs SocialInputs.robot_pose (M, 3)")
    return inputs.robot_pose


def fov_mask(rel: np.ndarray, surface_dist: np.ndarray, fov_range: float, fov_angle: float) -> np.ndarray:
    """The world's detection rule (``multiprox.env.sensing.in_fov``, restated here because the
    reward package imports nothing from ``multiprox.env``; tests/test_proxemic_variants.py pins
    the two equal): surface distance <= ``fov_range`` and, for an aperture below 360 deg, the
    bearing of the centre within +-``fov_angle``/2 (radians)."""
    det = surface_dist <= fov_range
    if fov_angle < 2.0 * np.pi - 1e-12:
        det &= np.abs(np.arctan2(rel[..., 1], rel[..., 0])) <= 0.5 * fov_angle
    return det


def previous_pose_view(inputs: SocialInputs, prev_pose: np.ndarray, params: ProxemicParams):
    """The humans of this step seen from each robot's previous pose ``prev_pose`` (M, 3)
    ``[x, y, heading]`` (world frame), batched over rows: positions and velocities in the
    previous sensor frame, the detection mask from that pose (:func:`fov_mask`), and ``same``
    (M,), the rows whose pose did not change (their view is this step's, bit for bit).

    With rotation R(a) and the current frame ``rel = R(-th_t)(h - p_t)``: ``R(-th_{t-1})(h -
    p_{t-1}) = R(th_t - th_{t-1}) rel + R(-th_{t-1})(p_t - p_{t-1})``; the surface distance
    moves by the change of the centre distance (the radii are the same from both poses)."""
    pose = _robot_pose(inputs)
    prev = np.asarray(prev_pose, dtype=np.float64)
    dth = pose[:, 2] - prev[:, 2]
    dx, dy = pose[:, 0] - prev[:, 0], pose[:, 1] - prev[:, 1]
    same = (dth == 0.0) & (dx == 0.0) & (dy == 0.0)
    c, s = np.cos(dth)[:, None], np.sin(dth)[:, None]
    cp, sp = np.cos(prev[:, 2]), np.sin(prev[:, 2])
    ox, oy = (cp * dx + sp * dy)[:, None], (-sp * dx + cp * dy)[:, None]
    rx, ry = inputs.human_rel_pos[..., 0], inputs.human_rel_pos[..., 1]
    pos = np.stack([c * rx - s * ry + ox, s * rx + c * ry + oy], axis=-1)
    vx, vy = inputs.human_rel_vel[..., 0], inputs.human_rel_vel[..., 1]
    vel = np.stack([c * vx - s * vy, s * vx + c * vy], axis=-1)
    sd = inputs.surface_dist + (np.hypot(pos[..., 0], pos[..., 1]) - np.hypot(rx, ry))
    det = fov_mask(pos, sd, params.fov_range, params.fov_angle)
    keep = same[:, None]
    pos = np.where(keep[..., None], inputs.human_rel_pos, pos)
    vel = np.where(keep[..., None], inputs.human_rel_vel, vel)
    det = np.where(keep, inputs.detected, det)
    return pos, vel, det, same


def proxemic_reward_reference(
    difference: str,
    pose_prev,
    pose,
    humans_prev,
    humans,
    radius_sum,
    params: ProxemicParams | None = None,
    *,
    gamma: float | None = None,
    terminated=None,
    vel_prev=None,
    vel=None,
    anisotropic: bool = False,
) -> np.ndarray:
    """R_p of one step for M robot rows, float64 numpy straight from world coordinates (the
    reference of :class:`ProxemicTerm`): ``pose_prev``/``pose`` (M, 3) ``[x, y, heading]``,
    ``humans_prev``/``humans`` (M, H, 2) world positions before/after the step, ``radius_sum``
    (M, H) robot + human radius, ``terminated`` (M,) bool (``shaping`` only: Phi(terminal) = 0),
    ``vel_prev``/``vel`` (M, H, 2) world human velocities (anisotropic only).

    Each cost is C(robot pose, humans): the humans rotated into the pose's sensor frame, detected
    by range on the surface distance and bearing within the aperture, then
    :func:`proxemic_cost_reference`."""
    params = ProxemicParams() if params is None else params
    pose_prev, pose = np.asarray(pose_prev, float), np.asarray(pose, float)
    humans_prev, humans = np.asarray(humans_prev, float), np.asarray(humans, float)
    rs = np.asarray(radius_sum, float)

    def to_frame(v, th):
        c, s = np.cos(th)[:, None], np.sin(th)[:, None]
        return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)

    def C(p, h, v):
        rel_w = h - p[:, None, :2]
        rel = to_frame(rel_w, p[:, 2])
        det = fov_mask(rel, np.linalg.norm(rel_w, axis=-1) - rs, params.fov_range, params.fov_angle)
        hv = to_frame(np.asarray(v, float), p[:, 2]) if anisotropic else None
        return proxemic_cost_reference(rel, det, params, human_vel=hv, anisotropic=anisotropic)

    lam = params.lam
    c_now = C(pose, humans, vel)
    if difference == "state":
        return -lam * (c_now - C(pose_prev, humans_prev, vel_prev))
    if difference == "pose":
        return -lam * (c_now - C(pose_prev, humans, vel))
    if difference == "shaping":
        c_prev = C(pose_prev, humans_prev, vel_prev)
        end = np.zeros(len(c_now), bool) if terminated is None else np.asarray(terminated, bool)
        return np.where(end, lam * c_prev, -lam * (gamma * c_now - c_prev))
    raise ValueError(f"difference must be one of {PROXEMIC_DIFFERENCES}, got {difference!r}")


class AnisotropicProxemicTerm(ProxemicTerm):
    """R_p with the anisotropic (heading-aligned, front-stretched) field (paper's ablation)."""

    name = "proxemic_anisotropic"
    anisotropic = True


SOCIAL_TERMS: dict[str, type[SocialTerm]] = {
    t.name: t for t in (BaseTerm, DistanceTerm, VelocityTerm, ProxemicTerm, AnisotropicProxemicTerm)
}


def make_social_term(name: str, params=None, **options) -> SocialTerm:
    """The social term registered under ``name``; ``params`` None means its defaults;
    ``options`` its keyword options (``difference``, ``gamma`` for the proxemic terms)."""
    try:
        cls = SOCIAL_TERMS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown social term {name!r}; known: {', '.join(sorted(SOCIAL_TERMS))}") from None
    try:
        return cls(params, **options)
    except TypeError as e:
        if options and "unexpected keyword" in str(e):
            raise TypeError(f"social term {name!r} takes no options {sorted(options)}") from None
        raise
