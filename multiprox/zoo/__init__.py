"""The model zoo: trained policies shipped inside the package, loadable by name.

    multiprox zoo                                   # list the entries
    multiprox eval --policy zoo:attngraph-small-rp-cc15-2e6
    policy, cfg = load_policy("zoo:attngraph-small-rp-cc15-2e6")   # multiprox.mappo.checkpoint

Each entry is a model-only checkpoint ``NAME.pt`` next to this file (the network's weights, its
constructor arguments and the run's resolved config; no optimizer or rollout state, so a few
hundred kB) and a record in ``index.json``: what it is (network, preset, reward, scenario, crowd,
training budget, seed), the command that trained it, the run folder it came from, the sha256 of
its file, and its evaluation on the shared episode set. ``docs/zoo.md`` lists them.

:func:`export` turns a finished run folder into an entry (``multiprox zoo export RUN NAME``); the
file is verified by its checkpoint checksum on every load, and :func:`verify` also checks it
against the index.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from multiprox.utils import file_sha256

ZOO_DIR = Path(__file__).resolve().parent
INDEX = "index.json"
PREFIX = "zoo:"
MAX_BYTES = 1_000_000  # an entry ships with the package: model weights only, at most 1 MB
_NAME = re.compile(r"^[a-z0-9][a-z0-9.+-]*$")
_EVAL_KEYS = ("SR", "CR", "TO", "TT", "MD", "SC_0.45", "TTC", "JE")


class ZooError(LookupError):
    """An unknown zoo name, a bad entry name, or a zoo file that does not match its index."""


@dataclass(frozen=True)
class ZooEntry:
    name: str
    file: str
    sha256: str
    description: str
    network: str
    preset: str
    reward: str
    scenario: str
    num_humans: int
    num_robots: int
    crowd: str
    total_steps: int
    seed: int
    command: str
    source: str
    evaluation: dict[str, Any] = field(default_factory=dict)


def is_zoo_spec(spec: object) -> bool:
    return isinstance(spec, str) and spec.startswith(PREFIX)


def entries(zoo_dir: str | Path = ZOO_DIR) -> dict[str, ZooEntry]:
    """The zoo's entries by name (empty when there is no index)."""
    path = Path(zoo_dir) / INDEX
    if not path.is_file():
        return {}
    data = json.loads(path.read_text())
    return {e["name"]: ZooEntry(**e) for e in data.get("entries", [])}


def resolve(spec: str, zoo_dir: str | Path = ZOO_DIR) -> Path:
    """The checkpoint file of ``zoo:NAME`` (or a bare ``NAME``); an unknown name is a
    :class:`ZooError` listing the known ones."""
    name = spec[len(PREFIX) :] if is_zoo_spec(spec) else spec
    known = entries(zoo_dir)
    if name not in known:
        names = ", ".join(sorted(known)) or "none"
        raise ZooError(f"unknown zoo policy {name!r} (known: {names}; see multiprox zoo)")
    return Path(zoo_dir) / known[name].file


def verify(zoo_dir: str | Path = ZOO_DIR) -> list[str]:
    """Every entry's file exists, matches its recorded sha256 and is at most :data:`MAX_BYTES`;
    returns the names checked, raises :class:`ZooError` on the first problem."""
    names = []
    for name, e in entries(zoo_dir).items():
        path = Path(zoo_dir) / e.file
        if not path.is_file():
            raise ZooError(f"zoo entry {name!r}: file {e.file} is missing")
        if file_sha256(path) != e.sha256:
            raise ZooError(f"zoo entry {name!r}: {e.file} does not match the sha256 in {INDEX}")
        if path.stat().st_size > MAX_BYTES:
            raise ZooError(f"zoo entry {name!r}: {e.file} is {path.stat().st_size} bytes (> {MAX_BYTES})")
        names.append(name)
    return names


def _run_evaluation(run_dir: Path, cfg, episodes: int, seed: int, fresh: bool) -> dict[str, Any]:
    """The run's evaluation on the shared episode set (``episodes``, ``seed``) as metric -> value
    plus the episode count and seed: the sweep's cache when it matches ``final.pt``'s bytes,
    otherwise evaluated now (and cached, as a sweep would); ``fresh``: evaluated now, with the
    current code, the cache left alone."""
    from multiprox.experiments.sweep import evaluate_run

    data, _ = evaluate_run(run_dir, cfg, episodes, seed, fresh=fresh)
    agg = data["aggregate"]
    out = {k: agg[k] for k in _EVAL_KEYS if agg.get(k) is not None}
    out["episodes"] = data["episodes"]
    out["eval_seed"] = data["seed"]
    return out


def export(
    run_dir: str | Path,
    name: str,
    description: str,
    command: str,
    zoo_dir: str | Path = ZOO_DIR,
    replace: bool = False,
    episodes: int | None = None,
    eval_seed: int | None = None,
    reevaluate: bool = False,
) -> ZooEntry:
    """Write the final policy of a finished run folder as zoo entry ``name`` (model weights,
    network arguments and config only) and record it in the index. Refuses an unfinished run, a
    bad name, an existing name (unless ``replace``) and a file over :data:`MAX_BYTES`. The entry's
    evaluation is the run's on the shared ``episodes`` / ``eval_seed`` set (default: the run's
    ``eval.episodes`` / ``eval.seed``, the set a sweep evaluates on). ``reevaluate``: evaluate
    with the current code rather than reuse the run's cached evaluation (closed-loop episodes
    are chaotic, so a network change at float rounding level can flip an episode; the entry's
    recorded row must be what the shipped code reproduces)."""
    from multiprox.mappo.checkpoint import FINAL
    from multiprox.utils import FolderLock

    if not _NAME.match(name):
        raise ZooError(f"zoo name {name!r} must be lower-case letters, digits, '.', '+' and '-'")
    run_dir, zoo_dir = Path(run_dir), Path(zoo_dir)
    known = entries(zoo_dir)
    if name in known and not replace:
        raise ZooError(f"zoo entry {name!r} exists (replace=True / --replace to overwrite it)")
    final = run_dir / FINAL
    if not final.is_file():
        raise ZooError(f"{run_dir} has no {FINAL}: only a finished run can join the zoo")
    with FolderLock(run_dir):  # no trainer may extend the run while its weights and evaluation are read
        return _export_locked(
            run_dir, final, name, description, command, zoo_dir, known, episodes, eval_seed, reevaluate
        )


def _export_locked(
    run_dir, final, name, description, command, zoo_dir, known, episodes, eval_seed, reevaluate
):
    from multiprox.config import load_config
    from multiprox.eval.runner import crowd_label
    from multiprox.mappo.checkpoint import load_checkpoint, save_checkpoint
    from multiprox.utils import atomic_write_text

    ckpt = load_checkpoint(final)
    cfg = load_config(ckpt["config"])
    payload = {
        "config": ckpt["config"],
        "network": ckpt["network"],
        "model": ckpt["model"],
        "env_steps": ckpt.get("env_steps"),
        "zoo_name": name,
    }
    zoo_dir.mkdir(parents=True, exist_ok=True)
    path = zoo_dir / f"{name}.pt"
    save_checkpoint(path, payload)
    if path.stat().st_size > MAX_BYTES:
        path.unlink()
        raise ZooError(f"{name}: the model is over {MAX_BYTES} bytes; the zoo ships small policies only")
    entry = ZooEntry(
        name=name,
        file=path.name,
        sha256=file_sha256(path),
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
    )
    known[name] = entry
    index = {"format": "multiprox-zoo", "entries": [asdict(known[n]) for n in sorted(known)]}
    atomic_write_text(zoo_dir / INDEX, json.dumps(index, indent=2) + "\n")
    return entry


def table(zoo_dir: str | Path = ZOO_DIR) -> str:
    """The zoo as a markdown table (what ``multiprox zoo`` prints)."""
    rows = [
        "| name | network | reward | scenario | humans | steps | SR | MD | SC_0.45 | description |",
        "|:--|:--|:--|:--|--:|--:|--:|--:|--:|:--|",
    ]
    for e in entries(zoo_dir).values():
        ev = e.evaluation

        def f(k, ev=ev):
            return f"{ev[k]:.2f}" if isinstance(ev.get(k), (int, float)) else "–"

        rows.append(
            f"| {e.name} | {e.network} {e.preset} | {e.reward} | {e.scenario} | {e.num_humans} | "
            f"{e.total_steps:.0e} | {f('SR')} | {f('MD')} | {f('SC_0.45')} | {e.description} |"
        )
    return "\n".join(rows)
