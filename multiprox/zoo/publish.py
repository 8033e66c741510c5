"""Exporting a finished run into the model zoo (``multiprox zoo export RUN NAME``): above the
look-up of :mod:`multiprox.zoo` (it evaluates the run and reads its checkpoint), so that the
look-up stays a leaf that checkpoint loading may use."""

from __future__ import annotations

import hashlib
import json
import os
import platform
from dataclasses import asdict
from pathlib import Path
from typing import Any

from multiprox import zoo
from multiprox.eval.runner import crowd_label
from multiprox.eval.cache import evaluate_run
from multiprox.mappo.checkpoint import FINAL, checkpoint_bytes, checkpoint_config, load_checkpoint
from multiprox.utils import FolderLock, atomic_write_bytes, atomic_write_text, remove_stale_temp_files


def provenance() -> dict[str, Any]:
    """Where an entry is exported: the CPU model, python / torch / numba / numpy versions and the
    environment variables that pick their CPU kernels (``ATEN_CPU_CAPABILITY``,
    ``NUMBA_CPU_NAME``) when set. Closed-loop episodes are chaotic, so an evaluation reproduces
    bit for bit only with the same kernels."""
    cpu = None
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    out: dict[str, Any] = {"cpu": cpu or platform.processor() or platform.machine() or None}
    out["python"] = platform.python_version()
    for mod in ("torch", "numba", "numpy"):
        try:
            out[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 -- not installed
            out[mod] = None
    for var in ("ATEN_CPU_CAPABILITY", "NUMBA_CPU_NAME"):
        if os.environ.get(var):
            out[var] = os.environ[var]
    return out


def _run_evaluation(run_dir: Path, cfg, episodes: int, seed: int, fresh: bool) -> dict[str, Any]:
    """The run's evaluation on the shared episode set (``episodes``, ``seed``) as metric -> value
    plus the episode count and seed: the sweep's cache when it matches ``final.pt``'s bytes,
    otherwise evaluated now (and cached, as a sweep would); ``fresh``: evaluated now, with the
    current code, the cache left alone."""
    data, _ = evaluate_run(run_dir, cfg, episodes, seed, fresh=fresh)
    agg = data["aggregate"]
    out = {k: agg[k] for k in zoo.EVAL_KEYS if agg.get(k) is not None}
    out["episodes"] = data["episodes"]
    out["eval_seed"] = data["seed"]
    return out


def export(
    run_dir: str | Path,
    name: str,
    description: str,
    command: str,
    zoo_dir: str | Path = zoo.ZOO_DIR,
    replace: bool = False,
    episodes: int | None = None,
    eval_seed: int | None = None,
    reevaluate: bool = False,
) -> zoo.ZooEntry:
    """Write the final policy of a finished run folder as zoo entry ``name`` (model weights,
    network arguments and config only) and record it in the index. Refuses an unfinished run, a
    bad name, an existing name (unless ``replace``) and a file over :data:`zoo.MAX_BYTES`. The entry's
    evaluation is the run's on the shared ``episodes`` / ``eval_seed`` set (default: the run's
    ``eval.episodes`` / ``eval.seed``, the set a sweep evaluates on). ``reevaluate``: evaluate
    with the current code rather than reuse the run's cached evaluation (closed-loop episodes
    are chaotic, so a network change at float rounding level can flip an episode; the entry's
    recorded row must be what the shipped code reproduces)."""
    if not zoo.NAME_PATTERN.match(name):
        raise zoo.ZooError(f"zoo name {name!r} must be lower-case letters, digits, '.', '+' and '-'")
    run_dir, zoo_dir = Path(run_dir), Path(zoo_dir)
    known = zoo.entries(zoo_dir)  # a corrupt index is refused before any work
    if name in known and not replace:
        raise zoo.ZooError(f"zoo entry {name!r} exists (replace=True / --replace to overwrite it)")
    final = run_dir / FINAL
    if not final.is_file():
        raise zoo.ZooError(f"{run_dir} has no {FINAL}: only a finished run can join the zoo")
    with FolderLock(run_dir):  # no trainer may extend the run while its weights and evaluation are read
        return _export_locked(
            run_dir, final, name, description, command, zoo_dir, known, episodes, eval_seed, reevaluate
        )


def _export_locked(
    run_dir, final, name, description, command, zoo_dir, known, episodes, eval_seed, reevaluate
):
    """Everything is checked and evaluated before the zoo is touched: the model's bytes are
    built in memory (size check, sha256), the run evaluated, and only then are ``NAME.pt`` and
    ``index.json`` written, each to a temporary file moved into place (the weights first, the
    index right after): a failure or a kill before that point leaves the zoo as it was."""
    ckpt = load_checkpoint(final)
    cfg = checkpoint_config(ckpt, final)
    payload = {
        "config": ckpt["config"],
        "network": ckpt["network"],
        "model": ckpt["model"],
        "env_steps": ckpt.get("env_steps"),
        "zoo_name": name,
    }
    data = checkpoint_bytes(payload)
    if len(data) > zoo.MAX_BYTES:
        raise zoo.ZooError(
            f"{name}: the model is over {zoo.MAX_BYTES} bytes; the zoo ships small policies only"
        )
    path = zoo_dir / f"{name}.pt"
    entry = zoo.ZooEntry(
        name=name,
        file=path.name,
        sha256=hashlib.sha256(data).hexdigest(),
        description=description,
        network=cfg.policy.network,
        preset=cfg.policy.preset,
        reward=cfg.reward.social,
        scenario=cfg.env.scenario,
        num_humans=cfg.env.num_humans,
        num_robots=cfg.env.num_robots,
        crowd=crowd_label(cfg),
        total_steps=int(ckpt.get("env_steps") or cfg.train.total_steps),
        seed=cfg.seed,
        command=command,
        source=str(run_dir),
        evaluation=_run_evaluation(
            run_dir,
            cfg,
            cfg.eval.episodes if episodes is None else episodes,
            cfg.eval.seed if eval_seed is None else eval_seed,
            reevaluate,
        ),
        provenance=provenance(),
    )
    zoo_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_temp_files(zoo_dir, [path.name, zoo.INDEX])  # a killed export's leftovers
    known = {**zoo.entries(zoo_dir), name: entry}  # re-read: another export may have added one meanwhile
    rows = []
    for n in sorted(known):
        row = asdict(known[n])
        if row.get("provenance") is None:  # an older entry: its record stays as it was
            row.pop("provenance", None)
        rows.append(row)
    index = json.dumps({"format": "multiprox-zoo", "entries": rows}, indent=2) + "\n"
    atomic_write_bytes(path, data)
    atomic_write_text(zoo_dir / zoo.INDEX, index)
    return entry
