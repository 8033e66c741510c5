"""Baseline social terms R_d and R_v on plain arrays (vectorised numpy over robots x humans).

R_d, after Nishimura & Yonetani 2020 (L2B): a threshold penalty on the minimum surface
distance d_min to any human::

    r_d = k_d * (d_min - d_disc)   if d_min < d_disc,   else 0

R_v, after Maddumage et al. 2025: penalise the closing speed towards nearby humans::

    c_j = max(0, (v_robot - v_j) . u_j),   u_j = unit vector robot -> human j
    r_v = -k_v * sum_{j : d_j < d_p} c_j * (1 - d_j / d_p)

The constants (d_disc 0.25 m, k_d 2.5 = the CrowdNav++ 10 * dt; d_p 1.2 m = Hall's personal
limit, k_v 0.5) are our reading of the original papers: the published L2B constants could
not be recovered, so every constant is configurable.  Both terms use every human given
(the world passes all of them: simulator ground truth, as the original papers do, not only the
detected ones); to leave a human out, leave it out of the arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["DistanceParams", "VelocityParams", "distance_reward", "velocity_reward"]


@dataclass(frozen=True)
class DistanceParams:
    d_disc: float = 0.25  # discomfort distance (m)
    k_d: float = 2.5  # slope (reward per metre of intrusion)

    def __post_init__(self) -> None:
        if not (self.d_disc >= 0 and math.isfinite(self.d_disc)):
            raise ValueError(f"d_disc must be >= 0, got {self.d_disc}")
        if not (self.k_d >= 0 and math.isfinite(self.k_d)):
            raise ValueError(f"k_d must be >= 0, got {self.k_d}")


@dataclass(frozen=True)
class VelocityParams:
    d_p: float = 1.2  # personal-space limit (m)
    k_v: float = 0.5  # weight

    def __post_init__(self) -> None:
        if not (self.d_p > 0 and math.isfinite(self.d_p)):
            raise ValueError(f"d_p must be > 0, got {self.d_p}")
        if not (self.k_v >= 0 and math.isfinite(self.k_v)):
            raise ValueError(f"k_v must be >= 0, got {self.k_v}")


def distance_reward(surface_dist, d_disc: float = 0.25, k_d: float = 2.5):
    """R_d per robot, (M,) float64.  surface_dist: (M, H) (may be negative)."""
    d = np.asarray(surface_dist, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"surface_dist must have shape (M, H), got {d.shape}")
    if d.shape[1] == 0:
        return np.zeros(d.shape[0])
    d_min = d.min(axis=1)
    return np.where(d_min < d_disc, k_d * (d_min - d_disc), 0.0)


def velocity_reward(
    human_rel_pos, human_rel_vel, robot_vel, surface_dist, d_p: float = 1.2, k_v: float = 0.5
):
    """R_v per robot, (M,) float64.

    human_rel_pos, human_rel_vel: (M, H, 2) in the robot frame; robot_vel: (M, 2) in the same
    frame; surface_dist: (M, H).  A human exactly at the robot's centre has
    no direction and contributes 0.
    """
    pos = np.asarray(human_rel_pos, dtype=np.float64)
    vel = np.asarray(human_rel_vel, dtype=np.float64)
    vr = np.asarray(robot_vel, dtype=np.float64)
    d = np.asarray(surface_dist, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[-1] != 2 or vel.shape != pos.shape:
        raise ValueError("human_rel_pos and human_rel_vel must have shape (M, H, 2)")
    if vr.shape != (pos.shape[0], 2) or d.shape != pos.shape[:2]:
        raise ValueError("robot_vel must be (M, 2) and surface_dist (M, H)")
    if pos.shape[1] == 0:
        return np.zeros(pos.shape[0])
    norm = np.linalg.norm(pos, axis=-1)
    u = np.divide(pos, norm[..., None], out=np.zeros_like(pos), where=norm[..., None] > 0)
    closing = np.maximum(0.0, np.einsum("mhk,mhk->mh", vr[:, None, :] - vel, u))
    near = d < d_p
    w = np.where(near, 1.0 - d / d_p, 0.0)
    return -k_v * np.sum(np.where(near, closing * w, 0.0), axis=1)
