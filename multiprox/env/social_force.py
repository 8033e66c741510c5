"""Batched social-force humans (CrowdNav / MultiSoc's circular specification, plus walls).

One call computes, for every (world, agent) pair with ``compute_mask``, the velocity of the next
step from the current state (all agents read the same previous state; positions are not
advanced here: the caller does ``pos += new_vel * dt``). Per agent i, with e_i the unit vector to
its goal and v0_i its preferred speed::

    f_goal  = KI (v0_i e_i - v_i)                                    goal attraction
    f_ij    = A exp((r_i + r_j - d_ij) / B) n_ij                     every neighbour j != i
    f_iw    = A_w exp((r_i - d_iw) / B_w) n_iw                       every wall polygon w
    v_i'    = clip(v_i + dt (f_goal + sum_j f_ij + sum_w f_iw), v0_i)

``d_ij`` is the centre distance, ``n_ij`` the unit vector from j to i; ``d_iw`` the distance from
the centre to the polygon and ``n_iw`` the unit vector from its closest point to the centre.
``clip`` scales the velocity down to norm v0_i. The first two forces and the clip are those of
CrowdNav's and MultiSoc's ``SOCIAL_FORCE.predict`` (KI = 1/s, A = 2 m/s^2, B = 1 m in their
configs); the wall force is Helbing and Molnar's (1995) exponential wall repulsion, which the
CrowdNav code does not have (its scenes have no walls). Finally a non-penetration clamp: for each
wall, the velocity component towards it is limited so that the centre stays at least r_i from the
wall's supporting line after the step (``v.n_iw >= (r_i - d_iw) / dt``, a projection that never
increases the speed); if, after one pass over the walls, one of them is still violated (a corner
between two walls) the human stands still for that step. With convex wall polygons this keeps a
human that starts outside a wall outside it. ``docs/humans.md`` gives the constants' sources.

Two agents at the same point, and a human exactly at its goal, contribute no force (the
direction is undefined; CrowdNav divides by zero there).

:func:`social_force_velocities_reference` is a float64 numpy implementation of the same equations
(vectorised over worlds and agents), against which the numba kernel is tested.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from multiprox.jit import kernel, run

__all__ = [
    "MAX_VELOCITY_CHANGE",
    "SocialForceParams",
    "check_force_bound",
    "WallEdges",
    "prepare_walls",
    "social_force_velocities",
    "social_force_velocities_reference",
]


@dataclass(frozen=True)
class SocialForceParams:
    """Constants of the model (defaults: CrowdNav / MultiSoc ``config.sf``; walls: see docs)."""

    A: float = 2.0  # m/s^2, strength of the repulsion between agents
    B: float = 1.0  # m, its range
    KI: float = 1.0  # 1/s, inverse relaxation time of the goal attraction
    wall_A: float = 2.0  # m/s^2, strength of the wall repulsion
    wall_B: float = 0.2  # m, its range

    def __post_init__(self) -> None:
        for name in ("A", "wall_A"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        for name in ("B", "KI", "wall_B"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")


#: The largest velocity change (m/s) one step of the model may produce: its square (the speed
#: clip takes the norm) must stay finite in float64 (max 1.8e308), with a wide margin.
MAX_VELOCITY_CHANGE = 1e150


def check_force_bound(
    params, num_agents: int, max_radius: float, max_speed: float, dt: float, walls: int = 4
) -> None:
    """Refuse constants whose forces can overflow (``ValueError`` whose message starts with the
    constant's name, e.g. ``B = 1e-06 ...``).

    One step changes a velocity by at most ``dt`` times the sum of the goal force
    ``KI (v0 e - v)`` (at most ``2 KI v_max``, velocities being clipped to v_pref), one repulsion
    per other agent, at most ``A exp(2 r_max / B)`` (two overlapping agents of the largest radius
    at distance 0), and one per wall polygon, at most ``wall_A exp(r_max / wall_B)`` (a centre
    on the wall; the non-penetration clamp keeps it outside). That sum times ``dt`` must stay
    below :data:`MAX_VELOCITY_CHANGE`; it is computed in log space, so the check itself cannot
    overflow. With CrowdNav's A = 2, r = 0.3 and dt = 0.25 it allows B down to about 0.0018 m
    beside 15 other agents, and with B = 1 any A up to about 5e148 (measured: 400 steps at both
    edges stay finite; B = 1e-6 and A = 1e308 turned positions into NaN before)."""
    log_dv = math.log(MAX_VELOCITY_CHANGE)
    n = max(int(num_agents) - 1, 1)
    terms = {}
    if params.A > 0:
        terms["A/B"] = math.log(n) + math.log(params.A) + 2.0 * max_radius / params.B
    if params.wall_A > 0:
        terms["wall_A/wall_B"] = math.log(walls) + math.log(params.wall_A) + max_radius / params.wall_B
    if params.KI > 0 and max_speed > 0:
        terms["KI"] = math.log(2.0) + math.log(params.KI) + math.log(max_speed)
    if not terms:
        return
    worst = max(terms, key=terms.get)
    total = math.log(3.0) + terms[worst] + math.log(dt)  # at most three terms of this size
    if total <= log_dv:
        return
    room = log_dv - math.log(3.0) - math.log(dt)  # the log-force allowed
    exp10 = f"1e{total / math.log(10):.0f}"
    if worst == "KI":
        limit = math.exp(room) / (2.0 * max_speed)
        raise ValueError(f"KI = {params.KI!r} is too large: at most {limit:.3g} (one step's velocity change "
                         f"would reach {exp10} m/s, over {MAX_VELOCITY_CHANGE:g})")  # fmt: skip
    a, b, k = (params.A, params.B, "") if worst == "A/B" else (params.wall_A, params.wall_B, "wall_")
    count, what = (n, "other agent(s)") if worst == "A/B" else (walls, "wall(s)")
    reach = (2.0 if worst == "A/B" else 1.0) * max_radius
    room_one = room - math.log(count)  # the log-force one neighbour may reach
    fix = []
    if room_one > math.log(a):
        fix.append(f"with {k}A = {a!r} use {k}B >= {reach / (room_one - math.log(a)):.3g}")
    if room_one - reach / b > -700:
        fix.append(f"with {k}B = {b!r} use {k}A <= {math.exp(room_one - reach / b):.3g}")
    raise ValueError(
        f"{k}B = {b!r} with {k}A = {a!r} lets the repulsion overflow: {k}A exp({reach:g} / {k}B) "
        f"from {count} {what} makes one step's velocity change {exp10} m/s (at most "
        f"{MAX_VELOCITY_CHANGE:g}, so that its square stays finite); " + " or ".join(fix or ["lower both"])
    )


@dataclass(frozen=True, eq=False)
class WallEdges:
    """Wall polygons as edge arrays: edge k goes ``a[k] -> b[k]`` and polygon p owns the edges
    ``ptr[p]:ptr[p + 1]``. Polygons are convex and counter-clockwise (the scenarios' walls)."""

    a: np.ndarray  # (E, 2)
    b: np.ndarray  # (E, 2)
    ptr: np.ndarray  # (P + 1,) int64

    @property
    def n_polygons(self) -> int:
        return len(self.ptr) - 1


def prepare_walls(polygons) -> WallEdges:
    """Edge arrays of ``polygons`` (a list of (n, 2) counter-clockwise convex vertex arrays)."""
    a, b, ptr = [], [], [0]
    for i, w in enumerate(polygons or []):
        w = np.asarray(w, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2 or not np.isfinite(w).all():
            raise ValueError(f"wall polygon {i} must be a finite (n >= 2, 2) vertex array, got {w.shape}")
        a.append(w)
        b.append(np.roll(w, -1, axis=0))
        ptr.append(ptr[-1] + len(w))
    if not a:
        return WallEdges(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(1, dtype=np.int64))
    return WallEdges(
        np.ascontiguousarray(np.concatenate(a)),
        np.ascontiguousarray(np.concatenate(b)),
        np.asarray(ptr, dtype=np.int64),
    )


# --------------------------------------------------------------------------------------------
# numba kernel
# --------------------------------------------------------------------------------------------


@kernel()
def _closest_on_polygon(px, py, a, b, e0, e1):
    """(distance, unit normal x, y) from the polygon's boundary to (px, py); negative distance
    and the outward normal when the point is inside (convex, counter-clockwise polygon)."""
    best = np.inf
    cx = 0.0
    cy = 0.0
    inside = True
    for e in range(e0, e1):
        ax = a[e, 0]
        ay = a[e, 1]
        ex = b[e, 0] - ax
        ey = b[e, 1] - ay
        qx = px - ax
        qy = py - ay
        den = ex * ex + ey * ey
        t = 0.0
        if den > 0.0:
            t = min(max((qx * ex + qy * ey) / den, 0.0), 1.0)
        kx = ax + t * ex
        ky = ay + t * ey
        dsq = (px - kx) * (px - kx) + (py - ky) * (py - ky)
        if dsq < best:
            best = dsq
            cx = kx
            cy = ky
        if ex * qy - ey * qx < 0.0:
            inside = False
    d = math.sqrt(best)
    if d == 0.0:
        return 0.0, 0.0, 0.0
    nx = (px - cx) / d
    ny = (py - cy) / d
    if inside:
        return -d, -nx, -ny
    return d, nx, ny


@kernel()
def _sf_kernel(
    pos, vel, goal, radius, vpref, compute_mask, neighbor_mask, A, B, KI, wA, wB, dt, wa, wb, wptr, out
):
    nB = pos.shape[0]
    N = pos.shape[1]
    P = wptr.shape[0] - 1
    wd = np.empty(P)
    wnx = np.empty(P)
    wny = np.empty(P)
    for b in range(nB):
        for i in range(N):
            vx = vel[b, i, 0]
            vy = vel[b, i, 1]
            if not compute_mask[b, i]:
                out[b, i, 0] = vx
                out[b, i, 1] = vy
                continue
            px = pos[b, i, 0]
            py = pos[b, i, 1]
            ri = radius[b, i]
            v0 = vpref[b, i]
            gx = goal[b, i, 0] - px
            gy = goal[b, i, 1] - py
            dg = math.sqrt(gx * gx + gy * gy)
            dvx = 0.0
            dvy = 0.0
            if dg > 0.0:
                dvx = gx / dg * v0
                dvy = gy / dg * v0
            fx = KI * (dvx - vx)
            fy = KI * (dvy - vy)
            for j in range(N):
                if j == i or not neighbor_mask[b, j]:
                    continue
                dx = px - pos[b, j, 0]
                dy = py - pos[b, j, 1]
                d = math.sqrt(dx * dx + dy * dy)
                if d > 0.0:
                    m = A * math.exp((ri + radius[b, j] - d) / B)
                    fx += m * dx / d
                    fy += m * dy / d
            for w in range(P):
                d, nx, ny = _closest_on_polygon(px, py, wa, wb, wptr[w], wptr[w + 1])
                wd[w] = d
                wnx[w] = nx
                wny[w] = ny
                m = wA * math.exp((ri - d) / wB)
                fx += m * nx
                fy += m * ny
            nvx = vx + fx * dt
            nvy = vy + fy * dt
            s = math.sqrt(nvx * nvx + nvy * nvy)
            if s > v0:
                nvx = nvx / s * v0
                nvy = nvy / s * v0
            # non-penetration: v.n >= (r - d) / dt for every wall
            for w in range(P):
                c = (ri - wd[w]) / dt
                vn = nvx * wnx[w] + nvy * wny[w]
                if vn < c:
                    nvx += (c - vn) * wnx[w]
                    nvy += (c - vn) * wny[w]
            for w in range(P):
                c = (ri - wd[w]) / dt
                if nvx * wnx[w] + nvy * wny[w] < c - 1e-12:
                    nvx = 0.0
                    nvy = 0.0
                    break
            out[b, i, 0] = nvx
            out[b, i, 1] = nvy


def _check(name, x, shape):
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
    if not np.isfinite(a).all():
        raise ValueError(f"{name} contains non-finite values")
    return a


def _mask(name, m, shape):
    if m is None:
        return np.ones(shape, dtype=np.bool_)
    a = np.asarray(m)
    if a.dtype != np.bool_ or a.shape != shape:
        raise ValueError(f"{name} must be a boolean array of shape {shape}, got {a.dtype} {a.shape}")
    return np.ascontiguousarray(a)


def _inputs(pos, vel, goal, radius, vpref, compute_mask, neighbor_mask, walls):
    pos = np.ascontiguousarray(pos, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[2] != 2:
        raise ValueError(f"pos must have shape (B, N, 2), got {pos.shape}")
    B, N = pos.shape[:2]
    pos = _check("pos", pos, (B, N, 2))
    vel = _check("vel", vel, (B, N, 2))
    goal = _check("goal", goal, (B, N, 2))
    radius = _check("radius", radius, (B, N))
    vpref = _check("vpref", vpref, (B, N))
    if (radius < 0).any() or (vpref < 0).any():
        raise ValueError("radius and vpref must be >= 0")
    cm = _mask("compute_mask", compute_mask, (B, N))
    nm = _mask("neighbor_mask", neighbor_mask, (B, N))
    if walls is None or isinstance(walls, WallEdges):
        w = walls if walls is not None else prepare_walls([])
    else:
        w = prepare_walls(walls)
    return pos, vel, goal, radius, vpref, cm, nm, w


def social_force_velocities(
    pos,
    vel,
    goal,
    radius,
    vpref,
    params: SocialForceParams | None = None,
    dt: float = 0.25,
    walls=None,
    compute_mask=None,
    neighbor_mask=None,
) -> np.ndarray:
    """New social-force velocities for B independent worlds of N agents.

    pos, vel, goal: (B, N, 2); radius, vpref: (B, N) (vpref is also the speed limit).
    walls: None, a list of convex counter-clockwise polygons or :func:`prepare_walls` output.
    compute_mask (B, N): agents whose velocity is computed (the others get ``vel`` back);
    neighbor_mask (B, N): agents that repel the others. Returns float64 (B, N, 2).
    """
    p = params if params is not None else SocialForceParams()
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0, got {dt}")
    pos, vel, goal, radius, vpref, cm, nm, w = _inputs(
        pos, vel, goal, radius, vpref, compute_mask, neighbor_mask, walls
    )
    out = np.empty(pos.shape, dtype=np.float64)
    if pos.size == 0:
        return out
    run(
        _sf_kernel,
        pos,
        vel,
        goal,
        radius,
        vpref,
        cm,
        nm,
        float(p.A),
        float(p.B),
        float(p.KI),
        float(p.wall_A),
        float(p.wall_B),
        dt,
        w.a,
        w.b,
        w.ptr,
        out,
    )
    return out


# --------------------------------------------------------------------------------------------
# numpy reference (same equations, vectorised; for tests)
# --------------------------------------------------------------------------------------------


def _polygon_distance_np(p, a, b):
    """p (B, N, 2), one polygon's edges a, b (E, 2) -> (signed distance, normal (B, N, 2))."""
    ab = b - a
    ap = p[..., None, :] - a  # (B, N, E, 2)
    den = np.einsum("ei,ei->e", ab, ab)
    t = np.where(den > 0, np.clip(np.einsum("...ei,ei->...e", ap, ab) / np.where(den > 0, den, 1.0), 0, 1), 0)
    closest = a + t[..., None] * ab
    dsq = ((p[..., None, :] - closest) ** 2).sum(-1)
    k = np.argmin(dsq, axis=-1)
    c = np.take_along_axis(closest, k[..., None, None], axis=-2)[..., 0, :]
    d = np.sqrt(np.take_along_axis(dsq, k[..., None], axis=-1)[..., 0])
    inside = ((ab[:, 0] * ap[..., 1] - ab[:, 1] * ap[..., 0]) >= 0).all(-1)
    n = np.where(d[..., None] > 0, (p - c) / np.where(d > 0, d, 1.0)[..., None], 0.0)
    sign = np.where(inside, -1.0, 1.0)
    return d * sign, n * sign[..., None]


def social_force_velocities_reference(
    pos,
    vel,
    goal,
    radius,
    vpref,
    params: SocialForceParams | None = None,
    dt: float = 0.25,
    walls=None,
    compute_mask=None,
    neighbor_mask=None,
) -> np.ndarray:
    """The equations of :func:`social_force_velocities` in plain float64 numpy."""
    p = params if params is not None else SocialForceParams()
    pos, vel, goal, radius, vpref, cm, nm, w = _inputs(
        pos, vel, goal, radius, vpref, compute_mask, neighbor_mask, walls
    )
    B, N = pos.shape[:2]
    g = goal - pos
    dg = np.linalg.norm(g, axis=-1, keepdims=True)
    desired = np.where(dg > 0, g / np.where(dg > 0, dg, 1.0) * vpref[..., None], 0.0)
    f = p.KI * (desired - vel)
    diff = pos[:, :, None, :] - pos[:, None, :, :]  # (B, i, j, 2): from j to i
    d = np.linalg.norm(diff, axis=-1)
    use = nm[:, None, :] & ~np.eye(N, dtype=bool)[None] & (d > 0)
    mag = np.where(use, p.A * np.exp((radius[:, :, None] + radius[:, None, :] - d) / p.B), 0.0)
    f = f + (mag[..., None] * np.where(use[..., None], diff / np.where(d > 0, d, 1.0)[..., None], 0.0)).sum(2)
    walls_dn = []
    for k in range(w.n_polygons):
        e0, e1 = w.ptr[k], w.ptr[k + 1]
        dw, nw = _polygon_distance_np(pos, w.a[e0:e1], w.b[e0:e1])
        walls_dn.append((dw, nw))
        f = f + (p.wall_A * np.exp((radius - dw) / p.wall_B))[..., None] * nw
    v = vel + f * dt
    s = np.linalg.norm(v, axis=-1)
    v = np.where((s > vpref)[..., None], v / np.where(s > 0, s, 1.0)[..., None] * vpref[..., None], v)
    for dw, nw in walls_dn:
        c = (radius - dw) / dt
        vn = (v * nw).sum(-1)
        v = v + np.where(vn < c, c - vn, 0.0)[..., None] * nw
    bad = np.zeros((B, N), dtype=bool)
    for dw, nw in walls_dn:
        bad |= (v * nw).sum(-1) < (radius - dw) / dt - 1e-12
    v = np.where(bad[..., None], 0.0, v)
    return np.where(cm[..., None], v, vel)
