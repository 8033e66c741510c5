"""Reward terms on plain arrays (a leaf package: imports nothing from multiprox.env).

- :mod:`.proxemic`: the proxemic intrusion cost C_t (paper eqs. 1-4), numba kernel + reference
- :mod:`.baselines`: R_d (distance) and R_v (relative velocity)
- :mod:`.base`: terminal rewards and potential shaping (eq. 6)
- :mod:`.terms`: the registry of social terms with the carry interface the world calls
- :mod:`.plot`: a picture of the cost map, kernel and FOV (Figure 2)
"""

from .base import base_reward
from .baselines import DistanceParams, VelocityParams, distance_reward, velocity_reward
from .proxemic import (
    ProxemicParams,
    ProxemicZone,
    proxemic_cost,
    proxemic_cost_reference,
    proxemic_maps,
)
from .terms import SOCIAL_TERMS, SocialInputs, SocialTerm, make_social_term

__all__ = [
    "SOCIAL_TERMS",
    "DistanceParams",
    "ProxemicParams",
    "ProxemicZone",
    "SocialInputs",
    "SocialTerm",
    "VelocityParams",
    "base_reward",
    "distance_reward",
    "make_social_term",
    "proxemic_cost",
    "proxemic_cost_reference",
    "proxemic_maps",
    "velocity_reward",
]
