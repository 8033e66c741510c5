"""The evaluation cache: a checkpoint's evaluation on a seeded episode set, stored next to it
(``RUN/eval/sweep-e<episodes>-s<seed>.json`` for a run's ``final.pt``, beside each snapshot for
``multiprox snapshots``) and reused while the checkpoint's bytes are unchanged (a sha256 stamp,
so a cache stays valid in a fresh clone). Used by the sweep, the zoo export and the snapshot
curves."""

from __future__ import annotations

import hashlib
import json
import os
import time
from pathlib import Path

from multiprox.eval.runner import LearnedPolicy, run_suite
from multiprox.mappo.run_folder import EVAL, FINAL
from multiprox.utils import atomic_write_text, file_sha256, jsonable

EVAL_FORMAT = "multiprox-sweep-eval"


def _policy_for(run_dir: str, device: str):
    return LearnedPolicy(run_dir, device=device)


def _suite(cfg, policy, episodes: int, seed: int) -> dict:
    return run_suite(cfg, policy, episodes=episodes, seed=seed, record=False)


def _stamp(path: Path) -> dict:
    """What an evaluation cache records of the checkpoint it evaluated: its content hash, so the
    cache stays valid in a fresh clone (where every file's mtime is the checkout time)."""
    return {"file": path.name, "size": path.stat().st_size, "sha256": file_sha256(path)}


def _stamp_matches(recorded, path: Path) -> bool:
    """True when ``recorded`` (a cache's ``checkpoint`` field) names the bytes of ``path``. Caches
    written before content hashes (size + mtime) are accepted while the file is untouched."""
    st = path.stat()
    if not isinstance(recorded, dict) or recorded.get("size") != st.st_size:
        return False
    if "sha256" in recorded:
        return recorded["sha256"] == file_sha256(path)
    return recorded.get("mtime_ns") == st.st_mtime_ns


def eval_cache_path(run_dir: str | os.PathLike, episodes: int, seed: int, tag: str = "") -> Path:
    """``RUN/eval/sweep-e<episodes>-s<seed><tag>.json``; ``tag`` tells apart evaluations of one
    checkpoint under different evaluation overrides (:func:`overrides_tag`)."""
    return Path(run_dir) / EVAL / f"sweep-e{episodes}-s{seed}{tag}.json"


def overrides_tag(overrides: dict) -> str:
    """``""`` without overrides (the caches a sweep writes), else ``-o`` and 10 hex digits of
    their sha256: the cache of an evaluation under ``--set`` overrides is its own file."""
    if not overrides:
        return ""
    text = json.dumps(jsonable(overrides), sort_keys=True)
    return "-o" + hashlib.sha256(text.encode()).hexdigest()[:10]


def cached_checkpoint_evaluation(
    ckpt: str | os.PathLike, cache: str | os.PathLike, episodes: int, seed: int
) -> dict | None:
    """The evaluation of checkpoint file ``ckpt`` on (episodes, seed) cached in ``cache``, or None
    when missing or stale (``ckpt`` rewritten since)."""
    p, ckpt = Path(cache), Path(ckpt)
    if not p.is_file() or not ckpt.is_file():
        return None
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    if (
        not isinstance(data, dict)  # valid JSON, but not a cache (null, a list): absent
        or data.get("format") != EVAL_FORMAT
        or data.get("episodes") != episodes
        or data.get("seed") != seed
        or not _stamp_matches(data.get("checkpoint"), ckpt)
    ):
        return None
    return data


def evaluate_checkpoint(
    ckpt: str | os.PathLike,
    cache: str | os.PathLike | None,
    cfg,
    episodes: int,
    seed: int,
    device: str = "cpu",
    fresh: bool = False,
) -> tuple[dict, bool]:
    """Evaluate checkpoint file ``ckpt`` (a run's final.pt, a snapshot) on the seeded episode set,
    through the cache file ``cache`` (None: no cache); returns (data, was_cached). ``fresh``:
    evaluate with the current code even if the cache matches, and leave the cache as it is."""
    hit = None if fresh or cache is None else cached_checkpoint_evaluation(ckpt, cache, episodes, seed)
    if hit is not None:
        return hit, True
    ckpt = Path(ckpt)
    stamp = _stamp(ckpt)
    policy = _policy_for(str(ckpt), device)
    t0 = time.perf_counter()
    out = _suite(cfg, policy, episodes, seed)
    data = {
        "format": EVAL_FORMAT,
        "episodes": episodes,
        "seed": seed,
        "checkpoint": stamp,
        "seconds": round(time.perf_counter() - t0, 2),
        "aggregate": jsonable(out["aggregate"]),
        "per_episode": jsonable(out["episodes"]),
        "collisions": jsonable(out.get("collisions", [])),
    }
    if not fresh and cache is not None:
        atomic_write_text(cache, json.dumps(data, indent=1))
    return data, False


def cached_evaluation(run_dir: str | os.PathLike, episodes: int, seed: int) -> dict | None:
    """The cached evaluation of ``run_dir/final.pt`` on (episodes, seed), or None when missing or
    stale (final.pt rewritten since)."""
    return cached_checkpoint_evaluation(
        Path(run_dir) / FINAL, eval_cache_path(run_dir, episodes, seed), episodes, seed
    )


def evaluate_run(run_dir: str | os.PathLike, cfg, episodes: int, seed: int, **options) -> tuple[dict, bool]:
    """:func:`evaluate_checkpoint` of ``run_dir/final.pt`` through the run's cache file; returns
    (data, was_cached). ``options``: its ``device`` and ``fresh`` (evaluate with the current code
    even if the cache matches, and leave the cache as it is: the numbers a sweep's tables were
    made from)."""
    cache = eval_cache_path(run_dir, episodes, seed)
    return evaluate_checkpoint(Path(run_dir) / FINAL, cache, cfg, episodes, seed, **options)
