"""The compiled pieces of one world step, over all B worlds at once (issue 29: a fast single world).

``World.step`` used to be ~60 numpy calls on tiny arrays (frame rotations, norms, masks, the swept
collision distance, the reward's inputs, the observation layout); at B = 1 their overhead was
most of a step. Here each stage is one numba loop over worlds, robots and humans, used for every
B, doing exactly the float64 operations of the numpy code it replaces, in the same order, so
results are bit-identical (tests/test_step_reference.py replays recorded episodes;
tests/test_step_kernels.py checks every kernel against a hand-written float64 numpy version,
tests/step_kernels_numpy.py). The stages, in step order:

* :func:`robot_velocities` -- actions (observation frame) clipped to v_pref, rotated to the world;
* :func:`orca_inputs` -- the humans' preferred velocities and the (joint) ORCA agent arrays;
* :func:`advance` -- positions, collisions along the step (humans, robots) and with walls, goals,
  the new heading, the goal distances, the humans that reached their goals;
* :func:`sense` -- every robot's view of the humans and the other robots in its sensor frame
  (the FOV rule of :func:`multiprox.env.sensing.in_fov`) and the social term's velocity inputs;
* :func:`step_rewards` -- outcomes and reward terms (eq. 6: :func:`multiprox.reward.base.base_reward`);
* :func:`observe` -- the observation dict or the shells' flat vectors (layout:
  :mod:`multiprox.contract`; the offsets come from :func:`obs_layout`).

Not compiled here: the human models' own kernels (ORCA, social force), the R_p kernel, and the
generator draws (goal resampling, random goal changes), which stay in Python (rare and per world).
The kernels are serial: one world step is microseconds of work, below a parallel launch.
"""

from __future__ import annotations

import math

import numpy as np

from multiprox.contract import EGO_DIM, EGO_INDEX, HUMAN_DIM, ROBOT_DIM
from multiprox.jit import kernel

__all__ = ["advance", "obs_layout", "observe", "orca_inputs", "robot_velocities", "sense", "step_rewards"]

HIT_NONE, HIT_HUMAN, HIT_ROBOT, HIT_WALL = 0, 1, 2, 3  # multiprox.contract.Hit
OUT_NONE, OUT_SUCCESS, OUT_COLLISION, OUT_TIMEOUT = 0, 1, 2, 3  # multiprox.contract.Outcome
#: the ego fields in the order :func:`observe` computes them (a permutation of contract.EGO_FIELDS)
EGO_ORDER = (
    "px", "py", "gx", "gy", "gx_r", "gy_r", "vx_r", "vy_r", "cos_theta", "sin_theta", "radius", "v_pref",
)  # fmt: skip


def obs_layout(H: int, R: int) -> np.ndarray:
    """int64 offsets for :func:`observe`: where each ego field of ``EGO_ORDER`` goes in the ego
    vector (12), then the starts of humans, human_mask, robots and robot_mask in the flat vector
    (:func:`multiprox.env.sensing.flatten_obs`: ego | humans | human_mask | robots | robot_mask)."""
    ego = [EGO_INDEX[f] for f in EGO_ORDER]
    humans = EGO_DIM
    hmask = humans + HUMAN_DIM * H
    robots = hmask + H
    rmask = robots + ROBOT_DIM * R
    return np.array(ego + [humans, hmask, robots, rmask], dtype=np.int64)


@kernel()
def robot_velocities(actions, vpref, frame, acting, out):
    """World-frame velocities (B, K, 2) into ``out``: each acting robot's action (its observation
    frame, angle ``frame``) with the norm clipped to ``vpref`` (the norm of the action scaled by a
    power of two, so huge finite actions cannot overflow), rotated by ``frame``; 0 for the others."""
    B, K = acting.shape
    for b in range(B):
        for k in range(K):
            if not acting[b, k]:
                out[b, k, 0] = 0.0
                out[b, k, 1] = 0.0
                continue
            ax, ay = actions[b, k, 0], actions[b, k, 1]
            e = math.frexp(max(abs(ax), abs(ay)))[1]
            ux, uy = math.ldexp(ax, -e), math.ldexp(ay, -e)
            speed_u = math.sqrt(ux * ux + uy * uy)
            vp = vpref[b, k]
            if math.ldexp(speed_u, e) > vp:
                f = vp / max(speed_u, 1e-12)
                ax, ay = ux * f, uy * f
            c, s = math.cos(frame[b, k]), math.sin(frame[b, k])
            out[b, k, 0] = c * ax - s * ay
            out[b, k, 1] = s * ax + c * ay


@kernel()
def orca_inputs(hpos, hvel, hgoal, hrad, hvpref, compute_h, rpos, rvel, rrad, rvpref, ractive, pad,
                pos, vel, pref, radius, vmax, compute, neighbor):  # fmt: skip
    """The ORCA agent arrays (B, N, ...): humans first (preferred velocity towards the goal at
    v_pref, the goal offset itself within 1 m; radius + ``pad``), then, when N = H + K (robots
    visible to humans), the robots (preferred = current velocity; neighbours while active).
    ``compute_h`` (B, H): the humans that get a new velocity."""
    B, H = hrad.shape
    K = rrad.shape[1]
    joint = pos.shape[1] > H
    for b in range(B):
        for j in range(H):
            tx, ty = hgoal[b, j, 0] - hpos[b, j, 0], hgoal[b, j, 1] - hpos[b, j, 1]
            dist = math.sqrt(tx * tx + ty * ty)
            if dist > 1.0:
                d = max(dist, 1e-12)
                tx, ty = tx / d * hvpref[b, j], ty / d * hvpref[b, j]
            pos[b, j, 0], pos[b, j, 1] = hpos[b, j, 0], hpos[b, j, 1]
            vel[b, j, 0], vel[b, j, 1] = hvel[b, j, 0], hvel[b, j, 1]
            pref[b, j, 0], pref[b, j, 1] = tx, ty
            radius[b, j] = hrad[b, j] + pad
            vmax[b, j] = hvpref[b, j]
            compute[b, j] = compute_h[b, j]
            neighbor[b, j] = True
        if joint:
            for k in range(K):
                i = H + k
                pos[b, i, 0], pos[b, i, 1] = rpos[b, k, 0], rpos[b, k, 1]
                vel[b, i, 0], vel[b, i, 1] = rvel[b, k, 0], rvel[b, k, 1]
                pref[b, i, 0], pref[b, i, 1] = rvel[b, k, 0], rvel[b, k, 1]
                radius[b, i] = rrad[b, k] + pad
                vmax[b, i] = rvpref[b, k]
                compute[b, i] = False
                neighbor[b, i] = ractive[b, k]


@kernel(inline="always")
def _min_dist_along(p0x, p0y, p1x, p1y):
    """Minimum norm of the straight segment from offset p0 to p1."""
    ddx, ddy = p1x - p0x, p1y - p0y
    den = ddx * ddx + ddy * ddy
    tau = 0.0
    if den > 1e-12:
        tau = min(max(-(p0x * ddx + p0y * ddy) / max(den, 1e-12), 0.0), 1.0)
    cx, cy = p0x + tau * ddx, p0y + tau * ddy
    return math.sqrt(cx * cx + cy * cy)


@kernel()
def advance(rpos, rvel_new, rgoal, rrad, rtheta, acting, hpos, hvel_new, hgoal, hrad, dt, heading_thr,
            wall_a, wall_ab, wall_abab, wall_poly, n_poly,
            rpos_out, rtheta_out, d_goal, collided, reached, hit, hpos_out, arrived):  # fmt: skip
    """Advance every world by ``dt``: robot positions (acting robots only) and headings (towards a
    velocity above ``heading_thr``), human positions; ``hit`` (B, K) what an acting robot hit along
    its straight-line motion (human before robot before wall: the swept centre distance below the
    sum of radii, walls by the end position), ``collided``, ``reached`` (not collided and within its
    radius of the goal), ``d_goal`` (goal distance of the end position), ``arrived`` (B, H): humans
    within their radius of their goal after the step. Returns whether any human arrived.
    ``wall_*``: edges a (E, 2), b - a, |b - a|^2 and polygon index (convex, counter-clockwise)."""
    B, K = acting.shape
    H = hrad.shape[1]
    E = wall_a.shape[0]
    any_arrived = False
    for b in range(B):
        for j in range(H):
            hpos_out[b, j, 0] = hpos[b, j, 0] + hvel_new[b, j, 0] * dt
            hpos_out[b, j, 1] = hpos[b, j, 1] + hvel_new[b, j, 1] * dt
            gx, gy = hgoal[b, j, 0] - hpos_out[b, j, 0], hgoal[b, j, 1] - hpos_out[b, j, 1]
            a = math.sqrt(gx * gx + gy * gy) < hrad[b, j]
            arrived[b, j] = a
            any_arrived |= a
        for k in range(K):
            x1 = rpos[b, k, 0] + rvel_new[b, k, 0] * dt
            y1 = rpos[b, k, 1] + rvel_new[b, k, 1] * dt
            gx, gy = rgoal[b, k, 0] - x1, rgoal[b, k, 1] - y1
            dg = math.sqrt(gx * gx + gy * gy)
            d_goal[b, k] = dg
            h = HIT_NONE
            if acting[b, k]:
                r = rrad[b, k]
                for j in range(H):
                    d = _min_dist_along(rpos[b, k, 0] - hpos[b, j, 0], rpos[b, k, 1] - hpos[b, j, 1],
                                        x1 - hpos_out[b, j, 0], y1 - hpos_out[b, j, 1])  # fmt: skip
                    if d < r + hrad[b, j]:
                        h = HIT_HUMAN
                        break
                if h == HIT_NONE:
                    for i in range(K):
                        if i == k or not acting[b, i]:
                            continue
                        xi1 = rpos[b, i, 0] + rvel_new[b, i, 0] * dt
                        yi1 = rpos[b, i, 1] + rvel_new[b, i, 1] * dt
                        d = _min_dist_along(rpos[b, k, 0] - rpos[b, i, 0], rpos[b, k, 1] - rpos[b, i, 1],
                                            x1 - xi1, y1 - yi1)  # fmt: skip
                        if d < r + rrad[b, i]:
                            h = HIT_ROBOT
                            break
                if h == HIT_NONE and E > 0:
                    if _wall_touch(x1, y1, r, wall_a, wall_ab, wall_abab, wall_poly, n_poly):
                        h = HIT_WALL
            hit[b, k] = h
            collided[b, k] = h != HIT_NONE
            reached[b, k] = acting[b, k] and h == HIT_NONE and dg < rrad[b, k]
            vx, vy = rvel_new[b, k, 0], rvel_new[b, k, 1]
            if acting[b, k]:
                rpos_out[b, k, 0], rpos_out[b, k, 1] = x1, y1
            else:
                rpos_out[b, k, 0], rpos_out[b, k, 1] = rpos[b, k, 0], rpos[b, k, 1]
            if acting[b, k] and math.sqrt(vx * vx + vy * vy) > heading_thr:
                rtheta_out[b, k] = math.atan2(vy, vx)
            else:
                rtheta_out[b, k] = rtheta[b, k]
    return any_arrived


@kernel(inline="always")
def _wall_touch(px, py, r, wall_a, wall_ab, wall_abab, wall_poly, n_poly):
    """A disc at (px, py) of radius r touches an edge or lies inside a polygon."""
    E = wall_a.shape[0]
    for e in range(E):
        apx, apy = px - wall_a[e, 0], py - wall_a[e, 1]
        tau = min(max((apx * wall_ab[e, 0] + apy * wall_ab[e, 1]) / wall_abab[e], 0.0), 1.0)
        cx, cy = wall_a[e, 0] + tau * wall_ab[e, 0], wall_a[e, 1] + tau * wall_ab[e, 1]
        dx, dy = px - cx, py - cy
        if math.sqrt(dx * dx + dy * dy) < r:
            return True
    for p in range(n_poly):
        inside = True
        for e in range(E):
            if wall_poly[e] == p:
                ax = px - wall_a[e, 0]
                ay = py - wall_a[e, 1]
                if not (wall_ab[e, 0] * ay - wall_ab[e, 1] * ax >= 0.0):
                    inside = False
                    break
        if inside:
            return True
    return False


@kernel(inline="always")
def _in_fov(x, y, surf, fov_range, half_angle, narrow):
    """:func:`multiprox.env.sensing.in_fov` of one offset (sensor frame)."""
    if not surf <= fov_range:
        return False
    if narrow:
        return abs(math.atan2(y, x)) <= half_angle
    return True


@kernel()
def sense(rpos, rvel, rtheta, rrad, visible, hpos, hvel, hrad, others, fov_range, robot_range, fov_angle,
          human_rel, human_surface, human_detected, robot_rel, robot_rel_vel, robot_seen,
          human_rel_vel, robot_vel_own):  # fmt: skip
    """Every robot's view in its sensor frame (x along ``rtheta``): human centre offsets, surface
    distances (centre distance minus both radii) and detection (range on the surface distance,
    bearing within +-fov_angle/2 when the aperture is below 360 deg); the other robots (``others``
    (K, R) index) likewise with ``robot_range``, their velocities rotated, seen only when
    ``visible``. When ``human_rel_vel`` has B rows: the social term's velocity inputs too, the human
    velocities (B, K, H, 2) and the robot's own (B, K, 2) in the sensor frame."""
    B, K = rrad.shape
    H = hrad.shape[1]
    R = others.shape[1]
    narrow = fov_angle < 2.0 * np.pi - 1e-12
    half = 0.5 * fov_angle
    social = human_rel_vel.shape[0] == B
    for b in range(B):
        for k in range(K):
            th = rtheta[b, k]
            c, s = math.cos(th), math.sin(th)
            px, py, rk = rpos[b, k, 0], rpos[b, k, 1], rrad[b, k]
            for j in range(H):
                x, y = hpos[b, j, 0] - px, hpos[b, j, 1] - py
                fx, fy = c * x + s * y, -s * x + c * y
                surf = math.sqrt(x * x + y * y) - rk - hrad[b, j]
                human_rel[b, k, j, 0], human_rel[b, k, j, 1] = fx, fy
                human_surface[b, k, j] = surf
                human_detected[b, k, j] = _in_fov(fx, fy, surf, fov_range, half, narrow)
                if social:
                    vx, vy = hvel[b, j, 0], hvel[b, j, 1]
                    human_rel_vel[b, k, j, 0] = c * vx + s * vy
                    human_rel_vel[b, k, j, 1] = -s * vx + c * vy
            if social:
                vx, vy = rvel[b, k, 0], rvel[b, k, 1]
                robot_vel_own[b, k, 0], robot_vel_own[b, k, 1] = c * vx + s * vy, -s * vx + c * vy
            for r in range(R):
                o = others[k, r]
                x, y = rpos[b, o, 0] - px, rpos[b, o, 1] - py
                fx, fy = c * x + s * y, -s * x + c * y
                vx, vy = rvel[b, o, 0], rvel[b, o, 1]
                surf = math.sqrt(x * x + y * y) - rk - rrad[b, o]
                robot_rel[b, k, r, 0], robot_rel[b, k, r, 1] = fx, fy
                robot_rel_vel[b, k, r, 0], robot_rel_vel[b, k, r, 1] = c * vx + s * vy, -s * vx + c * vy
                robot_seen[b, k, r] = _in_fov(fx, fy, surf, robot_range, half, narrow) and visible[b, o]


@kernel()
def step_rewards(collided, reached, acting, t, time_limit, d_prev, d_goal, r_social, r_end, pays_terminal,
                 r_collision, r_success, potential_weight,
                 reward, t_collision, t_success, t_potential, t_social, outcome, terminated, truncated,
                 active, d_goal_kept):  # fmt: skip
    """The end of a step for every robot: ``terminated`` (collided or reached), ``truncated``
    (acting in the time-limit step, ``t`` the steps taken after it), ``active`` for the next step,
    the goal distance kept (the new one where acting), the outcome code and the reward (0 where not
    acting): eq. 6's base reward (:func:`multiprox.reward.base.base_reward`: collision wins over
    success, else the goal-distance potential) plus the social term on non-terminating steps, or
    its terminal reward ``r_end`` where ``pays_terminal``; the reward terms."""
    B, K = acting.shape
    for b in range(B):
        timeup = t[b] >= time_limit
        for k in range(K):
            act, col, rea = acting[b, k], collided[b, k], reached[b, k]
            term = col or rea
            trunc = act and timeup
            terminated[b, k] = term
            truncated[b, k] = trunc
            active[b, k] = act and not term and not trunc
            d_goal_kept[b, k] = d_goal[b, k] if act else d_prev[b, k]
            pot = potential_weight * (d_prev[b, k] - d_goal[b, k])
            base = r_collision if col else (r_success if rea else pot)
            soc = r_social[b, k] if (act and not term) else 0.0
            if pays_terminal and act and term:
                soc = r_end[b, k]
            t_social[b, k] = soc
            reward[b, k] = base + soc if act else 0.0
            t_potential[b, k] = pot if (act and not term) else 0.0
            t_collision[b, k] = r_collision if col else 0.0
            t_success[b, k] = r_success if rea else 0.0
            o = OUT_TIMEOUT if trunc else OUT_NONE
            if rea:
                o = OUT_SUCCESS
            if col:
                o = OUT_COLLISION
            outcome[b, k] = o


@kernel()
def observe(rpos, rgoal, rvel, rtheta, rframe, rrad, rvpref, human_rel, human_detected, robot_rel,
            robot_rel_vel, robot_seen, layout, ego, humans, human_mask, robots, robot_mask,
            flat):  # fmt: skip
    """The observations (:mod:`multiprox.contract`) in each robot's observation frame (angle
    ``rframe``; the sensed views turned from the sensor frame by ``rframe - rtheta``), float32:
    into the dict arrays when ``ego`` has B rows, into the flat vectors (B, K, D) when ``flat``
    has; ``layout``: :func:`obs_layout`."""
    B, K = rrad.shape
    H = human_rel.shape[2]
    R = robot_rel.shape[2]
    to_dict = ego.shape[0] == B
    to_flat = flat.shape[0] == B
    o_h, o_hm, o_r, o_rm = layout[EGO_DIM], layout[EGO_DIM + 1], layout[EGO_DIM + 2], layout[EGO_DIM + 3]
    e = np.empty(EGO_DIM)
    for b in range(B):
        for k in range(K):
            fr, th = rframe[b, k], rtheta[b, k]
            cf, sf = math.cos(fr), math.sin(fr)
            gx, gy = rgoal[b, k, 0] - rpos[b, k, 0], rgoal[b, k, 1] - rpos[b, k, 1]
            vx, vy = rvel[b, k, 0], rvel[b, k, 1]
            e[0], e[1], e[2], e[3] = rpos[b, k, 0], rpos[b, k, 1], rgoal[b, k, 0], rgoal[b, k, 1]
            e[4], e[5] = cf * gx + sf * gy, -sf * gx + cf * gy
            e[6], e[7] = cf * vx + sf * vy, -sf * vx + cf * vy
            e[8], e[9], e[10], e[11] = math.cos(th), math.sin(th), rrad[b, k], rvpref[b, k]
            for i in range(EGO_DIM):
                if to_dict:
                    ego[b, k, layout[i]] = np.float32(e[i])
                if to_flat:
                    flat[b, k, layout[i]] = np.float32(e[i])
            turn = fr - th
            c, s = math.cos(turn), math.sin(turn)
            for j in range(H):
                det = human_detected[b, k, j]
                x, y = 0.0, 0.0
                if det:
                    hx, hy = human_rel[b, k, j, 0], human_rel[b, k, j, 1]
                    x, y = c * hx + s * hy, -s * hx + c * hy
                if to_dict:
                    humans[b, k, j, 0], humans[b, k, j, 1] = np.float32(x), np.float32(y)
                    human_mask[b, k, j] = det
                if to_flat:
                    flat[b, k, o_h + 2 * j], flat[b, k, o_h + 2 * j + 1] = np.float32(x), np.float32(y)
                    flat[b, k, o_hm + j] = np.float32(1.0) if det else np.float32(0.0)
            for r in range(R):
                seen = robot_seen[b, k, r]
                x, y, u, v = 0.0, 0.0, 0.0, 0.0
                if seen:
                    hx, hy = robot_rel[b, k, r, 0], robot_rel[b, k, r, 1]
                    ux, uy = robot_rel_vel[b, k, r, 0], robot_rel_vel[b, k, r, 1]
                    x, y = c * hx + s * hy, -s * hx + c * hy
                    u, v = c * ux + s * uy, -s * ux + c * uy
                if to_dict:
                    robots[b, k, r, 0], robots[b, k, r, 1] = np.float32(x), np.float32(y)
                    robots[b, k, r, 2], robots[b, k, r, 3] = np.float32(u), np.float32(v)
                    robot_mask[b, k, r] = seen
                if to_flat:
                    q = o_r + 4 * r
                    flat[b, k, q], flat[b, k, q + 1] = np.float32(x), np.float32(y)
                    flat[b, k, q + 2], flat[b, k, q + 3] = np.float32(u), np.float32(v)
                    flat[b, k, o_rm + r] = np.float32(1.0) if seen else np.float32(0.0)
