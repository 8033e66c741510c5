"""Sensing and observations: pure array functions over all robots of all worlds at once.

Frames. Two angles per robot live in the world state. The heading ``theta`` (``robot_theta``)
starts towards the goal and then follows the last velocity whose norm exceeds
``robots.heading_speed_threshold`` (holonomic robots have no body orientation of their own); it
is where the sensor points: the FOV aperture and the social-reward inputs are in the *sensor
frame*, x along theta. Observations and actions are in the *observation frame*, angle
``robot_frame``, chosen by ``env.observation.frame``: ``heading`` (= theta, it turns with the
robot), ``world`` (0: world-aligned axes centred on the robot, CrowdNav++'s convention) or
``goal`` (x towards the goal, fixed per episode at reset). World vectors enter a frame by
``rotate_to_frame`` (rotation by -angle). The frame choice changes no physics, detection or
reward, only what the policy sees and how its action is read.

Detection. A human (or another robot) is detected by robot i when its *surface* distance
(centre distance minus both radii) is <= ``fov_range`` and its centre's bearing in the sensor frame
lies within +-fov_angle/2 (always true for a 360 deg aperture).

Observation layout (identical spaces for every robot, so one shared policy serves all):

* ``ego`` (12): ``[px, py, gx, gy, gx_r, gy_r, vx_r, vy_r, cos th, sin th, radius, v_pref]`` --
  the paper's w_t = [p, v, g, theta, rho] with the goal offset and the velocity also given in the
  observation frame (suffix ``_r``); ``th`` is the heading (the sensor's direction).
* ``humans`` (H, 2): detected humans' centre positions in the observation frame, 0 where not detected;
  ``human_mask`` (H,) bool. Only positions are observed, never human velocities (paper).
* ``robots`` (R = K-1, 4): the other robots' ``[x, y, vx, vy]`` in the ego observation frame (their
  world velocity rotated), 0 where not seen; ``robot_mask`` (R,) bool. Other robots are listed
  in index order, skipping the ego robot.
"""

from __future__ import annotations

import numpy as np

from multiprox.contract import EGO_DIM, EGO_FIELDS, OBS_BOUND, OBS_KEYS, flat_obs_dim  # noqa: F401


def rotate_to_frame(vec: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """World vectors ``vec`` (..., 2) into frames with headings ``theta`` (broadcast to vec[..., 0])."""
    c, s = np.cos(theta), np.sin(theta)
    x, y = vec[..., 0], vec[..., 1]
    return np.stack([c * x + s * y, -s * x + c * y], axis=-1)


def rotate_from_frame(vec: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Frame vectors ``vec`` (..., 2) with headings ``theta`` back into the world frame."""
    c, s = np.cos(theta), np.sin(theta)
    x, y = vec[..., 0], vec[..., 1]
    return np.stack([c * x - s * y, s * x + c * y], axis=-1)


def in_fov(rel_frame: np.ndarray, surface_dist: np.ndarray, fov_range: float, fov_angle: float) -> np.ndarray:
    """Detection mask from offsets in the sensor frame (..., 2) and surface distances (...).

    ``fov_angle`` in radians (full aperture)."""
    det = surface_dist <= fov_range
    if fov_angle < 2.0 * np.pi - 1e-12:
        bearing = np.arctan2(rel_frame[..., 1], rel_frame[..., 0])
        det &= np.abs(bearing) <= 0.5 * fov_angle
    return det


def other_robot_index(K: int) -> np.ndarray:
    """(K, K-1) indices of the other robots for each robot, in index order."""
    if K <= 1:
        return np.zeros((K, 0), dtype=np.int64)
    idx = np.arange(K)
    return np.stack([np.delete(idx, k) for k in range(K)])


def flatten_obs(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Concatenate an observation dict (leading dims ...) into one float32 vector per robot.

    Layout: ego (12) | humans (H*2) | human_mask (H) | robots (R*4) | robot_mask (R)."""
    lead = obs["ego"].shape[:-1]
    parts = [
        obs["ego"].reshape(*lead, -1),
        obs["humans"].reshape(*lead, -1),
        obs["human_mask"].reshape(*lead, -1).astype(np.float32),
        obs["robots"].reshape(*lead, -1),
        obs["robot_mask"].reshape(*lead, -1).astype(np.float32),
    ]
    return np.concatenate(parts, axis=-1).astype(np.float32, copy=False)


def unflatten_obs(flat: np.ndarray, H: int, R: int) -> dict[str, np.ndarray]:
    """Inverse of :func:`flatten_obs`."""
    flat = np.asarray(flat)
    if flat.shape[-1] != flat_obs_dim(H, R):
        raise ValueError(
            f"flat observation has {flat.shape[-1]} features, expected {flat_obs_dim(H, R)} for H={H}, R={R}"
        )
    lead = flat.shape[:-1]
    o = 0
    out = {}
    out["ego"] = flat[..., o : o + EGO_DIM]
    o += EGO_DIM
    out["humans"] = flat[..., o : o + 2 * H].reshape(*lead, H, 2)
    o += 2 * H
    out["human_mask"] = flat[..., o : o + H] > 0.5
    o += H
    out["robots"] = flat[..., o : o + 4 * R].reshape(*lead, R, 4)
    o += 4 * R
    out["robot_mask"] = flat[..., o : o + R] > 0.5
    return out
