"""Registry of the social reward terms r_soc (SPEC section 4): base, distance, velocity,
proxemic, proxemic_anisotropic.

Interface (the world calls exactly this)::

    term = make_social_term(name, params)    # params: the term's dataclass, or None
    carry = term.init(inputs)                # (M,) float64 state at reset
    r, carry = term(inputs, carry)           # reward (M,) and the new carry

Terms are pure: no hidden state, the carry is the only memory and is returned, never
mutated.  For ``proxemic``/``proxemic_anisotropic`` the carry is C_{t-1} (C_0 from
``init``) and ``r = -lam * (C_t - C_{t-1})`` (eq. 5); for the other terms it is zeros.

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
from .proxemic import ProxemicParams, proxemic_cost

__all__ = [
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
    "make_social_term",
]


@dataclass(frozen=True)
class SocialInputs:
    """Per-robot inputs of the social terms; M = flattened worlds x robots, H = max humans."""

    human_rel_pos: np.ndarray  # (M, H, 2) human centres in the robot (sensor, heading) frame
    human_rel_vel: np.ndarray  # (M, H, 2) human velocities in that frame (ground truth)
    robot_vel: np.ndarray  # (M, 2) robot velocity in that frame
    surface_dist: np.ndarray  # (M, H) centre distance minus both radii (may be negative)
    detected: np.ndarray  # (M, H) bool, humans inside this robot's FOV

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


def _check_carry(carry, n: int) -> np.ndarray:
    c = np.asarray(carry, dtype=np.float64)
    if c.shape != (n,):
        raise ValueError(f"carry must have shape ({n},), got {c.shape}")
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
    """R_p: r = -lam (C_t - C_{t-1}) over detected humans; the carry is C_{t-1}."""

    name = "proxemic"
    params_type = ProxemicParams
    anisotropic = False

    def cost(self, inputs: SocialInputs) -> np.ndarray:
        return proxemic_cost(
            inputs.human_rel_pos, inputs.detected, self.params,
            human_vel=inputs.human_rel_vel if self.anisotropic else None,
            anisotropic=self.anisotropic,
        )  # fmt: skip

    def init(self, inputs):
        return self.cost(inputs)

    def __call__(self, inputs, carry):
        carry = _check_carry(carry, inputs.n_rows)
        c = self.cost(inputs)
        return -self.params.lam * (c - carry), c


class AnisotropicProxemicTerm(ProxemicTerm):
    """R_p with the anisotropic (heading-aligned, front-stretched) field (paper's ablation)."""

    name = "proxemic_anisotropic"
    anisotropic = True


SOCIAL_TERMS: dict[str, type[SocialTerm]] = {
    t.name: t for t in (BaseTerm, DistanceTerm, VelocityTerm, ProxemicTerm, AnisotropicProxemicTerm)
}


def make_social_term(name: str, params=None) -> SocialTerm:
    """The social term registered under ``name``; ``params`` None means its defaults."""
    try:
        cls = SOCIAL_TERMS[name]
    except (KeyError, TypeError):
        raise ValueError(f"unknown social term {name!r}; known: {', '.join(sorted(SOCIAL_TERMS))}") from None
    return cls(params)
