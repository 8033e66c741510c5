"""Evaluation suites: run fixed, seeded episode sets with a policy and turn them into the paper's
tables and figures.

The episode set. Episode ``i`` of a suite with seed ``S`` is world ``i`` of a batch seeded with
``SeedSequence(S).spawn(n)``; a child's identity depends only on ``(S, i)``, so every model sees
the same episodes and the first 50 episodes of a 100-episode suite are the 50-episode suite. All
episodes run at once as one batch (one policy call per step for all of them); worlds are not
auto-reset, each runs exactly one episode.

With several robots each robot-episode is one sample of the metrics (SR is the fraction of robots
that reached their goal). Social metrics use successful robot-episodes only (paper).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from multiprox.config import (
    CONFIG_DIR,
    Config,
    ConfigError,
    flat_config,
    inactive_sections,
    training_settings,
    without_social_term,
)
from multiprox.env.actions import check_actions
from multiprox.env.orca import compute_velocities
from multiprox.contract import EGO_GXR, EGO_GYR, HIT_NAMES, run_group
from multiprox.env.sensing import rotate_to_frame
from multiprox.env.world import OUTCOME_NAMES, World
from multiprox.eval.metrics import (
    aggregate,
    aggregate_common_success,
    collision_anatomy,
    episode_metrics,
    paired_bootstrap,
    summarise_collisions,
)
from multiprox.eval.tables import format_markdown, summarise_seeds, write_tables
from multiprox.mappo.checkpoint import load_policy, resolve_checkpoint
from multiprox.mappo.run_folder import SNAPSHOTS
from multiprox.utils import atomic_write_text, jsonable
from multiprox import zoo

# ----------------------------------------------------------------------------------------------
# policies: callables (obs, world, first) -> actions (B, K, 2) in the observation frame
# ----------------------------------------------------------------------------------------------


class StraightPolicy:
    """Full speed straight to the goal."""

    name = "straight"

    def __call__(self, obs, world, first):
        g = obs["ego"][..., EGO_GXR : EGO_GYR + 1].astype(np.float64)
        n = np.linalg.norm(g, axis=-1, keepdims=True)
        vp = world.state.robot_vpref[..., None]
        return np.where(n > 1e-9, g / np.maximum(n, 1e-9) * np.minimum(vp, n / world.dt), 0.0)


class OrcaPolicy:
    """The robot driven by ORCA: it sees humans and other robots (and walls) as ORCA agents with
    their current velocities, and assumes they reciprocate (the humans may not see it)."""

    name = "orca"

    def __call__(self, obs, world, first):
        s, e = world.state, world.cfg.env
        B, K, H = world.B, world.K, world.H
        pad = e.orca.radius_pad + e.orca.safety_space
        to_goal = s.robot_goal - s.robot_pos
        dist = np.linalg.norm(to_goal, axis=-1, keepdims=True)
        vp = s.robot_vpref[..., None]
        pref_r = np.where(dist > 1.0, to_goal / np.maximum(dist, 1e-12) * vp, to_goal)
        to_goal_h = s.human_goal - s.human_pos
        dh = np.linalg.norm(to_goal_h, axis=-1, keepdims=True)
        pref_h = np.where(dh > 1.0, to_goal_h / np.maximum(dh, 1e-12) * s.human_vpref[..., None], to_goal_h)
        pos = np.concatenate([s.robot_pos, s.human_pos], axis=1)
        vel = np.concatenate([s.robot_vel, s.human_vel], axis=1)
        pref = np.concatenate([pref_r, pref_h], axis=1)
        rad = np.concatenate([s.robot_radius + pad, s.human_radius + pad], axis=1)
        vmax = np.concatenate([s.robot_vpref, s.human_vpref], axis=1)
        compute = np.zeros((B, K + H), dtype=bool)
        compute[:, :K] = s.robot_active
        neigh = np.concatenate([s.robot_active, np.ones((B, H), dtype=bool)], axis=1)
        params = dataclasses.replace(world.orca_params, max_neighbors=max(K + H - 1, 0))
        v = compute_velocities(
            pos,
            vel,
            pref,
            rad,
            vmax,
            params=params,
            dt=world.dt,
            obstacles=world.obstacles,
            compute_mask=compute,
            neighbor_mask=neigh,
        )
        return rotate_to_frame(v[:, :K], s.robot_frame)


class LearnedPolicy:
    """A trained network from a run directory or checkpoint, deterministic by default."""

    def __init__(self, path, device: str = "cpu", deterministic: bool = True):
        import torch

        self.torch = torch
        self.policy, self.cfg = load_policy(path, device=device)
        if self.cfg.train.torch_threads > 0:  # small matrices: threads cost more than they give
            torch.set_num_threads(self.cfg.train.torch_threads)
        self.device = torch.device(device)
        self.deterministic = deterministic
        self.name = Path(path).name
        self.h = None

    def __call__(self, obs, world, first):
        torch = self.torch
        B, K = world.B, world.K
        N = B * K
        if self.h is None or first.all():
            self.h = self.policy.initial_hidden(N).to(self.device)
        t_obs = {k: torch.as_tensor(v.reshape(N, *v.shape[2:])).to(self.device) for k, v in obs.items()}
        reset = torch.as_tensor(first.reshape(N)).to(self.device)
        with torch.no_grad():  # acting never reads the critic's global state
            out = self.policy.act(t_obs, self.h, reset, deterministic=self.deterministic)
        action, self.h = out[0], out[-1]
        return action.cpu().numpy().reshape(B, K, 2).astype(np.float64)


REFERENCE_POLICIES = {"straight": StraightPolicy, "orca": OrcaPolicy}


# ----------------------------------------------------------------------------------------------
# running a suite
# ----------------------------------------------------------------------------------------------


#: Episodes run as one batch: a suite of more is run in consecutive chunks of this many (the
#: same episodes: episode i keeps its own generator), so the (T + 1, chunk, H, 2) trajectory
#: arrays do not grow with ``episodes``; a suite of at most this many is one batch, as before.
EVAL_CHUNK = 1000
#: Memory kept per robot-episode for the whole suite: its metrics (about 1 kB measured) and their
#: share of ``results.json`` (generous: the estimate only refuses counts far out of reach).
RESULT_BYTES_PER_EPISODE = 4096


def _memory_available() -> int | None:
    """Bytes this process may still allocate: the system's available memory and the address
    space left under ``RLIMIT_AS``, whichever is smaller (None when neither is known)."""
    out = []
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    out.append(int(line.split()[1]) * 1024)
    except (OSError, ValueError, IndexError):
        pass
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft not in (resource.RLIM_INFINITY, -1):
            with open("/proc/self/statm") as f:
                used = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
            out.append(max(soft - used, 0))
    except (ImportError, OSError, ValueError):
        pass
    return min(out) if out else None


def check_episode_count(cfg: Config, episodes: int, record: bool = False) -> None:
    """Refuse (:class:`~multiprox.config.ConfigError`) an episode count whose results cannot fit
    in the memory left: the per-episode metrics are kept for the whole suite (and, with
    ``record``, every trajectory)."""
    if isinstance(episodes, bool) or not isinstance(episodes, (int, np.integer)) or episodes < 1:
        raise ConfigError(f"episodes must be an integer >= 1, got {str(episodes)[:40]}")
    e = cfg.env
    T, K, H = e.time_limit, e.num_robots, e.num_humans
    chunk = min(int(episodes), EVAL_CHUNK)
    per_traj = (T + 1) * (K * (2 * 8 + 8 + H) + H * 2 * 8 * 2)  # robot xy, theta, detected; humans
    need = int(episodes) * K * RESULT_BYTES_PER_EPISODE + chunk * per_traj
    if record:
        need += int(episodes) * per_traj
    avail = _memory_available()
    if avail is not None and need > avail:
        most = max(
            1, int((avail - chunk * per_traj) // (K * RESULT_BYTES_PER_EPISODE + (per_traj if record else 0)))
        )
        raise ConfigError(
            f"{episodes} episodes need about {need / 2**30:.3g} GiB for their results, more than the "
            f"{avail / 2**30:.3g} GiB of memory left; evaluate at most about {most} episodes"
        )


def run_suite(cfg: Config, policy, episodes: int = 100, seed: int = 10_000, record: bool = True) -> dict:
    """Run the seeded episode set with ``policy``. Returns per-robot-episode metrics (plus the
    episode's undiscounted ``return``), the anatomy of every collision
    (:func:`~multiprox.eval.metrics.collision_anatomy`, with its ``episode`` and ``robot``) and,
    when ``record``, the trajectories (for figures).

    The episodes run in chunks of at most :data:`EVAL_CHUNK` worlds (episode ``i`` is world ``i``
    of ``SeedSequence(seed).spawn(episodes)`` whatever the chunk), so memory does not grow with
    ``episodes`` beyond the per-episode results; a count whose results cannot fit is refused
    first (:func:`check_episode_count`)."""
    check_episode_count(cfg, episodes, record)
    per_episode, collisions, trajs = [], [], []
    for start in range(0, int(episodes), EVAL_CHUNK):
        n = min(EVAL_CHUNK, int(episodes) - start)
        ep, col, tr = _run_chunk(cfg, policy, seed, start, n, record)
        per_episode += ep
        collisions += col
        trajs += tr
    return {
        "episodes": per_episode,
        "aggregate": aggregate(per_episode),
        "collisions": collisions,
        "trajectories": trajs,
    }


def _min_robot_distance(robot_xy, end, radius, k: int) -> float:
    """Robot ``k``'s minimum surface distance to the other robots of its world over the steps
    both were in the episode (a robot that finished leaves the world): ``robot_xy (T+1, K, 2)``,
    ``end (K,)`` the step each robot finished at, ``radius (K,)``. NaN without another robot."""
    best = math.inf
    for j in range(robot_xy.shape[1]):
        if j == k:
            continue
        t = int(min(end[k], end[j])) + 1
        d = np.linalg.norm(robot_xy[:t, k] - robot_xy[:t, j], axis=-1) - radius[k] - radius[j]
        best = min(best, float(d.min()))
    return best if math.isfinite(best) else math.nan


def _run_chunk(cfg: Config, policy, seed: int, start: int, n: int, record: bool):
    """Episodes ``start .. start + n - 1`` of the suite seeded ``seed``, as one batch."""
    world = World(cfg, n)
    if start == 0:
        world.seed(seed)  # SeedSequence(seed).spawn(n): children 0 .. n - 1
    else:  # children start .. start + n - 1 of the same SeedSequence(seed)
        kids = (np.random.SeedSequence(seed, spawn_key=(i,)) for i in range(start, start + n))
        world.rngs = [np.random.Generator(np.random.PCG64(c)) for c in kids]
    world.reset()
    B, K, H, T = world.B, world.K, world.H, cfg.env.time_limit
    s = world.state
    robot_xy = np.full((T + 1, B, K, 2), np.nan)
    human_xy = np.full((T + 1, B, H, 2), np.nan)
    human_vel = np.zeros((T + 1, B, H, 2))
    detected = np.zeros((T + 1, B, K, H), dtype=bool)
    robot_theta = np.zeros((T + 1, B, K))
    robot_xy[0], human_xy[0], detected[0] = s.robot_pos, s.human_pos, world.sensed.human_detected
    robot_theta[0] = s.robot_theta
    end = np.full((B, K), T)
    outcome = np.zeros((B, K), dtype=np.int64)
    hit = np.zeros((B, K), dtype=np.int64)  # what a robot that collided hit (contract.Hit)
    first = np.ones((B, K), dtype=bool)
    ret = np.zeros((B, K))  # undiscounted episode return (0 per step once a robot has finished)
    for t in range(1, T + 1):
        obs = world.observations()
        raw = policy(obs, world, first)
        who = f"actions of policy {getattr(policy, 'name', policy)!r}"
        actions = check_actions(raw, None, world.state.robot_active, who=who)
        res = world.step(actions)
        ret += res.reward
        first[:] = False
        s = world.state
        robot_xy[t], human_xy[t], human_vel[t] = s.robot_pos, s.human_pos, s.human_vel
        robot_theta[t] = s.robot_theta
        detected[t] = world.sensed.human_detected
        fin = res.outcome > 0
        end[fin] = t
        outcome[fin] = res.outcome[fin]
        hit[fin] = res.hit[fin]
        if world.episode_done().all():
            break
    per_episode = []
    collisions = []
    trajs = []
    for b in range(B):
        for k in range(K):
            te = int(end[b, k])
            name = OUTCOME_NAMES.get(int(outcome[b, k]), "timeout")
            m = episode_metrics(
                robot_xy[: te + 1, b, k],
                human_xy[: te + 1, b],
                dt=world.dt,
                robot_radius=float(s.robot_radius[b, k]),
                human_radius=s.human_radius[b],
                outcome=name,
                human_vel=human_vel[: te + 1, b],
                ttc_horizon=cfg.eval.ttc_horizon,
            )
            m.update(episode=start + b, robot=k, **{"return": float(ret[b, k])})
            if K > 1:  # several robots: what a collision hit, the closest other robot
                m["collided_with"] = HIT_NAMES.get(int(hit[b, k])) if name == "collision" else None
                m["MD_robot"] = _min_robot_distance(robot_xy[:, b], end[b], s.robot_radius[b], k)
            per_episode.append(m)
            if name == "collision":
                c = collision_anatomy(
                    robot_xy[: te + 1, b, k],
                    human_xy[: te + 1, b],
                    robot_theta[: te + 1, b, k],
                    detected[: te + 1, b, k],
                    dt=world.dt,
                    robot_radius=float(s.robot_radius[b, k]),
                    human_radius=s.human_radius[b],
                )
                collisions.append({"episode": start + b, "robot": k, **c})
        if record:
            trajs.append(_world_record(world, b, robot_xy, human_xy, human_vel, detected, end, outcome))
    return per_episode, collisions, trajs


def _world_record(world, b, robot_xy, human_xy, human_vel, detected, end, outcome) -> dict:
    """World ``b``'s recorded episode for figures: every robot, the humans until the last robot
    finished, what any robot detected; the outcome is ``success`` when every robot succeeded,
    else the first other outcome of robots 0 .. K-1 (``robot_outcomes``: each robot's)."""
    s = world.state
    te = int(end[b].max())
    xy = robot_xy[: te + 1, b]  # the world holds a finished robot where it ended
    names = [OUTCOME_NAMES.get(int(o), "timeout") for o in outcome[b]]
    return {
        "robot_xy": xy[:, 0] if world.K == 1 else xy,
        "human_xy": human_xy[: te + 1, b],
        "human_vel": human_vel[: te + 1, b],
        "detected": detected[: te + 1, b].any(axis=1),
        "goal": s.robot_goal[b, 0].copy() if world.K == 1 else s.robot_goal[b].copy(),
        "robot_radius": float(s.robot_radius[b, 0]) if world.K == 1 else s.robot_radius[b].copy(),
        "human_radius": s.human_radius[b].copy(),
        "outcome": next((n for n in names if n != "success"), "success"),
        "robot_outcomes": names,
        "walls": [np.asarray(w) for w in world.walls],
        "dt": world.dt,
        "fov_range": world.fov_range,
        "fov_angle": world.fov_angle,
    }


# ----------------------------------------------------------------------------------------------
# the eval command
# ----------------------------------------------------------------------------------------------


def crowd_label(cfg: Config) -> str:
    """The crowd a config's humans make: their model, whether they see the robots and whether they
    change goals at random, e.g. ``orca, blind to robots``, ``social_force, sees robots``,
    ``mixed 0.5 social_force, ...``, ``orca, blind to robots, goal changes p0.5/5s``."""
    e = cfg.env
    model = e.human_model
    if model == "mixed":
        model = f"mixed {e.humans.social_force_fraction:g} social_force"
    label = f"{model}, {'sees robots' if e.robots.visible_to_humans else 'blind to robots'}"
    gc = e.humans.random_goal_change
    if gc.enabled:
        label += f", goal changes p{gc.probability:g}/{gc.period:g}s"
    return label


def evaluate(
    models: list[tuple[dict, Config, object]],
    episodes: int,
    seed: int,
    out_dir: str | None,
    figures: bool = False,
    title: str = "Evaluation",
    paired_against: str | None = None,
) -> tuple[list[dict], str]:
    """Evaluate ``models`` = [(identity {scenario, method, reward, run}, cfg, policy)], group runs
    of the same (scenario, method, reward) and training settings as training seeds (runs that differ
    in other settings, a lambda sweep's for one, form one row each, the reward cell naming what
    differs: :func:`training_variants`), write results and tables.

    Every result names the crowd it met (``crowd``, :func:`crowd_label` of ``cfg``); a learned
    run also the crowd it was trained with (``trained_crowd``, set by the caller). Runs trained
    with another crowd than the one they meet form their own rows, their method labelled
    ``attngraph [trained: orca, blind to robots]``; the title names the crowds met.

    ``paired_against`` (a reward name, e.g. ``base``): also compare every learned model with the
    learned model of that reward and the same evaluation environment, network, training scenario,
    crowd, seed and other training settings (:func:`_pair_key`), over the episodes both succeeded in
    (:func:`paired_by_seed`); a :class:`PairingError` before any episode runs when no such pair
    exists."""
    idents = _identities(models, paired_against)
    results, groups, samples = _run_models(idents, models, episodes, seed, figures)
    crowds = sorted({k[3] for k in groups})
    several = len(crowds) > 1  # runs that met other crowds: name the crowd in the method cell

    rows = [
        {
            **summarise_seeds(
                aggs, scenario=k[0], method=f"{k[1]} [meets: {k[3]}]" if several else k[1], reward=k[2]
            ),
            "crowd": k[3],
            "trained_crowd": k[4],
            **({"variant": k[5]} if k[5] else {}),
        }
        for k, aggs in groups.items()
    ]
    title = f"{title}; crowd: {' | '.join(crowds)}"
    common = common_success_groups(results)
    paired = paired_by_seed(results, paired_against) if paired_against is not None else []
    extra = (
        multi_robot_markdown(rows)
        + paired_markdown(paired)
        + common_success_markdown(common)
        + collisions_markdown(results)
    )
    if not out_dir:
        return rows, format_markdown(rows, title=title) + extra
    os.makedirs(out_dir, exist_ok=True)
    doc = {
        "episodes": episodes,
        "seed": seed,
        "crowds": crowds,
        "runs": results,
        "rows": rows,
        "common_success": common,
        "paired": paired,
    }
    atomic_write_text(os.path.join(out_dir, "results.json"), json.dumps(jsonable(doc), indent=1))
    md = write_tables(rows, out_dir, title=title)
    if extra:  # table.md holds what is printed: the main table and the extra ones
        atomic_write_text(os.path.join(out_dir, "table.md"), md + extra)
    if figures:
        _figures(samples, out_dir)
    return rows, md + extra


def _identities(models: list[tuple[dict, Config, object]], paired_against: str | None) -> list[dict]:
    """Every model's identity with its crowd, environment signature and variant label; a
    :class:`PairingError` when ``paired_against`` pairs nothing."""
    idents = [
        {**ident, "crowd": crowd_label(cfg), "env_signature": env_signature(cfg)} for ident, cfg, _ in models
    ]
    check_unique_models(idents)
    for ident, (_, cfg, _) in zip(idents, models):
        learned = bool(ident.get("learned"))
        ident["settings"] = {**(ident.get("settings") or {}), **_eval_settings(cfg, learned)}
    settings = [ident.get("settings") for ident in idents]
    for ident, variant in zip(idents, training_variants(idents)):
        ident.pop("settings", None)  # in the variant label; not repeated in results.json
        ident.pop("checkpoint_file", None)
        ident["variant"] = variant
    if paired_against is not None and not _seed_pairs(idents, paired_against):
        have = ", ".join(sorted({str(i["reward"]) for i in idents if i.get("learned")})) or "none"
        raise PairingError(
            f"nothing to pair against {paired_against!r}: no learned model has a {paired_against!r} "
            f"run with the same evaluation environment, network, seed and other training settings "
            f"(learned rewards here: {have}){_nearest_difference(idents, settings, paired_against)}"
        )
    return idents


def _run_models(idents, models, episodes: int, seed: int, figures: bool):
    """Run every model's suite: the per-model results, the aggregates grouped into table rows
    (by scenario, method, reward, crowd met, crowd trained with, variant), and one recorded
    sample of trajectories per figure row (``figures``)."""
    results = []
    groups: dict[tuple, list] = defaultdict(list)
    samples: dict[tuple, dict] = {}
    for ident, (_, cfg, policy) in zip(idents, models):
        out = run_suite(cfg, policy, episodes=episodes, seed=seed, record=figures)
        trained = ident.get("trained_crowd")
        method = _method_label(ident["method"], ident["crowd"], trained)
        # the variant tells apart whatever else differs, the evaluated env included
        key = (ident["scenario"], method, ident["reward"], ident["crowd"], trained, ident["variant"])
        groups[key].append(out["aggregate"])
        results.append(
            {
                **ident,
                "aggregate": out["aggregate"],
                "collision_summary": summarise_collisions(out["collisions"]),
                "episodes": out["episodes"],
                "collisions": out["collisions"],
            }
        )
        fig_key = (key[0], key[1], f"{key[2]} [{key[5]}]" if key[5] else key[2])
        if figures and fig_key not in samples and out["trajectories"]:
            samples[fig_key] = out["trajectories"]
    return results, groups, samples


def _method_label(method: str, crowd: str, trained_crowd: str | None) -> str:
    """``method``, or ``method [trained: CROWD]`` for a run that meets another crowd than it was
    trained with."""
    return method if trained_crowd in (None, crowd) else f"{method} [trained: {trained_crowd}]"


def _fmt(x: float, spec: str = ".2f", scale: float = 1.0) -> str:
    """A table cell: ``scale * x`` formatted, an en dash for NaN."""
    return "–" if not math.isfinite(x) else format(scale * x, spec)


def env_signature(cfg: Config) -> str:
    """A short hash of what makes two evaluations comparable episode by episode: the whole
    ``env`` section (scenario, humans, robots, sensing, crowd) and the ``eval`` settings other
    than the episode count and seed (which :func:`evaluate` sets for every model)."""
    ev = {k: v for k, v in cfg.eval.to_dict().items() if k not in ("episodes", "seed")}
    return _digest({"env": cfg.env.to_dict(), "eval": ev})


def _digest(obj) -> str:
    """A short, stable hash of a JSON-able object."""
    blob = json.dumps(obj, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def _value_text(v) -> str:
    """A setting's value in a label: floats as short as they stay exact (3e-4 -> ``0.0003``)."""
    if isinstance(v, float):
        t = format(v, "g")
        return t if float(t) == v else repr(v)
    return str(v)


def _canonical(v) -> str:
    return json.dumps(v, sort_keys=True, default=str)


def _eval_settings(cfg: Config, learned: bool) -> dict:
    """The evaluated config's ``eval.*`` settings (not the episode count or seed, which
    :func:`evaluate` sets for all) and, for a reference policy (no training settings), its
    ``env.*`` ones."""
    flat = flat_config(cfg.to_dict())
    skip = inactive_sections(cfg)
    keep = ("eval.",) if learned else ("eval.", "env.")
    return {
        k: v
        for k, v in flat.items()
        if k.startswith(keep) and k not in ("eval.episodes", "eval.seed")
        and not any(k.startswith(t + ".") for t in skip)
    }  # fmt: skip


def _nearest_difference(idents: Sequence[Mapping], settings: Sequence, against: str) -> str:
    """``; e.g. X and Y differ in k1, k2``: the shared training settings that keep the first
    learned model from the first ``against`` model of its seed ("" when there is none)."""
    learned = [(r, s) for r, s in zip(idents, settings) if r.get("learned")]
    for r, s in learned:
        if r["reward"] == against:
            continue
        for q, t in learned:
            if q["reward"] == against and q.get("seed") == r.get("seed"):
                a, b = without_social_term(s or {}), without_social_term(t or {})
                diff = sorted(k for k in set(a) | set(b) if _canonical(a.get(k)) != _canonical(b.get(k)))
                if diff:
                    more = f" (+{len(diff) - 3} more)" if len(diff) > 3 else ""
                    return f"; e.g. {r['run']} and {q['run']} differ in {', '.join(diff[:3])}{more}"
    return ""


class DuplicateModelError(ValueError):
    """One checkpoint given twice to :func:`evaluate` (it would count as two seeds)."""


def check_unique_models(idents: Sequence[Mapping]) -> None:
    """A :class:`DuplicateModelError` naming the two runs when two learned models resolve to the
    same checkpoint file (a run folder and its ``final.pt``, or one path twice)."""
    seen: dict[str, str] = {}
    for r in idents:
        f = r.get("checkpoint_file")
        if f is None:
            continue
        if f in seen:
            raise DuplicateModelError(f"{seen[f]} and {r['run']} are the same checkpoint ({f}); give it once")
        seen[f] = str(r["run"])


def training_variants(idents: Sequence[Mapping]) -> list[str]:
    """For each model, what sets it apart from the other models of its table row (same scenario,
    method, reward, crowd met and crowd trained with), so that a row pools only seeds of one
    configuration: ``""`` when they all share their ``settings`` (a learned model's
    :func:`multiprox.config.training_settings` and evaluation settings, a reference policy's
    evaluated ``env.*`` and ``eval.*``) and their checkpoint, else what differs: settings as
    ``key=value`` (the key's last part where that is unambiguous; ``lam=3`` for a lambda sweep's
    runs) and, where the checkpoints differ, the checkpoint (``update_000500``, ``final``). Two
    models still alike in all of that and of one seed (two runs of one configuration) are not
    two seeds: each is labelled by its run path."""
    labels = [""] * len(idents)
    rows: dict[tuple, list[int]] = defaultdict(list)
    for i, r in enumerate(idents):
        if r.get("settings") is not None:
            rows[(r["scenario"], r["method"], r["reward"], r["crowd"], r.get("trained_crowd"))].append(i)
    for idx in rows.values():
        sets = [idents[i]["settings"] for i in idx]
        keys = sorted(k for k in set().union(*sets) if len({_canonical(s.get(k)) for s in sets}) > 1)
        short = [k.rsplit(".", 1)[-1] for k in keys]
        names = short if len(set(short)) == len(short) else keys
        tags = [idents[i].get("checkpoint", "final") for i in idx]
        for n, (i, s) in enumerate(zip(idx, sets)):
            parts = [f"{nm}={_value_text(s.get(k))}" for nm, k in zip(names, keys)]
            labels[i] = ", ".join(parts + ([tags[n]] if len(set(tags)) > 1 else []))
        seeds: dict[tuple, list[int]] = defaultdict(list)
        for i in idx:
            seeds[(labels[i], idents[i].get("seed"))].append(i)
        for same in seeds.values():
            if len(same) > 1:
                for i in same:
                    labels[i] = str(idents[i]["run"])
    return labels


def run_name(run: str) -> str:
    """The name of a run as the tables show it: the run folder's name, also when a checkpoint
    file inside it (``final.pt``, ``snapshots/update_*.pt``) or ``.`` was given; ``zoo:NAME`` as
    is."""
    text = str(run)
    if text.startswith("zoo:"):
        return text
    p = Path(text)
    if p.suffix == ".pt":
        p = p.parent.parent if p.parent.name == SNAPSHOTS else p.parent
    return p.name or Path(os.path.abspath(p)).name


def model_label(result: Mapping) -> str:
    """A result's name in the extra tables: its run's name (:func:`run_name`), else
    ``method / reward``."""
    if result.get("run"):
        return run_name(result["run"])
    return f"{result.get('method', '?')} / {result.get('reward', '?')}"


def common_success_groups(results: list[dict]) -> list[dict]:
    """For each evaluation environment (:func:`env_signature`: scenario, crowd, humans, robots,
    sensing, metric settings) met by at least two models, the value metrics of every model there
    over the episodes all of them succeeded in (:func:`aggregate_common_success`): the paired
    comparison that the success-only means of the main table are not. Models whose labels
    coincide are named by their full run path."""
    groups: dict[tuple, list] = defaultdict(list)
    for r in results:
        groups[(r["scenario"], r["crowd"], r["env_signature"])].append(r)
    out = []
    for (scenario, crowd, sig), rs in groups.items():
        if len(rs) < 2:
            continue
        labels = [model_label(r) for r in rs]
        if len(set(labels)) < len(labels):
            labels = [str(r.get("run") or model_label(r)) for r in rs]
        if len(set(labels)) < len(labels):
            labels = [f"{lab} #{i}" for i, lab in enumerate(labels)]
        c = aggregate_common_success({lab: r["episodes"] for lab, r in zip(labels, rs)})
        out.append({"scenario": scenario, "crowd": crowd, "env_signature": sig, **c})
    return out


_COMMON_KEYS = ("TL", "TT", "MD", "SC_0.25", "SC_0.45", "TTC", "JE")


class PairingError(ValueError):
    """``paired_against`` names no usable reference (raised before any episode runs)."""


def _pair_key(r: Mapping) -> tuple:
    """What two runs must share to be paired: the evaluation environment and its crowd, the
    network, where they were trained (scenario and crowd) and every training setting but the
    social term (``shared_signature``: :func:`multiprox.config.training_settings`, shared)."""
    return (r["scenario"], r["method"], r["crowd"], r["env_signature"], r.get("trained_crowd"),
            r.get("trained_scenario"), r.get("shared_signature"))  # fmt: skip


def _group_of(r: Mapping) -> str:
    """A result's run group: its run's name without ``-s<seed>``."""
    return run_group(run_name(r["run"]))


def _seed_pairs(results: list[Mapping], against: str) -> list[tuple[int, int]]:
    """(model index, reference index) of every learned model whose reward is not ``against``
    and the learned ``against`` model with the same :func:`_pair_key` and training seed; two
    such references for one model are a :class:`PairingError`."""
    refs: dict[tuple, int] = {}
    seen: dict[tuple, int] = {}
    for i, r in enumerate(results):
        if not r.get("learned"):
            continue
        k = (_pair_key(r), r["reward"], _group_of(r), r["seed"])
        if k in seen:
            raise PairingError(
                f"{results[seen[k]]['run']} and {r['run']} are the same configuration and seed "
                f"({r['seed']}) evaluated twice; keep one"
            )
        seen[k] = i
        if r["reward"] == against:
            k = (_pair_key(r), r["seed"])
            if k in refs:
                raise PairingError(
                    f"two {against!r} runs with seed {r['seed']} for the same evaluation "
                    f"environment, network and training settings: {results[refs[k]]['run']} and "
                    f"{r['run']}; keep one"
                )
            refs[k] = i
    return [
        (i, refs[(_pair_key(r), r["seed"])])
        for i, r in enumerate(results)
        if r.get("learned") and r["reward"] != against and (_pair_key(r), r["seed"]) in refs
    ]


def paired_by_seed(results: list[dict], against: str, keys: Sequence[str] = _COMMON_KEYS) -> list[dict]:
    """Every learned model against the ``against`` model of its training seed (same
    :func:`_pair_key`), over the episodes both succeeded in (:func:`aggregate_common_success`),
    with each seed's differences and their bootstrap intervals over episodes
    (:func:`paired_bootstrap`: ``SR`` over all episodes, ``keys`` over the common successes),
    then summarised per (scenario, method, crowds, reward, run group: the run folder's name
    without ``-s<seed>``, so the lambdas of a sweep stay apart) over the seeds: for each key the
    means of the reference and the model values and of their per-seed difference (model minus
    reference) with its population std, over the seeds where both values are finite."""
    groups: dict[tuple, list] = defaultdict(list)
    for i, j in _seed_pairs(results, against):
        r, ref = results[i], results[j]
        c = aggregate_common_success({"reference": ref["episodes"], "model": r["episodes"]}, keys)
        groups[(_pair_key(r), r["reward"], _group_of(r))].append(
            {
                "seed": r["seed"],
                "run": r["run"],
                "reference_run": ref["run"],
                "n_common": c["n_common"],
                "n_episodes": c["n_episodes"],
                "reference": c["models"]["reference"],
                "model": c["models"]["model"],
                "bootstrap": paired_bootstrap(ref["episodes"], r["episodes"], keys),
            }
        )
    out = []
    nan = float("nan")
    for (k, reward, group), pairs in groups.items():
        summary = {}
        for m in keys:
            both = [(p["reference"][m], p["model"][m]) for p in pairs]
            both = [(a, b) for a, b in both if math.isfinite(a) and math.isfinite(b)]
            d = [b - a for a, b in both]
            summary[m] = {
                "reference": float(np.mean([a for a, _ in both])) if both else nan,
                "model": float(np.mean([b for _, b in both])) if both else nan,
                "delta": float(np.mean(d)) if d else nan,
                "delta_std": float(np.std(d)) if d else nan,
                "n_seeds": len(d),
            }
        out.append(
            {
                "scenario": k[0],
                "method": k[1],
                "crowd": k[2],
                "env_signature": k[3],
                "trained_crowd": k[4],
                "reward": reward,
                "group": group,
                "against": against,
                "n_seeds": len(pairs),
                "n_common": [p["n_common"] for p in pairs],
                "pairs": pairs,
                "summary": summary,
            }
        )
    return out


_PAIRED_COLUMNS = ("TT", "MD", "SC_0.25", "SC_0.45", "TTC", "JE")


def paired_markdown(paired: list[dict]) -> str:
    """The table of :func:`paired_by_seed`: reference -> model (mean difference ± std over seeds)."""
    if not paired:
        return ""

    def cell(v: Mapping, n_seeds: int) -> str:
        if not math.isfinite(v["delta"]):
            return "–"
        text = f"{v['reference']:.2f} → {v['model']:.2f} ({v['delta']:+.2f} ± {v['delta_std']:.2f})"
        return text + (f" [{v['n_seeds']} seeds]" if v["n_seeds"] < n_seeds else "")

    against = paired[0]["against"]
    out = [
        "",
        f"Paired against {against}: each run against the {against} run of its training seed, over "
        "the episodes both succeeded in; mean over seeds, and the mean difference ± its std:",
        "",
        "| scenario | method | runs | seeds | common episodes | " + " | ".join(_PAIRED_COLUMNS) + " |",
        "|:--|:--|:--|--:|--:|" + "--:|" * len(_PAIRED_COLUMNS),
    ]
    for g in paired:
        method = _method_label(g["method"], g["crowd"], g["trained_crowd"])
        cells = [cell(g["summary"][m], g["n_seeds"]) for m in _PAIRED_COLUMNS]
        common = ", ".join(str(n) for n in g["n_common"])
        out.append(
            f"| {g['scenario']} | {method} | {g['group']} | {g['n_seeds']} | {common} | "
            + " | ".join(cells)
            + " |"
        )
    return "\n".join(out) + "\n" + paired_intervals_markdown(paired)


def paired_from_results(path: str | os.PathLike, against: str) -> tuple[list[dict], str]:
    """:func:`paired_by_seed` and its tables for a stored evaluation (``results.json`` or
    ``results.json.gz`` of :func:`evaluate`), without evaluating again."""
    import gzip

    path = Path(path)
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as f:
        doc = json.load(f)
    paired = paired_by_seed(doc["runs"], against)
    return paired, paired_markdown(paired)


_INTERVAL_COLUMNS = ("SR", "TT", "MD", "SC_0.45")


def paired_intervals_markdown(paired: list[dict]) -> str:
    """Per seed, model minus reference with its 95 % bootstrap interval over episodes
    (:func:`paired_bootstrap`), and the stated test per group: a seed resolves a difference when
    its interval excludes 0; the group's difference holds when every seed resolves it with the
    same sign (``+3/3`` or ``-3/3``)."""
    if not any("bootstrap" in p for g in paired for p in g["pairs"]):  # stored before it existed
        return ""

    def cell(b: Mapping) -> str:
        if not b["n"]:
            return "–"
        mark = "*" if b["lo"] > 0 or b["hi"] < 0 else ""
        return f"{b['delta']:+.2f} [{b['lo']:+.2f}, {b['hi']:+.2f}]{mark}"

    out = [
        "",
        f"Per seed, model minus {paired[0]['against']} with its 95 % bootstrap interval over episodes "
        "(SR over all episodes, the others over the episodes both succeeded in; * the interval "
        "excludes 0), and per group the seeds whose interval is above / below 0:",
        "",
        "| runs | seed | " + " | ".join(_INTERVAL_COLUMNS) + " |",
        "|:--|--:|" + "--:|" * len(_INTERVAL_COLUMNS),
    ]
    for g in paired:
        pairs = [p for p in g["pairs"] if "bootstrap" in p]
        for p in pairs:
            out.append(
                f"| {g['group']} | {p['seed']} | "
                + " | ".join(cell(p["bootstrap"][k]) for k in _INTERVAL_COLUMNS)
                + " |"
            )
        votes = []
        for k in _INTERVAL_COLUMNS:
            bs = [p["bootstrap"][k] for p in pairs if p["bootstrap"][k]["n"]]
            up, down = sum(b["lo"] > 0 for b in bs), sum(b["hi"] < 0 for b in bs)
            votes.append(f"+{up}/{len(bs)}, -{down}/{len(bs)}")
        out.append(f"| {g['group']} | all | " + " | ".join(votes) + " |")
    return "\n".join(out) + "\n"


def common_success_markdown(groups: list[dict]) -> str:
    """The tables of :func:`common_success_groups`, one per (scenario, crowd)."""
    out = []
    for g in groups:
        out += [
            "",
            f"Over the {g['n_common']} of {g['n_episodes']} episodes every model succeeded in "
            f"({g['scenario']}; {g['crowd']}):",
            "",
        ]
        if not g["n_common"]:
            continue
        out += ["| model | " + " | ".join(_COMMON_KEYS) + " |", "|:--|" + "--:|" * len(_COMMON_KEYS)]
        for name, m in g["models"].items():
            cells = [_fmt(m[k]) for k in _COMMON_KEYS]
            out.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n" if out else ""


def multi_robot_markdown(rows: list[dict]) -> str:
    """Rows with several robots per world, per robot-episode: the outcome rates with collisions
    split by what was hit (human, another robot, a wall), the minimum distances to humans and to
    the other robots and SC_0.45 (mean ± std over seeds); empty when no row has several robots."""
    rows = [r for r in rows if math.isfinite(float(r.get("CR_robot", math.nan)))]
    if not rows:
        return ""

    def cell(r, m, fmt=".2f"):
        v, sd = float(r.get(m, math.nan)), float(r.get(m + "_std", math.nan))
        return _fmt(v, fmt) + (f" ± {_fmt(sd, fmt)}" if r.get("n_seeds", 1) > 1 and math.isfinite(sd) else "")

    out = [
        "",
        "Several robots per world (per robot-episode; CR split by what the robot hit):",
        "",
        "| method | reward | SR | CR | CR human | CR robot | CR wall | TO | MD (m) | MD robot (m) | SC0.45 |",
        "|:--|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for r in rows:
        cells = [cell(r, m) for m in ("SR", "CR", "CR_human", "CR_robot", "CR_wall", "TO", "MD", "MD_robot")]
        out.append(f"| {r['method']} | {r['reward']} | " + " | ".join(cells) + f" | {cell(r, 'SC045')} |")
    return "\n".join(out) + "\n"


def collisions_markdown(results: list[dict]) -> str:
    """A table of how each model's evaluation collisions happened (``collision_summary``), one
    row per model; empty when no model collided."""
    rows = [r for r in results if r["collision_summary"]["n"]]
    if not rows:
        return ""

    def pct(x):
        return _fmt(x, ".0f", 100.0)

    out = [
        "",
        "Collisions (the last step of each collision episode; shares in %, speeds in m/s):",
        "",
        "| model | n | with human | sensed | front | side | back "
        "| robot closing | human closing | robot led | robot speed | turn (deg) | swerved |",
        "|:--|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    several = len({r.get("scenario") for r in rows}) > 1
    for r in rows:
        c = r["collision_summary"]
        name = model_label(r) + (f" ({r.get('scenario')})" if several else "")
        out.append(
            f"| {name} | {c['n']} | {pct(c['with_human'])} | {pct(c['detected'])} | {pct(c['front'])} "
            f"| {pct(c['side'])} | {pct(c['back'])} | {_fmt(c['robot_closing'])} "
            f"| {_fmt(c['human_closing'])} "
            f"| {pct(c['robot_led'])} | {_fmt(c['robot_speed'])} | {_fmt(c['turn'], '.0f')} "
            f"| {pct(c['swerved'])} |"
        )
    return "\n".join(out) + "\n"


def _figures(samples: dict, out_dir: str) -> None:
    from multiprox.eval.plots import animate_episode, plot_trajectories

    by_scenario = defaultdict(dict)
    for (sc, method, reward), trajs in samples.items():
        ok = [t for t in trajs if t["outcome"] == "success"] or trajs
        by_scenario[sc][f"{method} / {reward}"] = ok[0]
    for sc, eps in by_scenario.items():
        plot_trajectories(eps, os.path.join(out_dir, f"trajectories_{sc}.png"))
        first_label, ep = next(iter(eps.items()))
        animate_episode(
            ep,
            os.path.join(out_dir, f"episode_{sc}.gif"),
            fov_range=ep["fov_range"],
            fov_angle=ep["fov_angle"],
        )


def run_identity(cfg: Config, run_dir: str, trained: Config | None = None) -> dict:
    """A learned run's identity; ``trained``: its training config (default ``cfg``)."""
    trained = cfg if trained is None else trained
    return {
        "scenario": cfg.env.scenario,
        "method": cfg.policy.network,
        "reward": cfg.reward.social,
        "run": str(run_dir),
        "seed": cfg.seed,
        "learned": True,
        "trained_crowd": crowd_label(trained),
        "trained_scenario": trained.env.scenario,
        "settings": training_settings(trained),
        "shared_signature": _digest(training_settings(trained, shared=True)),
        **_checkpoint_of(run_dir),
    }


def _checkpoint_of(run: str) -> dict:
    """``checkpoint``: which weights of a run (``final``, ``checkpoint`` for an unfinished run,
    ``update_000500`` for a snapshot); ``checkpoint_file``: the resolved file, to catch one
    model given twice."""
    try:
        f = resolve_checkpoint(run)
    except (OSError, ValueError):
        return {"checkpoint": "final", "checkpoint_file": str(run)}
    tag = "final" if zoo.is_zoo_spec(run) else f.stem  # a zoo entry holds a run's final weights
    return {"checkpoint": tag, "checkpoint_file": os.path.realpath(f)}


# Keys that change a policy's observation or action shapes: a trained run cannot meet them.
SHAPE_KEYS = ("env.num_humans", "env.num_robots")


def check_run_overrides(overrides: dict) -> None:
    """``--set`` keys allowed when evaluating trained runs: ``env.*`` (another crowd, scenario,
    sensing...) except :data:`SHAPE_KEYS`, and ``eval.*``. Anything else is a one-line
    :class:`~multiprox.config.ConfigError`."""
    for k in overrides:
        if k in SHAPE_KEYS:
            raise ConfigError(
                f"--set {k}: a trained run keeps its observation and action shapes, so "
                f"{' and '.join(SHAPE_KEYS)} cannot change when evaluating it"
            )
        if not (k.startswith("env.") or k.startswith("eval.")):
            raise ConfigError(
                f"--set {k}: evaluating a trained run takes env.* overrides (e.g. "
                "env.human_model=social_force) and eval.*; its network, reward and training "
                "settings are those it was trained with"
            )


def default_scenario_configs():
    return [CONFIG_DIR / "circle_crossing.yaml", CONFIG_DIR / "corridor.yaml"]


# ----------------------------------------------------------------------------------------------
# render and quickstart
# ----------------------------------------------------------------------------------------------
