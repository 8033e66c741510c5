"""The model zoo: trained policies shipped inside the package, loadable by name.

    multiprox zoo                                   # list the entries
    multiprox eval --policy zoo:attngraph-small-rp-cc15-2e6
    policy, cfg = load_policy("zoo:attngraph-small-rp-cc15-2e6")   # multiprox.mappo.checkpoint

Each entry is a model-only checkpoint ``NAME.pt`` next to this file (the network's weights, its
constructor arguments and the run's resolved config; no optimizer or rollout state, so a few
hundred kB) and a record in ``index.json``: what it is (network, preset, reward, scenario, crowd,
training budget, seed), the command that trained it, the run folder it came from, the sha256 of
its file, and its evaluation on the shared episode set. ``docs/zoo.md`` lists them.

:func:`multiprox.zoo.publish.export` turns a finished run folder into an entry (``multiprox zoo
export RUN NAME``); this module is the look-up only (it imports nothing above
:mod:`multiprox.utils`, so :mod:`multiprox.mappo.checkpoint` resolves ``zoo:NAME`` through it). The
file is checked against the sha256 of its index entry whenever it is loaded by name
(:func:`resolve`: ``load_policy("zoo:NAME")``, ``multiprox eval --policy zoo:NAME``), and by its
checkpoint checksum on every load; :func:`verify` checks every entry. An export writes nothing
until its checks and its evaluation have passed.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from multiprox.contract import HEADLINE_METRICS, ZOO_METRICS
from multiprox.utils import file_sha256

ZOO_DIR = Path(__file__).resolve().parent
INDEX = "index.json"
PREFIX = "zoo:"
MAX_BYTES = 1_000_000  # an entry ships with the package: model weights only, at most 1 MB
NAME_PATTERN = re.compile(r"^[a-z0-9][a-z0-9.+-]*$")
EVAL_KEYS = ZOO_METRICS  # the metrics an entry records of its evaluation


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
    if not NAME_PATTERN.match(e["name"]) or e["file"] != f"{e['name']}.pt":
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


def table(zoo_dir: str | Path = ZOO_DIR) -> str:
    """The zoo as a markdown table (what ``multiprox zoo`` prints)."""
    rows = [
        "| name | network | reward | scenario | humans | steps | "
        + " | ".join(HEADLINE_METRICS)
        + " | description |",
        "|:--|:--|:--|:--|--:|--:|" + "--:|" * len(HEADLINE_METRICS) + ":--|",
    ]
    for e in entries(zoo_dir).values():
        ev = e.evaluation

        def f(k, ev=ev):
            return f"{ev[k]:.2f}" if isinstance(ev.get(k), (int, float)) else "–"

        rows.append(
            f"| {e.name} | {e.network} {e.preset} | {e.reward} | {e.scenario} | {e.num_humans} | "
            f"{e.total_steps:.0e} | {' | '.join(f(m) for m in HEADLINE_METRICS)} | {e.description} |"
        )
    return "\n".join(rows)
