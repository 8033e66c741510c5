"""Navigation reward of eq. 6 without the social term (terminal rewards + potential shaping)."""

from __future__ import annotations

import numpy as np

__all__ = ["base_reward"]


def base_reward(collided, reached, d_goal_prev, d_goal_now, r_collision: float = -10.0,
                r_success: float = 10.0, potential_weight: float = 1.0) -> np.ndarray:  # fmt: skip
    """(M,) float64: r_collision on collision (wins over success), r_success on reaching the
    goal, else potential_weight * (d_goal_prev - d_goal_now).

    The world adds r_soc only on the non-terminal rows (eq. 6); use ``terminal = collided |
    reached`` for that.
    """
    col = np.asarray(collided, dtype=bool)
    rea = np.asarray(reached, dtype=bool)
    dp = np.asarray(d_goal_prev, dtype=np.float64)
    dn = np.asarray(d_goal_now, dtype=np.float64)
    if not (col.shape == rea.shape == dp.shape == dn.shape) or col.ndim != 1:
        raise ValueError("collided, reached, d_goal_prev, d_goal_now must all have shape (M,)")
    pot = potential_weight * (dp - dn)
    return np.where(col, r_collision, np.where(rea, r_success, pot))
