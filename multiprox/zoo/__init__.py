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
file is checked against the sha256 of its index entry whenever it is loaded by name
(:func:`resolve`: ``load_policy("zoo:NAME")``, ``multiprox eval --policy zoo:NAME``), and by its
checkpoint checksum on every load; :func:`verify` checks every entry. An export writes nothing
until its checks and its evaluation have passed (:func:`_export_locked`).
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
    # where the entry was exported (CPU, library versions, ATEN_CPU_CAPABILITY / NUMBA_CPU_NAME):
    # what its recorded evaluation was computed with; entries exported before it have none
    provenance: dict[str, Any] | None = None


_STR_FIELDS = ("name", "file", "sha256", "description", "network", "preset", "reward", "scenario")
_STR_FIELDS += ("crowd", "command", "source")
_INT_FIELDS = ("num_humans", "num_robots", "total_steps", "seed")
_OPTIONAL = ("evaluation", "provenance")
_SHA256 = re.compile(r"^[0-9a-f]{64}$")


def _bad_index(path: Path, what: str) -> ZooError:
    return ZooError(f"corrupt zoo index {path}: {what}; restore it (git checkout) or re-export the entries")


def _entry(e: Any, i: int, path: Path) -> ZooEntry:
    """One ``entries`` item of the index, checked field by field."""
    if not isinstance(e, dict):
        raise _bad_index(path, f"entry {i} is a {type(e).__name__}, not an object")
    known = set(_STR_FIELDS) | set(_INT_FIELDS) | set(_OPTIONAL)
    extra = sorted(str(k) for k in e if k not in known)
    if extra:
        raise _bad_index(path, f"entry {i} has unknown key {extra[0][:40]!r}")
    for k in _STR_FIELDS:
        if not isinstance(e.get(k), str):
            raise _bad_index(path, f"entry {i}: {k!r} is missing or not a string")
    for k in _INT_FIELDS:
        if isinstance(e.get(k), bool) or not isinstance(e.get(k), int):
            raise _bad_index(path, f"entry {i}: {k!r} is missing or not an integer")
    if not isinstance(e.get("evaluation", {}), dict):
        raise _bad_index(path, f"entry {i}: 'evaluation' is not an object")
    if not isinstance(e.get("provenance") or {}, dict):
        raise _bad_index(path, f"entry {i}: 'provenance' is not an object")
    if not _NAME.match(e["name"]) or e["file"] != f"{e['name']}.pt":
        raise _bad_index(path, f"entry {i}: bad name or file {e['name'][:40]!r} / {e['file'][:40]!r}")
    if not _SHA256.match(e["sha256"]):
        raise _bad_index(path, f"entry {i} ({e['name']}): 'sha256' is not a hex sha256 digest")
    return ZooEntry(**e)


def is_zoo_spec(spec: object) -> bool:
    return isinstance(spec, str) and spec.startswith(PREFIX)


def entries(zoo_dir: str | Path = ZOO_DIR) -> dict[str, ZooEntry]:
    """The zoo's entries by name (empty when there is no index). A corrupt index (not JSON, the
    wrong shape, a missing or unknown key, a wrong type) is a one-line :class:`ZooError`."""
    path = Path(zoo_dir) / INDEX
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_bytes())
    except (ValueError, UnicodeDecodeError) as e:
        raise _bad_index(path, f"not JSON ({' '.join(str(e).split())[:120]})") from None
    if not isinstance(data, dict) or not isinstance(data.get("entries", []), list):
        raise _bad_index(path, "expected an object with an 'entries' list")
    out: dict[str, ZooEntry] = {}
    for i, e in enumerate(data.get("entries", [])):
        entry = _entry(e, i, path)
        if entry.name in out:
            raise _bad_index(path, f"entry {entry.name!r} is listed twice")
        out[entry.name] = entry
    return out


def resolve(spec: str, zoo_dir: str | Path = ZOO_DIR) -> Path:
    """The checkpoint file of ``zoo:NAME`` (or a bare ``NAME``), checked against the sha256 its
    index records; an unknown name is a :class:`ZooError` listing the known ones, a missing file
    or one that does not match its index a :class:`ZooError` naming the entry and the file."""
    name = spec[len(PREFIX) :] if is_zoo_spec(spec) else spec
    known = entries(zoo_dir)
    if name not in known:
        names = ", ".join(sorted(known)) or "none"
        raise ZooError(f"unknown zoo policy {name[:80]!r} (known: {names}; see multiprox zoo)")
    return _checked_file(known[name], Path(zoo_dir))


def _checked_file(e: ZooEntry, zoo_dir: Path) -> Path:
    path = zoo_dir / e.file
    if not path.is_file():
        raise ZooError(f"zoo entry {e.name!r}: file {path} is missing")
    if file_sha256(path) != e.sha256:
        raise ZooError(
            f"zoo entry {e.name!r}: {path} does not match the sha256 in {zoo_dir / INDEX} "
            "(the file was changed or replaced; restore it or re-export the entry)"
        )
    return path


def verify(zoo_dir: str | Path = ZOO_DIR) -> list[str]:
    """Every entry's file exists, matches its recorded sha256 and is at most :data:`MAX_BYTES`;
    returns the names checked, raises :class:`ZooError` on the first problem."""
    names = []
    for name, e in entries(zoo_dir).items():
        path = _checked_file(e, Path(zoo_dir))
        if path.stat().st_size > MAX_BYTES:
            raise ZooError(f"zoo entry {name!r}: {e.file} is {path.stat().st_size} bytes (> {MAX_BYTES})")
        names.append(name)
    return names


def provenance() -> dict[str, Any]:
    """Where an entry is exported: the CPU model, python / torch / numba / numpy versions and the
    environment variables that pick their CPU kernels (``ATEN_CPU_CAPABILITY``,
    ``NUMBA_CPU_NAME``) when set. Closed-loop episodes are chaotic, so an evaluation reproduces
    bit for bit only with the same kernels."""
    import os
    import platform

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
    known = entries(zoo_dir)  # a corrupt index is refused before any work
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
    """Everything is checked and evaluated before the zoo is touched: the model's bytes are
    built in memory (size check, sha256), the run evaluated, and only then are ``NAME.pt`` and
    ``index.json`` written, each to a temporary file moved into place (the weights first, the
    index right after): a failure or a kill before that point leaves the zoo as it was."""
    import hashlib

    from multiprox.eval.runner import crowd_label
    from multiprox.mappo.checkpoint import checkpoint_bytes, checkpoint_config, load_checkpoint
    from multiprox.utils import atomic_write_bytes, atomic_write_text, remove_stale_temp_files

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
    if len(data) > MAX_BYTES:
        raise ZooError(f"{name}: the model is over {MAX_BYTES} bytes; the zoo ships small policies only")
    path = zoo_dir / f"{name}.pt"
    entry = ZooEntry(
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
    remove_stale_temp_files(zoo_dir, [path.name, INDEX])  # a killed export's leftovers
    known = {**entries(zoo_dir), name: entry}  # re-read: another export may have added one meanwhile
    rows = []
    for n in sorted(known):
        row = asdict(known[n])
        if row.get("provenance") is None:  # an older entry: its record stays as it was
            row.pop("provenance", None)
        rows.append(row)
    index = json.dumps({"format": "multiprox-zoo", "entries": rows}, indent=2) + "\n"
    atomic_write_bytes(path, data)
    atomic_write_text(zoo_dir / INDEX, index)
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
