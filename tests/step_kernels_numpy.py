"""Hand-written float64 numpy versions of the kernels of multiprox/env/step_kernels.py (the world
step's numpy code before issue 29), the references of tests/test_step_kernels.py."""

from __future__ import annotations

import numpy as np

from multiprox.env.sensing import flatten_obs, in_fov, rotate_from_frame, rotate_to_frame
from multiprox.env.world import _wall_contact
from multiprox.reward.base import base_reward


def _min_dist_along(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Minimum norm of the straight segment from offsets p0 to p1 (..., 2)."""
    dd = p1 - p0
    den = np.einsum("...i,...i->...", dd, dd)
    tau = np.clip(-np.einsum("...i,...i->...", p0, dd) / np.maximum(den, 1e-12), 0.0, 1.0)
    tau = np.where(den > 1e-12, tau, 0.0)
    closest = p0 + tau[..., None] * dd
    return np.linalg.norm(closest, axis=-1)


def robot_velocities(actions, vpref, frame, acting):
    a = np.asarray(actions, dtype=np.float64)
    e = np.frexp(np.abs(a).max(axis=-1))[1]
    u = np.ldexp(a, -e[..., None])
    speed_u = np.linalg.norm(u, axis=-1)
    clip = np.ldexp(speed_u, e) > vpref
    a = np.where(clip[..., None], u * (vpref / np.maximum(speed_u, 1e-12))[..., None], a)
    v = rotate_from_frame(a, frame)
    v[~acting] = 0.0
    return v


def orca_inputs(hpos, hvel, hgoal, hrad, hvpref, compute_h, rpos, rvel, rrad, rvpref, ractive, pad, joint):
    to_goal = hgoal - hpos
    dist = np.linalg.norm(to_goal, axis=-1, keepdims=True)
    pref = np.where(dist > 1.0, to_goal / np.maximum(dist, 1e-12) * hvpref[..., None], to_goal)
    radius = hrad + pad
    if not joint:
        return hpos, hvel, pref, radius, hvpref, compute_h, np.ones_like(compute_h)
    j = np.concatenate
    B, K = rrad.shape
    return (
        j([hpos, rpos], axis=1),
        j([hvel, rvel], axis=1),
        j([pref, rvel], axis=1),
        j([radius, rrad + pad], axis=1),
        j([hvpref, rvpref], axis=1),
        j([compute_h, np.zeros((B, K), bool)], axis=1),
        j([np.ones_like(compute_h), ractive], axis=1),
    )


def advance(rpos, v_robot, rgoal, rrad, rtheta, acting, hpos, v_human, hgoal, hrad, dt, thr, edges):
    """(rpos_out, theta, d_goal, collided, reached, hit, hpos_out, arrived)."""
    new_robot = rpos + v_robot * dt
    new_human = hpos + v_human * dt
    K, H = acting.shape[1], hrad.shape[1]
    hit = np.zeros(acting.shape, dtype=np.int8)
    if H > 0:
        d = _min_dist_along(rpos[:, :, None] - hpos[:, None], new_robot[:, :, None] - new_human[:, None])
        hit[(d < rrad[:, :, None] + hrad[:, None, :]).any(axis=2)] = 1
    if K > 1:
        d = _min_dist_along(rpos[:, :, None] - rpos[:, None], new_robot[:, :, None] - new_robot[:, None])
        pair = acting[:, :, None] & acting[:, None, :] & ~np.eye(K, dtype=bool)[None]
        hit[(hit == 0) & (pair & (d < rrad[:, :, None] + rrad[:, None, :])).any(axis=2)] = 2
    if edges is not None:
        hit[(hit == 0) & _wall_contact(new_robot, rrad, *edges)] = 3
    hit[~acting] = 0
    collided = hit > 0
    d_goal = np.linalg.norm(rgoal - new_robot, axis=-1)
    reached = acting & ~collided & (d_goal < rrad)
    moving = np.linalg.norm(v_robot, axis=-1) > thr
    theta = np.where(moving & acting, np.arctan2(v_robot[..., 1], v_robot[..., 0]), rtheta)
    arrived = np.linalg.norm(hgoal - new_human, axis=-1) < hrad
    rpos_out = np.where(acting[..., None], new_robot, rpos)
    return rpos_out, theta, d_goal, collided, reached, hit, new_human, arrived


def sense_outputs(B: int, K: int, H: int, R: int) -> list[np.ndarray]:
    """Empty output arrays of the ``sense`` kernel (multiprox.env.step_kernels.sense), in its order."""
    return [
        np.empty((B, K, H, 2)),
        np.empty((B, K, H)),
        np.empty((B, K, H), bool),
        np.empty((B, K, R, 2)),
        np.empty((B, K, R, 2)),
        np.empty((B, K, R), bool),
        np.empty((B, K, H, 2)),
        np.empty((B, K, 2)),
    ]


def sense(rpos, rvel, rtheta, rrad, visible, hpos, hvel, hrad, others, fov_range, robot_range, fov_angle):
    """(human_rel, surface, detected, robot_rel, robot_rel_vel, seen, human_rel_vel, robot_vel)."""
    th = rtheta
    rel_w = hpos[:, None] - rpos[:, :, None]
    human_rel = rotate_to_frame(rel_w, th[:, :, None])
    surf = np.linalg.norm(rel_w, axis=-1) - rrad[:, :, None] - hrad[:, None, :]
    det = in_fov(human_rel, surf, fov_range, fov_angle)
    o = others
    rel_rw = rpos[:, o] - rpos[:, :, None]
    robot_rel = rotate_to_frame(rel_rw, th[:, :, None])
    robot_rel_vel = rotate_to_frame(rvel[:, o], th[:, :, None])
    rsurf = np.linalg.norm(rel_rw, axis=-1) - rrad[:, :, None] - rrad[:, o]
    seen = in_fov(robot_rel, rsurf, robot_range, fov_angle) & visible[:, o]
    hv = rotate_to_frame(np.broadcast_to(hvel[:, None], human_rel.shape), th[:, :, None])
    rv = rotate_to_frame(rvel, th)
    return human_rel, surf, det, robot_rel, robot_rel_vel, seen, hv, rv


def step_rewards(collided, reached, acting, t, time_limit, d_prev, d_goal, r_social, r_end, pays_terminal,
                 r_col, r_suc, w):  # fmt: skip
    """(reward, collision, success, potential, social, outcome, terminated, truncated, active, d_kept)."""
    B, K = acting.shape
    terminated = collided | reached
    truncated = acting & (t >= time_limit)[:, None]
    active = acting & ~terminated & ~truncated
    r_base = base_reward(collided.reshape(-1), reached.reshape(-1), d_prev.reshape(-1), d_goal.reshape(-1),
                         r_collision=r_col, r_success=r_suc, potential_weight=w).reshape(B, K)  # fmt: skip
    r_soc = np.where(acting & ~terminated, r_social, 0.0)
    if pays_terminal:
        r_soc = np.where(acting & terminated, r_end, r_soc)
    reward = np.where(acting, r_base + r_soc, 0.0)
    potential = np.where(acting & ~terminated, w * (d_prev - d_goal), 0.0)
    outcome = np.zeros((B, K), dtype=np.int64)
    outcome[truncated] = 3
    outcome[reached] = 1
    outcome[collided] = 2
    return (reward, np.where(collided, r_col, 0.0), np.where(reached, r_suc, 0.0), potential, r_soc, outcome,
            terminated, truncated, active, np.where(acting, d_goal, d_prev))  # fmt: skip


def observe(rpos, rgoal, rvel, rtheta, rframe, rrad, rvpref, human_rel, det, robot_rel, robot_rel_vel, seen):
    """(observation dict, flat (B, K, D))."""
    th, fr = rtheta, rframe
    turn = (fr - th)[..., None]
    ego = np.concatenate(
        [rpos, rgoal, rotate_to_frame(rgoal - rpos, fr), rotate_to_frame(rvel, fr), np.cos(th)[..., None],
         np.sin(th)[..., None], rrad[..., None], rvpref[..., None]],
        axis=-1,
    )  # fmt: skip
    humans = np.where(det[..., None], rotate_to_frame(human_rel, turn), 0.0)
    rr = np.concatenate([rotate_to_frame(robot_rel, turn), rotate_to_frame(robot_rel_vel, turn)], axis=-1)
    robots = np.where(seen[..., None], rr, 0.0)
    obs = {
        "ego": ego.astype(np.float32),
        "humans": humans.astype(np.float32),
        "human_mask": det.copy(),
        "robots": robots.astype(np.float32),
        "robot_mask": seen.copy(),
    }
    return obs, flatten_obs(obs)
