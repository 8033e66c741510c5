"""Evaluation along training: every snapshot of a run (``train.snapshot_every``) on the shared
episode set, as a learning curve of the paper's metrics (``multiprox snapshots``).

A run folder's snapshots are ``RUN/snapshots/update_NNNNNN.pt`` (model only); its ``final.pt``
is the last point when it is newer than the last snapshot. Each evaluation is cached next to the
file it evaluated (``RUN/snapshots/eval/update_NNNNNN-e{EPISODES}-s{SEED}.json``; final.pt uses
the sweep's cache, ``RUN/eval/sweep-e{EPISODES}-s{SEED}.json``), keyed by the file's sha256, so
reruns, sweeps and fresh clones reuse them.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np

from multiprox.contract import SNAPSHOT_METRICS, run_group
from multiprox.eval.cache import eval_cache_path, evaluate_checkpoint, overrides_tag
from multiprox.eval.metrics import aggregate
from multiprox.eval.runner import check_run_overrides
from multiprox.config import load_config
from multiprox.mappo.checkpoint import load_checkpoint
from multiprox.utils import atomic_write_text
from multiprox.mappo.run_folder import CONFIG, EVAL, FINAL, SNAPSHOTS, snapshot_update


def snapshot_files(run_dir: str | os.PathLike) -> list[tuple[int, Path]]:
    """``(update, path)`` of a run's snapshots in update order, then final.pt when it is newer
    than the last snapshot (its update read from the checkpoint)."""
    run = Path(run_dir)
    snaps = []
    folder = run / SNAPSHOTS
    if folder.is_dir():
        for p in folder.iterdir():
            u = snapshot_update(p.name)
            if u is not None:
                snaps.append((u, p))
    snaps.sort()
    final = run / FINAL
    if final.is_file():
        u = int(load_checkpoint(final)["update"])
        if not snaps or u > snaps[-1][0]:
            snaps.append((u, final))
    return snaps


def evaluate_snapshots(
    run_dir: str | os.PathLike,
    episodes: int,
    seed: int,
    device: str = "cpu",
    progress=None,
    overrides: dict | None = None,
) -> list[dict]:
    """Per snapshot of ``run_dir`` (:func:`snapshot_files`): ``update``, ``env_steps``, ``file``,
    ``cached`` and the ``aggregate`` of its evaluation on (episodes, seed), with the run's config
    and evaluation ``overrides`` (``env.*`` / ``eval.*`` keys as for ``multiprox eval --set``;
    their evaluations are cached apart, :func:`~multiprox.eval.cache.overrides_tag`)."""
    overrides = dict(overrides or {})
    check_run_overrides(overrides)
    tag = overrides_tag(overrides)
    run = Path(run_dir)
    files = snapshot_files(run)
    if not files:
        raise FileNotFoundError(
            f"{run} has no snapshots (train.snapshot_every) and no {FINAL}: nothing to evaluate"
        )
    cfg = load_config(run / CONFIG) if (run / CONFIG).is_file() else None
    out = []
    for update, path in files:
        if path.name == FINAL:
            cache = eval_cache_path(run, episodes, seed, tag)
        else:
            cache = path.parent / EVAL / f"{path.stem}-e{episodes}-s{seed}{tag}.json"
        if cfg is None:
            cfg = load_config(load_checkpoint(path)["config"])
        run_cfg = load_config(cfg, overrides) if overrides else cfg
        data, cached = evaluate_checkpoint(path, cache, run_cfg, episodes, seed, device)
        steps = update * cfg.train.num_worlds * cfg.train.rollout_steps
        out.append(
            {
                "update": update,
                "env_steps": steps,
                "file": str(path),
                "cached": cached,
                "aggregate": data["aggregate"],
            }
        )
        if progress is not None:
            progress(out[-1])
    return out


def snapshot_curves(
    run_dirs: Sequence[str | os.PathLike],
    episodes: int,
    seed: int,
    metrics: Sequence[str] = SNAPSHOT_METRICS,
    device: str = "cpu",
    progress=None,
    overrides: dict | None = None,
) -> dict[str, dict]:
    """Group the runs by name without the seed; per group the env steps every seed has a
    snapshot at (``env_steps``), ``n_seeds``, per metric the per-seed values ``(n_seeds, len)``
    and their ``mean`` / ``std`` (population std, as the sweep tables), and the per-run points."""
    groups: dict[str, list] = {}
    for d in run_dirs:
        name = Path(os.path.normpath(os.fspath(d))).name
        groups.setdefault(run_group(name), []).append(
            (name, evaluate_snapshots(d, episodes, seed, device, progress, overrides))
        )
    out = {}
    for g, runs in groups.items():
        common = sorted(set.intersection(*(set(p["env_steps"] for p in pts) for _, pts in runs)))
        per_metric = {}
        for m in metrics:
            rows = []
            for _, pts in runs:
                by_x = {p["env_steps"]: p["aggregate"].get(m) for p in pts}
                rows.append([np.nan if by_x[x] is None else float(by_x[x]) for x in common])
            a = np.array(rows, dtype=float).reshape(len(runs), len(common))
            with warnings.catch_warnings():  # a metric undefined for every seed at a point: NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                mean, std = np.nanmean(a, axis=0), np.nanstd(a, axis=0)
            per_metric[m] = {"per_seed": a.tolist(), "mean": mean.tolist(), "std": std.tolist()}
        out[g] = {
            "env_steps": common,
            "n_seeds": len(runs),
            "runs": {name: pts for name, pts in runs},
            "metrics": per_metric,
        }
    return out


def print_progress(p: dict) -> None:
    state = "cached" if p["cached"] else "evaluated"
    print(f"{p['file']}: {state}, update {p['update']}, SR={p['aggregate'].get('SR')}", flush=True)


def unknown_metric(metrics: Sequence[str]) -> str | None:
    """What is wrong with the first of ``metrics`` that is not an aggregate metric (``'X' is not
    an aggregate metric (one of ...)``), or None when all are."""
    known = sorted(aggregate([]))  # the metrics and their counts
    bad = [m for m in metrics if m not in known]
    return f"{bad[0][:40]!r} is not an aggregate metric (one of {', '.join(known)})" if bad else None


def snapshot_report(
    run_dirs: Sequence[str | os.PathLike],
    out: str,
    episodes: int,
    seed: int,
    metrics: Sequence[str] = SNAPSHOT_METRICS,
    device: str = "cpu",
    title: str | None = None,
    overrides: dict | None = None,
    progress=print_progress,
) -> str:
    """``multiprox snapshots``: :func:`snapshot_curves` drawn into the figure ``out`` and written
    to ``out`` with ``.json``; returns the JSON file's name."""
    from multiprox.eval.plots import plot_snapshot_curves  # matplotlib (import time)

    data = snapshot_curves(run_dirs, episodes, seed, metrics, device, progress, overrides)
    plot_snapshot_curves(data, out, metrics, title)
    out_json = str(Path(out).with_suffix(".json"))
    doc = {"episodes": episodes, "seed": seed, "groups": data}
    if overrides:
        doc["overrides"] = overrides
    atomic_write_text(out_json, json.dumps(doc, indent=1))
    return out_json
