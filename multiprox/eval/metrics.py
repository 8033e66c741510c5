"""Per-episode evaluation metrics and their aggregation (paper Table "Evaluation
metrics").

Pure functions on arrays: nothing here imports the simulator. Every convention (which steps
count, how velocities are differenced, what happens for standing humans, overlapping discs,
episodes without a value) is written down in ``docs/metrics.md``; the short version:

* positions are given at steps ``0..T`` (``T`` = number of actions); distance-type metrics (MD,
  SC, front/back, TTC) are evaluated at steps ``1..T``, i.e. on the state reached after each
  action, the same instants at which the world checks collisions and goals;
* velocities are backward differences ``v_t = (p_t - p_{t-1}) / dt`` for ``t = 1..T`` (the
  velocity that was executed to reach ``p_t``); nothing is assumed about the velocity at step 0;
* a value that does not exist is ``NaN`` (TTC with no step on a collision course, front/back with
  no intrusion, MD with no human, JE with fewer than 3 steps, anything with ``T = 0``).

    >>> m = episode_metrics(robot_xy, human_xy, dt=0.25, outcome="success")
    >>> table = aggregate([m1, m2, m3])
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from multiprox.contract import VALUE_METRICS

__all__ = [
    "BOUNDARY_TOL",
    "METRIC_KEYS",
    "OUTCOMES",
    "STANDING_SPEED",
    "VALUE_KEYS",
    "COLLISION_SECTORS",
    "aggregate",
    "aggregate_common_success",
    "collision_anatomy",
    "episode_metrics",
    "summarise_collisions",
    "surface_distances",
    "time_to_collision",
]

OUTCOMES = ("success", "collision", "timeout")
VALUE_KEYS = VALUE_METRICS  # multiprox.contract: the one list of metric names
METRIC_KEYS = ("outcome",) + VALUE_KEYS

#: A human slower than this (m/s) is "standing": its heading is the last heading it had while
#: walking (or undefined if it never walked; see ``docs/metrics.md``). Same threshold as the
#: anisotropic proxemic reward uses for "isotropic when standing".
STANDING_SPEED = 0.05
#: Zone thresholds are inclusive (d <= x) up to this tolerance in metres, so that a pass at
#: exactly 0.45 m clearance counts whatever the rounding of the positions.
BOUNDARY_TOL = 1e-9
#: Relative speeds below this (m/s) are "no relative motion" for TTC.
_TTC_MIN_REL_SPEED = 1e-9


def _as_positions(robot_xy, human_xy):
    robot = np.asarray(robot_xy, dtype=float)
    if robot.ndim != 2 or robot.shape[1] != 2 or robot.shape[0] < 1:
        raise ValueError(f"robot_xy must have shape (T+1, 2), got {robot.shape}")
    n = robot.shape[0]
    if human_xy is None:
        humans = np.zeros((n, 0, 2))
    else:
        humans = np.asarray(human_xy, dtype=float)
        if humans.size == 0 and humans.shape[:1] in ((n,), (0,)):
            humans = np.zeros((n, 0, 2))
        if humans.ndim != 3 or humans.shape[0] != n or humans.shape[2] != 2:
            raise ValueError(f"human_xy must have shape (T+1, H, 2) with T+1 = {n}, got {humans.shape}")
    if not np.all(np.isfinite(robot)):
        raise ValueError("robot_xy contains non-finite values")
    return robot, humans


def surface_distances(robot_xy, human_xy, robot_radius=0.3, human_radius=0.3):
    """Surface distances ``max(|p_h - p_r| - r_r - r_h, 0)``, shape ``(T+1, H)``.

    A human whose position is NaN at a step (absent) gets ``+inf`` there.
    """
    robot, humans = _as_positions(robot_xy, human_xy)
    h = humans.shape[1]
    r_h = _human_radii(human_radius, h)
    centre = np.linalg.norm(humans - robot[:, None, :], axis=-1)
    d = np.maximum(centre - float(robot_radius) - r_h[None, :], 0.0)
    return np.where(np.isnan(d), np.inf, d)


def _human_radii(human_radius, h):
    r = np.asarray(human_radius, dtype=float)
    if r.ndim == 0:
        return np.full(h, float(r))
    if r.shape != (h,):
        raise ValueError(f"human_radius must be a float or shape ({h},), got {r.shape}")
    return r.copy()


def time_to_collision(dp, dv, radius_sum):
    """Time until two discs touch if the relative velocity is kept.

    ``dp`` = other position - own position, ``dv`` = other velocity - own velocity (arrays of
    shape ``(..., 2)``), ``radius_sum`` = sum of the radii. Returns the smallest root ``t >= 0``
    of ``|dp + dv t| = radius_sum``; ``0`` when the discs already overlap (centre distance <
    ``radius_sum``); ``NaN`` when they are not on a collision course (moving apart, passing
    wide, or no relative motion).
    """
    dp = np.asarray(dp, dtype=float)
    dv = np.asarray(dv, dtype=float)
    rs = np.asarray(radius_sum, dtype=float)
    a = np.sum(dv * dv, axis=-1)
    b = 2.0 * np.sum(dp * dv, axis=-1)
    c = np.sum(dp * dp, axis=-1) - rs**2
    disc = b * b - 4.0 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        t1 = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    course = (a > _TTC_MIN_REL_SPEED**2) & (b < 0.0) & (disc >= 0.0)
    out = np.where(course, np.maximum(t1, 0.0), np.nan)
    out = np.where(c < 0.0, 0.0, out)
    return out[()] if out.ndim == 0 else out


def _headings(human_vel_steps, initial=None):
    """Carry-forward heading unit vectors, shape like ``human_vel_steps`` ((T, H, 2)).

    At each step the heading is the direction of the current velocity when the human walks
    (speed >= STANDING_SPEED), otherwise the last walking heading; NaN if it never walked.
    ``initial`` ((H, 2) velocity at step 0, optional) seeds the carry.
    """
    t_n, h = human_vel_steps.shape[:2]
    out = np.full((t_n, h, 2), np.nan)
    last = np.full((h, 2), np.nan)
    if initial is not None:
        sp = np.linalg.norm(initial, axis=-1)
        ok = np.isfinite(sp) & (sp >= STANDING_SPEED)
        last[ok] = initial[ok] / sp[ok, None]
    for t in range(t_n):
        v = human_vel_steps[t]
        sp = np.linalg.norm(v, axis=-1)
        ok = np.isfinite(sp) & (sp >= STANDING_SPEED)
        last[ok] = v[ok] / sp[ok, None]
        out[t] = last
    return out


def episode_metrics(
    robot_xy,
    human_xy,
    dt: float = 0.25,
    robot_radius: float = 0.3,
    human_radius=0.3,
    outcome: str = "success",
    human_vel=None,
    ttc_horizon: float | None = None,
) -> dict:
    """Metrics of one episode of one robot.

    Args:
        robot_xy: ``(T+1, 2)`` robot centre at steps ``0..T``.
        human_xy: ``(T+1, H, 2)`` human centres at the same steps (``H`` may be 0; NaN marks an
            absent human at a step). ``None`` means no humans.
        dt: step length (s).
        robot_radius: robot radius (m).
        human_radius: float or ``(H,)`` radii (m).
        outcome: ``"success"``, ``"collision"`` or ``"timeout"``.
        human_vel: optional ``(T+1, H, 2)`` human velocities, ``human_vel[t]`` being the
            velocity executed to reach ``human_xy[t]``. Overrides the finite differences for the
            human heading (front/back) and for the relative velocity in TTC; ``human_vel[0]``
            only seeds the heading of a human who stands from the start.
        ttc_horizon: optional cap (s): TTC values above it count as "no collision course".
            ``None`` (default) keeps every positive root.

    Returns:
        dict with keys :data:`METRIC_KEYS`; floats, NaN where a value does not exist.
    """
    if outcome not in OUTCOMES:
        raise ValueError(f"outcome must be one of {OUTCOMES}, got {outcome!r}")
    dt = float(dt)
    if not dt > 0.0:
        raise ValueError(f"dt must be > 0, got {dt}")
    robot, humans = _as_positions(robot_xy, human_xy)
    n_steps = robot.shape[0] - 1
    h = humans.shape[1]
    r_h = _human_radii(human_radius, h)
    r_r = float(robot_radius)
    nan = float("nan")

    out = {k: nan for k in VALUE_KEYS}
    out["outcome"] = outcome
    steps = np.diff(robot, axis=0)
    out["TL"] = float(np.sum(np.linalg.norm(steps, axis=-1)))
    out["TT"] = float(n_steps * dt)
    if n_steps == 0:
        return {k: out[k] for k in METRIC_KEYS}

    # --- jerk: v (T), a (T-1), j (T-2) from backward differences of positions
    v_r = steps / dt
    if n_steps >= 3:
        jerk = np.diff(v_r, n=2, axis=0) / dt**2
        out["JE"] = float(np.mean(np.linalg.norm(jerk, axis=-1)))

    # --- distances at steps 1..T
    d = surface_distances(robot, humans, r_r, r_h)[1:]  # (T, H)
    if h > 0:
        nearest = np.argmin(d, axis=1)
        dmin = d[np.arange(n_steps), nearest]
    else:
        nearest = np.zeros(n_steps, dtype=int)
        dmin = np.full(n_steps, np.inf)
    present = np.isfinite(dmin)
    if np.any(present):
        out["MD"] = float(np.min(dmin[present]))
    for x, key in ((0.25, "SC_0.25"), (0.45, "SC_0.45")):
        out[key] = float(100.0 * np.mean(dmin <= x + BOUNDARY_TOL))
    if h == 0:
        return {k: out[k] for k in METRIC_KEYS}

    _heading_and_ttc_metrics(out, robot, humans, human_vel, dt, v_r, dmin, nearest, r_r, r_h, ttc_horizon)
    return {k: out[k] for k in METRIC_KEYS}


def _heading_and_ttc_metrics(out, robot, humans, human_vel, dt, v_r, dmin, nearest, r_r, r_h, ttc_horizon):
    """``SC_0.45_front`` / ``SC_0.45_back`` and ``TTC`` of :func:`episode_metrics` (an episode
    with humans and at least one step), written into ``out``."""
    n_steps = robot.shape[0] - 1
    present = np.isfinite(dmin)
    # --- human velocities at steps 1..T
    if human_vel is not None:
        hv = np.asarray(human_vel, dtype=float)
        if hv.shape != humans.shape:
            raise ValueError(f"human_vel must have shape {humans.shape}, got {hv.shape}")
        v_h = hv[1:]
        v_h0 = hv[0]
    else:
        v_h = np.diff(humans, axis=0) / dt
        v_h0 = None
    idx = np.arange(n_steps)

    # --- front / back share of the 0.45 m intrusions (nearest intruded human)
    intr = dmin <= 0.45 + BOUNDARY_TOL
    if np.any(intr):
        heading = _headings(v_h, v_h0)[idx, nearest]  # (T, 2)
        rel = robot[1:] - humans[1:][idx, nearest]  # human -> robot
        dot = np.sum(rel * heading, axis=-1)
        # never-walked human (NaN heading): counted as "front" (see docs/metrics.md)
        front = np.where(np.isnan(dot), True, dot > 0.0)
        n_intr = int(np.sum(intr))
        n_front = int(np.sum(front & intr))
        out["SC_0.45_front"] = 100.0 * n_front / n_intr
        out["SC_0.45_back"] = 100.0 * (n_intr - n_front) / n_intr

    # --- TTC with the closest human at each step
    ok = present
    if np.any(ok):
        dp = humans[1:][idx, nearest] - robot[1:]
        dv = v_h[idx, nearest] - v_r
        ttc = time_to_collision(dp[ok], dv[ok], r_r + r_h[nearest[ok]])
        ttc = ttc[np.isfinite(ttc)]
        if ttc_horizon is not None:
            ttc = ttc[ttc <= float(ttc_horizon)]
        if ttc.size:
            out["TTC"] = float(np.mean(ttc))


#: Sectors of the colliding human's bearing relative to the robot's heading at the collision
#: (degrees, |bearing|): front up to 45, back from 135, side in between.
COLLISION_SECTORS = (("front", 0.0, 45.0), ("side", 45.0, 135.0), ("back", 135.0, 180.0))


def collision_anatomy(
    robot_xy,
    human_xy,
    robot_theta,
    detected=None,
    dt: float = 0.25,
    robot_radius: float = 0.3,
    human_radius=0.3,
) -> dict:
    """How a collision episode of one robot ended: with whom, from where, and who closed in.

    Looks at the last step ``T-1 -> T`` (the one the world found the contact in, swept along the
    step as the world does). Args as :func:`episode_metrics`, plus ``robot_theta`` ``(T+1,)``
    (the robot's heading at each step) and optional ``detected`` ``(T+1, H)`` (whether each
    human was in the robot's sensing at each step).

    Returns a dict:

    * ``human``: index of the human touched along the last step (the smallest swept surface
      gap), ``-1`` when no human was touched (a robot or a wall; then the other keys are NaN /
      ``"other"``);
    * ``bearing``: that human's direction from the robot at step ``T-1``, in degrees relative to
      the robot's heading at ``T`` ((-180, 180], 0 straight ahead, positive to the left). The
      heading at ``T`` is the direction the robot moved in along the last step (the world's
      convention: its last non-negligible velocity), so ``front`` means it drove at the human;
    * ``sector``: ``"front"`` / ``"side"`` / ``"back"`` (:data:`COLLISION_SECTORS`);
    * ``turn``: the change of heading over the last step, ``T-1 -> T``, in degrees ((-180, 180],
      positive to the left): a holonomic robot can swerve or reverse within one step;
    * ``detected``: whether the robot sensed that human at ``T-1``, i.e. in the observation
      it chose the colliding action from (NaN without ``detected``);
    * ``robot_closing`` / ``human_closing``: the speed (m/s) at which the robot moved towards the
      human and the human towards the robot along the line between them at ``T-1`` (their sum
      is the closing speed; a negative value moves away);
    * ``robot_speed``: the robot's speed over the last step (m/s).
    """
    robot, humans = _as_positions(robot_xy, human_xy)
    n_steps = robot.shape[0] - 1
    if n_steps < 1:
        raise ValueError("a collision needs at least one step (robot_xy of shape (T+1, 2), T >= 1)")
    theta = np.asarray(robot_theta, dtype=float)
    if theta.shape != (n_steps + 1,):
        raise ValueError(f"robot_theta must have shape ({n_steps + 1},), got {theta.shape}")
    h = humans.shape[1]
    r_h = _human_radii(human_radius, h)
    nan = float("nan")
    p0, p1 = robot[-2], robot[-1]
    out = {
        "human": -1,
        "bearing": nan,
        "sector": "other",
        "turn": _wrap_degrees(math.degrees(theta[-1] - theta[-2])),
        "detected": nan,
        "robot_closing": nan,
        "human_closing": nan,
        "robot_speed": float(np.linalg.norm(p1 - p0) / dt),
    }
    if h == 0:
        return out
    h0, h1 = humans[-2], humans[-1]
    d0 = h0 - p0  # robot -> human at T-1
    dd = (h1 - h0) - (p1 - p0)  # change of the relative position over the step
    a = np.sum(dd * dd, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = np.clip(np.where(a > 0.0, -np.sum(d0 * dd, axis=-1) / a, 0.0), 0.0, 1.0)
    gap = np.linalg.norm(d0 + s[:, None] * dd, axis=-1) - float(robot_radius) - r_h
    gap = np.where(np.isfinite(gap), gap, np.inf)
    j = int(np.argmin(gap))
    if not gap[j] < BOUNDARY_TOL:
        return out
    dist = float(np.linalg.norm(d0[j]))
    u = d0[j] / dist if dist > 0.0 else np.array([math.cos(theta[-1]), math.sin(theta[-1])])
    bearing = _wrap_degrees(math.degrees(math.atan2(u[1], u[0]) - theta[-1]))
    sector = next(name for name, lo, hi in COLLISION_SECTORS if abs(bearing) <= hi)
    out.update(
        human=j,
        bearing=bearing,
        sector=sector,
        robot_closing=float(np.dot((p1 - p0) / dt, u)),
        human_closing=float(-np.dot((h1[j] - h0[j]) / dt, u)),
    )
    if detected is not None:
        det = np.asarray(detected, dtype=bool)
        if det.shape != (n_steps + 1, h):
            raise ValueError(f"detected must have shape ({n_steps + 1}, {h}), got {det.shape}")
        out["detected"] = bool(det[-2, j])
    return out


def _wrap_degrees(a: float) -> float:
    """An angle in degrees wrapped to (-180, 180]."""
    a = (float(a) + 180.0) % 360.0 - 180.0
    return 180.0 if a == -180.0 else a


def summarise_collisions(anatomies: Iterable[Mapping]) -> dict:
    """Shares and means over :func:`collision_anatomy` results (the collisions of one model).

    ``n``; ``with_human`` (share that touched a human); over those: ``detected`` (share sensed in
    the last observation, NaN when unknown), ``front`` / ``side`` / ``back`` (shares),
    ``robot_closing`` and ``human_closing`` (means, m/s), ``robot_led`` (share in which the
    robot closed faster than the human), ``robot_speed`` (mean, m/s), ``turn`` (mean absolute
    heading change over the last step, degrees) and ``swerved`` (share that turned by more than
    45 degrees in it). NaN where nothing counts."""
    eps = list(anatomies)
    nan = float("nan")
    hum = [a for a in eps if a["human"] >= 0]

    def share(xs):
        return float(np.mean(xs)) if len(xs) else nan

    det = [float(a["detected"]) for a in hum if _finite(a["detected"])]
    out = {"n": len(eps), "with_human": share([a["human"] >= 0 for a in eps]), "detected": share(det)}
    for name, _, _ in COLLISION_SECTORS:
        out[name] = share([a["sector"] == name for a in hum])
    out["robot_closing"] = share([a["robot_closing"] for a in hum])
    out["human_closing"] = share([a["human_closing"] for a in hum])
    out["robot_led"] = share([a["robot_closing"] > a["human_closing"] for a in hum])
    out["robot_speed"] = share([a["robot_speed"] for a in hum])
    out["turn"] = share([abs(a["turn"]) for a in hum])
    out["swerved"] = share([abs(a["turn"]) > 45.0 for a in hum])
    return out


def _finite(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def aggregate(
    episodes: Iterable[Mapping], success_only: bool = True, keys: Sequence[str] = VALUE_KEYS
) -> dict:
    """Aggregate per-episode metric dicts (one model, one evaluation set).

    Returns a dict with

    * ``SR``, ``CR``, ``TO``: fractions of episodes per outcome (sum to 1), NaN if no episode;
    * ``n_episodes``, ``n_success``, ``n_collision``, ``n_timeout``;
    * for each value key (TL, TT, MD, SC_0.25, ...): the mean over the successful episodes
      (``success_only=False``: over all episodes) that have a finite value, NaN if none, and
      ``n_<key>``, the number of episodes that contributed.
    """
    eps = list(episodes)
    n = len(eps)
    counts = {o: 0 for o in OUTCOMES}
    for m in eps:
        o = m["outcome"]
        if o not in counts:
            raise ValueError(f"unknown outcome {o!r}")
        counts[o] += 1
    nan = float("nan")
    res: dict = {
        "SR": counts["success"] / n if n else nan,
        "CR": counts["collision"] / n if n else nan,
        "TO": counts["timeout"] / n if n else nan,
        "n_episodes": n,
        "n_success": counts["success"],
        "n_collision": counts["collision"],
        "n_timeout": counts["timeout"],
    }
    pool = [m for m in eps if m["outcome"] == "success"] if success_only else eps
    for k in keys:
        vals = [float(m[k]) for m in pool if _finite(m.get(k, nan))]
        res[k] = float(np.mean(vals)) if vals else nan
        res[f"n_{k}"] = len(vals)
    if n and any("collided_with" in m for m in eps):  # several robots (contract.MULTI_ROBOT_METRICS)
        for what in ("human", "robot", "wall"):
            res[f"CR_{what}"] = sum(m.get("collided_with") == what for m in eps) / n
        vals = [float(m["MD_robot"]) for m in pool if _finite(m.get("MD_robot", nan))]
        res["MD_robot"] = float(np.mean(vals)) if vals else nan
        res["n_MD_robot"] = len(vals)
    return res


def aggregate_common_success(
    per_model: Mapping[str, Sequence[Mapping]], keys: Sequence[str] = VALUE_KEYS
) -> dict:
    """The value metrics of several models over the episodes that *every* one of them succeeded
    in (a paired comparison on one evaluation set).

    The paper's social metrics are means over each model's own successful episodes, so a model
    that fails the hard episodes is averaged over easier ones: a lower success rate alone can
    raise its mean minimum distance. Restricted to the episodes all models succeeded in, every
    model is measured on the same crowds.

    ``per_model`` maps a model name to its per-episode metric dicts (``run_suite``'s
    ``episodes``: each with ``episode``, ``robot``, ``outcome`` and the value keys), all from the
    same episode set (same seed and count). Returns ``{"n_common", "n_episodes", "common"
    (sorted (episode, robot) pairs), "models": {name: {key: mean over the common episodes with
    a finite value (NaN if none), "n_<key>": count}}}``.
    """
    if len(per_model) < 2:
        raise ValueError(f"a common-success comparison needs at least 2 models, got {len(per_model)}")
    succeeded: dict[str, set] = {}
    by_key: dict[str, dict] = {}
    reference = None
    for name, eps in per_model.items():
        table = {}
        for m in eps:
            if m["outcome"] not in OUTCOMES:
                raise ValueError(f"unknown outcome {m['outcome']!r}")
            table[(int(m["episode"]), int(m.get("robot", 0)))] = m
        if reference is None:
            reference = (name, set(table))
        elif set(table) != reference[1]:
            raise ValueError(
                f"models {reference[0]!r} and {name!r} were not evaluated on the same episodes "
                f"({len(reference[1])} against {len(table)} (episode, robot) pairs, "
                f"{len(reference[1] ^ set(table))} differ)"
            )
        by_key[name] = table
        succeeded[name] = {k for k, m in table.items() if m["outcome"] == "success"}
    common = sorted(set.intersection(*succeeded.values()))
    models = {}
    for name, table in by_key.items():
        res: dict = {}
        for k in keys:
            vals = [float(table[c][k]) for c in common if _finite(table[c].get(k, math.nan))]
            res[k] = float(np.mean(vals)) if vals else math.nan
            res[f"n_{k}"] = len(vals)
        models[name] = res
    return {"n_common": len(common), "n_episodes": len(reference[1]), "common": common, "models": models}


def paired_bootstrap(
    reference: Sequence[Mapping],
    model: Sequence[Mapping],
    keys: Sequence[str] = VALUE_KEYS,
    n_boot: int = 2000,
    level: float = 0.95,
    seed: int = 0,
) -> dict:
    """Model minus reference on one evaluation set, with percentile bootstrap intervals over
    episodes (a paired test for one training seed).

    ``reference`` / ``model``: per-episode metric dicts of the same episode set (``episode``,
    ``robot``, ``outcome`` and the value keys), paired by (episode, robot). ``SR``: the difference
    of success rates over every pair; each key of ``keys``: the difference of its means over the
    pairs both succeeded in with a finite value in both (as :func:`aggregate_common_success`).
    The pairs are resampled with replacement ``n_boot`` times (one draw of pairs per key, the
    same generator ``seed``), and the interval is the ``(1 - level) / 2`` and ``(1 + level) / 2``
    quantiles of the resampled differences. Returns ``{key: {"delta", "lo", "hi", "n"}}`` (NaN
    with ``n`` 0 where no pair qualifies); a difference whose interval excludes 0 is one the
    episodes of this seed resolve.
    """
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must lie in (0, 1), got {level}")
    # stored evaluations write NaN as null
    if n_boot < 1:
        raise ValueError(f"n_boot must be >= 1, got {n_boot}")
    ref = {(int(m["episode"]), int(m.get("robot", 0))): m for m in reference}
    mod = {(int(m["episode"]), int(m.get("robot", 0))): m for m in model}
    if set(ref) != set(mod):
        raise ValueError(
            f"paired_bootstrap needs the same episode set: {len(set(ref) ^ set(mod))} (episode, robot) "
            "pairs are in only one of the two"
        )
    pairs = sorted(ref)
    rng = np.random.default_rng(seed)
    q = ((1.0 - level) / 2.0, (1.0 + level) / 2.0)
    nan = float("nan")

    def interval(a: np.ndarray, b: np.ndarray) -> dict:
        n = len(a)
        if n == 0:
            return {"delta": nan, "lo": nan, "hi": nan, "n": 0}
        d = b - a
        idx = rng.integers(0, n, size=(n_boot, n))
        boot = d[idx].mean(axis=1)
        lo, hi = np.quantile(boot, q)
        return {"delta": float(d.mean()), "lo": float(lo), "hi": float(hi), "n": n}

    ok = np.array([[ref[p]["outcome"] == "success", mod[p]["outcome"] == "success"] for p in pairs], float)
    ok = ok.reshape(-1, 2)
    out = {"SR": interval(ok[:, 0], ok[:, 1])}
    both = [p for p in pairs if ref[p]["outcome"] == "success" and mod[p]["outcome"] == "success"]
    for k in keys:
        vals = [(_number(ref[p].get(k)), _number(mod[p].get(k))) for p in both]
        vals = [(a, b) for a, b in vals if _finite(a) and _finite(b)]
        arr = np.array(vals, float).reshape(-1, 2)
        out[k] = interval(arr[:, 0], arr[:, 1])
    return out


def _number(x) -> float:
    """A metric value as a float: missing or null (a stored NaN) is NaN."""
    return float("nan") if x is None else float(x)
