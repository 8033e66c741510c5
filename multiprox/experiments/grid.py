"""Experiment files and their expansion into runs.

An experiment file (``configs/experiments/*.yaml``) names a base config, a grid of dotted config
keys, the training seeds, the evaluation episode set, the output layout and the figure to make.
:func:`load_experiment` reads and validates it (errors name the offending key);
:func:`expand` turns it into :class:`Run` objects, one per grid point and seed, each with a
deterministic readable name (``circle_crossing-attngraph-proxemic-s0``), the overrides that make
it, its validated :class:`~multiprox.config.Config`, and its group key (the name without the seed:
the runs a table row or a curve point averages over).

The schema (see ``docs/experiments.md`` for the full reference)::

    name: table1                      # optional, default: the file's stem
    description: "..."                # optional
    base: ../paper/{env.scenario}_{policy.network}_{reward.social}.yaml
                                      # a config file (relative to this file; {key} fields are
                                      # filled from the run's values) or an inline mapping
    overrides: {train.num_worlds: 16} # optional dotted overrides for every run
    grid:                             # ordered; the run name follows this order
      env.scenario: [circle_crossing, corridor]   # an axis: dotted key -> list of values
      network:                                    # a zip group: keys advance together
        policy.network: [attngraph, multisoc]
        env.num_robots: [1, 3]
      reward.social: [base, distance, velocity, proxemic]
    seeds: [0, 1, 2]                  # or an int n (seeds 0..n-1)
    eval: {episodes: 100, seed: 10000, device: cpu}
    output:
      dir: runs/experiments/table1    # sweep folder (relative to the working directory)
      runs: runs/paper                # optional: where the run folders go (default DIR/runs)
      name: "{env.scenario}-{network}-{reward.social}"   # optional run-name template
    figure: {kind: table}             # table | curves | heatmaps (see FigureSpec)
    resources: {num_cpus: 1, num_gpus: auto, max_retries: 1}   # Ray task requests
"""

from __future__ import annotations

import copy
import itertools
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from multiprox.config import Config, ConfigError, load_config, load_yaml, sub_section
from multiprox.contract import AGGREGATE_METRICS, CURVE_METRICS, METRIC_FILE_NAMES

__all__ = [
    "Axis",
    "Experiment",
    "ExperimentError",
    "FigureSpec",
    "Run",
    "check_config_key",
    "expand",
    "format_value",
    "load_experiment",
]


class ExperimentError(ConfigError):
    """An experiment file is malformed; the message names the key (``grid.env.num_humans``)."""


TOP_KEYS = (
    "name",
    "description",
    "base",
    "overrides",
    "grid",
    "seeds",
    "eval",
    "output",
    "figure",
    "resources",
)
EVAL_KEYS = ("episodes", "seed", "device")
OUTPUT_KEYS = ("dir", "runs", "name")
FIGURE_KINDS = ("table", "curves", "heatmaps")
FIGURE_KEYS = {
    "table": ("kind", "title"),
    "curves": ("kind", "title", "x", "series", "facet", "metrics", "xlabel", "reference"),
    "heatmaps": ("kind", "title", "rows", "cols", "facet"),
}
RESOURCE_KEYS = ("num_cpus", "num_gpus", "memory_gb", "max_retries")
DEFAULT_CURVE_METRICS = CURVE_METRICS
#: metric names accepted in ``figure.metrics`` besides the keys: the file spelling (``SC045``)
METRIC_ALIASES = {file_name: key for key, file_name in METRIC_FILE_NAMES.items()}
_FIELD = re.compile(r"\{([^{}]*)\}")
_UNSAFE = re.compile(r"[^A-Za-z0-9._=+-]+")


# ----------------------------------------------------------------------------------------------
# data
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Axis:
    """One dimension of the grid: a single dotted key, or a zip group of keys whose value lists
    advance together (``network: {policy.network: [attngraph, multisoc], env.num_robots: [1, 3]}``).
    ``values[i]`` holds one value per key."""

    name: str  # the dotted key, or the zip group's name
    keys: tuple[str, ...]
    values: tuple[tuple[Any, ...], ...]

    @property
    def is_zip(self) -> bool:
        return len(self.keys) > 1 or self.name != self.keys[0]

    def label(self, i: int) -> Any:
        """The value that stands for point ``i`` in names and figures (a zip group's first key)."""
        return self.values[i][0]


@dataclass(frozen=True)
class FigureSpec:
    """What the sweep draws besides the table.

    * ``table``: only the Table I layout (``table.{csv,md,tex}``, always written);
    * ``curves``: ``metrics`` (default SR, MD, SC_0.45, TTC) against the axis ``x``, mean and a
      std band over seeds, one curve per value of ``series``, one figure per value of ``facet``;
    * ``heatmaps``: SR and MD over ``rows`` (FOV aperture, degrees) x ``cols`` (sensing range),
      one figure per value of ``facet``.

    ``x``, ``series``, ``facet``, ``rows`` and ``cols`` name grid axes (a dotted key or a zip
    group's name). For ``curves``, ``reference`` (a mapping ``{dotted key: value}``, e.g.
    ``{reward.social: base}``) takes the runs it matches out of the curves and draws them as a
    flat mean ± std band on every panel; ``x`` may then also be a key inside a zip group (the
    lambda of a ``reward`` group zipping ``reward.social`` with ``reward.proxemic.lam``), its
    points being the values the other runs have."""

    kind: str = "table"
    title: str | None = None
    x: str | None = None
    series: str | None = None
    facet: str | None = None
    metrics: tuple[str, ...] = DEFAULT_CURVE_METRICS
    xlabel: str | None = None
    rows: str | None = None
    cols: str | None = None
    reference: tuple[tuple[str, Any], ...] | None = None


@dataclass
class Experiment:
    name: str
    source: str  # the file it came from, or "<dict>"
    base: Any  # a path template (str) or an inline mapping
    axes: list[Axis]
    seeds: list[int]
    overrides: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    eval_episodes: int | None = None
    eval_seed: int | None = None
    eval_device: str = "cpu"
    out_dir: str = ""
    runs_dir: str | None = None  # folder of the run folders; None: <out_dir>/runs
    name_template: str | None = None
    figure: FigureSpec = field(default_factory=FigureSpec)
    resources: dict[str, Any] = field(default_factory=dict)
    root: Path = field(default_factory=Path.cwd)  # folder relative base paths are resolved in

    def axis(self, name: str) -> Axis:
        for a in self.axes:
            if a.name == name or (not a.is_zip and a.keys[0] == name):
                return a
        raise KeyError(name)

    @property
    def num_runs(self) -> int:
        n = len(self.seeds)
        for a in self.axes:
            n *= len(a.values)
        return n


@dataclass
class Run:
    """One training run of an experiment."""

    name: str  # e.g. circle_crossing-attngraph-proxemic-s0
    group: str  # the name without the seed: circle_crossing-attngraph-proxemic
    seed: int
    overrides: dict[str, Any]  # grid values and the seed (what distinguishes this run)
    params: dict[str, Any]  # axis name -> label value (what figures index by)
    config: Config
    base: Any  # the resolved base (a path or a mapping)

    def describe(self) -> str:
        return " ".join(f"{k}={format_value(v)}" for k, v in self.overrides.items())


# ----------------------------------------------------------------------------------------------
# loading and validation
# ----------------------------------------------------------------------------------------------


def _err(source: str, msg: str) -> ExperimentError:
    return ExperimentError(f"{source}: {msg}")


def _check_keys(d: dict, allowed, where: str, source: str) -> None:
    for k in d:
        if k not in allowed:
            raise _err(source, f"unknown key {where + str(k)!r} (known: {', '.join(allowed)})")


def check_config_key(key: str) -> None:
    """Raise :class:`ConfigError` unless ``key`` is a dotted path into :class:`Config` (keys below
    a free-form mapping field such as ``reward.proxemic.zones`` are accepted)."""
    if not isinstance(key, str) or not key or any(not p for p in key.split(".")):
        raise ConfigError(f"{key!r} is not a dotted config key")
    cls: Any = Config
    parts = key.split(".")
    for i, part in enumerate(parts):
        if cls is None:
            return  # below a dict-typed field
        if part not in cls.model_fields:
            raise ConfigError(f"unknown config key {'.'.join(parts[: i + 1])!r}")
        cls = sub_section(cls, part)
    if cls is not None:
        raise ConfigError(f"config key {key!r} is a section, not a value")


def _as_int(v, key, source, minimum=None):
    if isinstance(v, bool) or not isinstance(v, int):
        raise _err(source, f"{key} must be an integer, got {v!r}")
    if minimum is not None and v < minimum:
        raise _err(source, f"{key} must be >= {minimum}, got {v!r}")
    return v


def _values_list(v, key, source, unique: bool = True) -> list:
    if not isinstance(v, list) or not v:
        raise _err(source, f"{key} must be a non-empty list of values, got {v!r}")
    if unique and _has_duplicates(v):
        raise _err(source, f"{key} lists a value twice: {v!r}")
    return v


def _has_duplicates(values) -> bool:
    keyed = [yaml.safe_dump(x, sort_keys=True) for x in values]
    return len(set(keyed)) != len(keyed)


def _parse_grid(grid, source) -> list[Axis]:
    if grid is None:
        return []
    if not isinstance(grid, dict):
        raise _err(source, f"grid must be a mapping of dotted config keys to value lists, got {grid!r}")
    axes: list[Axis] = []
    seen: dict[str, str] = {}
    for name, spec in grid.items():
        where = f"grid.{name}"
        if isinstance(spec, dict):  # a zip group
            if not spec:
                raise _err(source, f"{where} (a zip group) must map dotted keys to value lists")
            lists = {}
            for k, v in spec.items():
                try:
                    check_config_key(k)
                except ConfigError as e:
                    raise _err(source, f"{where}.{k}: {e}") from None
                # a key may repeat a value inside a zip group (base and R_p at several lambdas:
                # social [base, proxemic, proxemic], lam [15, 3, 30]); the points may not
                lists[k] = _values_list(v, f"{where}.{k}", source, unique=False)
            lengths = {k: len(v) for k, v in lists.items()}
            if len(set(lengths.values())) != 1:
                raise _err(
                    source, f"{where}: the lists of a zip group must have the same length, got {lengths}"
                )
            keys = tuple(lists)
            values = tuple(zip(*lists.values()))
            if _has_duplicates([list(p) for p in values]):
                raise _err(
                    source, f"{where} (a zip group) lists a point twice: {[list(p) for p in values]!r}"
                )
            if "." in str(name):
                raise _err(
                    source,
                    f"{where}: a zip group's name must not contain '.' (it would read "
                    "as a config key); e.g. 'network'",
                )
        else:
            try:
                check_config_key(name)
            except ConfigError as e:
                raise _err(source, f"{where}: {e}") from None
            keys = (name,)
            values = tuple((v,) for v in _values_list(spec, where, source))
        for k in keys:
            if k in seen:
                raise _err(source, f"{where}: key {k!r} is already set by grid.{seen[k]}")
            if k == "seed":
                raise _err(source, f"{where}: the seed is not a grid axis; list training seeds under 'seeds'")
            seen[k] = str(name)
        axes.append(Axis(str(name), keys, values))
    return axes


def _parse_seeds(v, source) -> list[int]:
    if v is None:
        return [0]
    if isinstance(v, int) and not isinstance(v, bool):
        if v < 1:
            raise _err(source, f"seeds must be a list of ints or a count >= 1, got {v!r}")
        return list(range(v))
    if not isinstance(v, list) or not v:
        raise _err(source, f"seeds must be a non-empty list of ints or a count, got {v!r}")
    for i, s in enumerate(v):
        _as_int(s, f"seeds[{i}]", source)
    if len(set(v)) != len(v):
        raise _err(source, f"seeds lists a seed twice: {v!r}")
    return list(v)


def _parse_figure(v, axes: list[Axis], source) -> FigureSpec:
    if v is None:
        return FigureSpec()
    if isinstance(v, str):
        v = {"kind": v}
    if not isinstance(v, dict):
        raise _err(source, f"figure must be a mapping with a 'kind', got {v!r}")
    kind = v.get("kind", "table")
    if kind not in FIGURE_KINDS:
        raise _err(source, f"figure.kind must be one of {FIGURE_KINDS}, got {kind!r}")
    _check_keys(v, FIGURE_KEYS[kind], "figure.", source)
    names = {a.name for a in axes} | {a.keys[0] for a in axes if not a.is_zip}

    def axis_ref(key, required):
        ref = v.get(key)
        if ref is None:
            if required:
                raise _err(
                    source,
                    f"figure.{key} is required for figure.kind {kind!r} (a grid axis: {sorted(names)})",
                )
            return None
        if ref not in names:
            raise _err(source, f"figure.{key} must name a grid axis ({sorted(names)}), got {ref!r}")
        return ref

    def numeric(key):
        ref = spec[key]
        ax = next(a for a in axes if a.name == ref or ref in a.keys)
        col = 0 if ref == ax.name else ax.keys.index(ref)
        labels = [vs[col] for vs in ax.values]
        if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in labels):
            raise _err(source, f"figure.{key}: axis {ref!r} must have numeric values, got {labels!r}")

    spec = {"kind": kind, "title": v.get("title")}
    if kind == "curves":
        reference = v.get("reference")
        if reference is not None:
            keys = {k for a in axes for k in a.keys}
            if not isinstance(reference, dict) or not reference:
                raise _err(
                    source, f"figure.reference must be a mapping {{grid key: value}}, got {reference!r}"
                )
            for k, val in reference.items():
                if k not in keys:
                    raise _err(source, f"figure.reference: {k!r} is not a grid key ({sorted(keys)})")
                if not any(val == vs[a.keys.index(k)] for a in axes if k in a.keys for vs in a.values):
                    raise _err(source, f"figure.reference: no grid point has {k} = {val!r}")
            spec["reference"] = tuple(reference.items())
            inner = {k for a in axes if a.is_zip for k in a.keys}
            if v.get("x") in inner - names:
                names = names | {v["x"]}
        spec.update(
            x=axis_ref("x", True),
            series=axis_ref("series", False),
            facet=axis_ref("facet", False),
            xlabel=v.get("xlabel"),
        )
        metrics = v.get("metrics", list(DEFAULT_CURVE_METRICS))
        if not isinstance(metrics, list) or not metrics:
            raise _err(source, f"figure.metrics must be a non-empty list, got {metrics!r}")
        out = []
        for m in metrics:
            m2 = METRIC_ALIASES.get(m, m)
            if m2 not in AGGREGATE_METRICS:
                raise _err(source, f"figure.metrics: unknown metric {m!r} (known: {AGGREGATE_METRICS})")
            out.append(m2)
        spec["metrics"] = tuple(out)
        numeric("x")
        for k in ("x", "series", "facet"):
            for k2 in ("x", "series", "facet"):
                if k < k2 and spec[k] is not None and spec[k] == spec[k2]:
                    raise _err(source, f"figure.{k} and figure.{k2} name the same axis {spec[k]!r}")
    elif kind == "heatmaps":
        spec.update(rows=axis_ref("rows", True), cols=axis_ref("cols", True), facet=axis_ref("facet", False))
        if spec["rows"] == spec["cols"]:
            raise _err(source, "figure.rows and figure.cols must be different axes")
        numeric("rows")
        numeric("cols")
    return FigureSpec(**spec)


def _parse_resources(v, source) -> dict:
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise _err(source, f"resources must be a mapping, got {v!r}")
    _check_keys(v, RESOURCE_KEYS, "resources.", source)
    out = dict(v)
    for k in ("num_cpus", "memory_gb"):
        if k in out and out[k] is not None:
            x = out[k]
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not x > 0:
                raise _err(source, f"resources.{k} must be a number > 0, got {x!r}")
    if "num_gpus" in out and out["num_gpus"] not in (None, "auto"):
        x = out["num_gpus"]
        if isinstance(x, bool) or not isinstance(x, (int, float)) or x < 0:
            raise _err(source, f"resources.num_gpus must be 'auto' or a number >= 0, got {x!r}")
    if "max_retries" in out:
        _as_int(out["max_retries"], "resources.max_retries", source, minimum=0)
    return out


def load_experiment(source: str | Path | dict, root: str | Path | None = None) -> Experiment:
    """Read and validate an experiment (a YAML path or a mapping). Relative ``base`` paths are
    resolved against the file's folder (``root`` for a mapping, default the working directory)."""
    if isinstance(source, dict):
        data = copy.deepcopy(source)
        src = "<experiment>"
        stem = None
        root = Path(root) if root is not None else Path.cwd()
    else:
        path = Path(source)
        if not path.is_file():
            raise ExperimentError(f"experiment file not found: {path}")
        try:
            data = load_yaml(path)  # duplicate keys are errors too
        except ConfigError as e:
            raise ExperimentError(str(e)) from None
        src = str(path)
        stem = path.stem
        root = Path(root) if root is not None else path.resolve().parent
        if not isinstance(data, dict):
            raise _err(src, "an experiment file must hold a mapping at the top level")
    _check_keys(data, TOP_KEYS, "", src)
    name = data.get("name", stem)
    if not isinstance(name, str) or not name or _UNSAFE.search(name):
        raise _err(src, f"name must be a non-empty string of letters, digits and ._=+-, got {name!r}")
    if "base" not in data:
        raise _err(src, "base is required: a config file path or an inline config mapping")
    base = data["base"]
    if not isinstance(base, (str, dict)):
        raise _err(src, f"base must be a config file path or an inline mapping, got {base!r}")
    overrides = data.get("overrides") or {}
    if not isinstance(overrides, dict):
        raise _err(src, f"overrides must be a mapping of dotted keys to values, got {overrides!r}")
    for k in overrides:
        try:
            check_config_key(k)
        except ConfigError as e:
            raise _err(src, f"overrides.{k}: {e}") from None
    axes = _parse_grid(data.get("grid"), src)
    for a in axes:
        for k in a.keys:
            if k in overrides:
                raise _err(src, f"overrides.{k} is also a grid axis (grid.{a.name})")
    seeds = _parse_seeds(data.get("seeds"), src)
    if "seed" in overrides:
        raise _err(src, "overrides.seed: list training seeds under 'seeds'")

    ev = data.get("eval") or {}
    if not isinstance(ev, dict):
        raise _err(src, f"eval must be a mapping, got {ev!r}")
    _check_keys(ev, EVAL_KEYS, "eval.", src)
    episodes = ev.get("episodes")
    if episodes is not None:
        _as_int(episodes, "eval.episodes", src, minimum=1)
    eseed = ev.get("seed")
    if eseed is not None:
        _as_int(eseed, "eval.seed", src)
    device = ev.get("device", "cpu")
    if device not in ("cpu", "cuda"):
        raise _err(src, f"eval.device must be 'cpu' or 'cuda', got {device!r}")

    out = data.get("output") or {}
    if not isinstance(out, dict):
        raise _err(src, f"output must be a mapping, got {out!r}")
    _check_keys(out, OUTPUT_KEYS, "output.", src)
    out_dir = out.get("dir", f"runs/experiments/{name}")
    if not isinstance(out_dir, str) or not out_dir:
        raise _err(src, f"output.dir must be a path, got {out_dir!r}")
    runs_dir = out.get("runs")
    if runs_dir is not None and (not isinstance(runs_dir, str) or not runs_dir):
        raise _err(src, f"output.runs must be a path, got {runs_dir!r}")
    template = out.get("name")
    if template is not None and (not isinstance(template, str) or not template):
        raise _err(src, f"output.name must be a template string, got {template!r}")

    exp = Experiment(
        name=name,
        source=src,
        base=base,
        axes=axes,
        seeds=seeds,
        overrides=dict(overrides),
        description=str(data.get("description") or ""),
        eval_episodes=episodes,
        eval_seed=eseed,
        eval_device=device,
        out_dir=out_dir,
        runs_dir=runs_dir,
        name_template=template,
        figure=_parse_figure(data.get("figure"), axes, src),
        resources=_parse_resources(data.get("resources"), src),
        root=Path(root),
    )
    _check_template_fields(exp)
    return exp


def _field_names(exp: Experiment) -> set[str]:
    names = set()
    for a in exp.axes:
        names.add(a.name)
        names.update(a.keys)
    return names


def _check_template_fields(exp: Experiment) -> None:
    fields = _field_names(exp)
    if exp.name_template is not None:
        for f in _FIELD.findall(exp.name_template):
            if f not in fields:
                raise _err(
                    exp.source,
                    f"output.name: unknown field {{{f}}} (fields: grid axes "
                    f"{sorted(fields)}; the seed is appended as -s<seed>)",
                )
    if isinstance(exp.base, str):
        for f in _FIELD.findall(exp.base):
            if f not in fields | set(exp.overrides):
                raise _err(
                    exp.source,
                    f"base: unknown field {{{f}}} (fields: grid axes and "
                    f"overrides {sorted(fields | set(exp.overrides))})",
                )


# ----------------------------------------------------------------------------------------------
# expansion
# ----------------------------------------------------------------------------------------------


def format_value(v: Any) -> str:
    """A value as it appears in run names and listings: 15.0 -> 15, 0.5 -> 0.5, True -> true."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isfinite(v) and v.is_integer():
            return str(int(v))
        return f"{v:g}"
    if isinstance(v, (list, tuple)):
        return "x".join(format_value(x) for x in v)
    if v is None:
        return "none"
    return str(v)


def _name_part(axis: Axis, i: int) -> str:
    v = axis.label(i)
    s = format_value(v)
    if isinstance(v, str):
        return s
    short = axis.name.split(".")[-1]  # numbers get their key's last component: num_humans10
    return f"{short}{s}"


def _sanitise(s: str) -> str:
    return _UNSAFE.sub("_", s).strip("_") or "run"


def _fill(template: str, values: dict[str, Any]) -> str:
    return _FIELD.sub(lambda m: format_value(values[m.group(1)]), template)


def expand(
    exp: Experiment, extra_overrides: dict[str, Any] | None = None, steps: int | None = None
) -> list[Run]:
    """All runs of ``exp`` in grid order (first axis slowest, seeds fastest), each with a validated
    config. ``extra_overrides`` (e.g. from ``--set``) apply to every run and may not touch a grid
    key; ``steps`` overrides ``train.total_steps``."""
    extra = dict(extra_overrides or {})
    grid_keys = {k: a.name for a in exp.axes for k in a.keys}
    for k in extra:
        if k in grid_keys:
            raise ExperimentError(f"--set {k}: {k} is a grid axis of {exp.name} (grid.{grid_keys[k]})")
        if k == "seed":
            raise ExperimentError("--set seed: the training seeds come from the experiment's 'seeds'")
        try:
            check_config_key(k)
        except ConfigError as e:
            raise ExperimentError(f"--set {k}: {e}") from None
    if steps is not None:
        if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
            raise ExperimentError(f"--steps must be an int >= 1, got {steps!r}")
        extra["train.total_steps"] = steps

    base_cache: dict[str, Config] = {}

    def base_config(base_src, fields) -> tuple[Any, Config]:
        if isinstance(base_src, dict):
            key = "<inline>"
            if key not in base_cache:
                try:
                    base_cache[key] = load_config(base_src)
                except ConfigError as e:
                    raise _err(exp.source, f"base: {e}") from None
            return base_src, base_cache[key]
        path = Path(_fill(base_src, fields))
        if not path.is_absolute():
            path = (exp.root / path).resolve()
        key = str(path)
        if key not in base_cache:
            if not path.is_file():
                raise _err(exp.source, f"base: config file not found: {path}")
            try:
                base_cache[key] = load_config(path)
            except ConfigError as e:
                raise _err(exp.source, f"base {path}: {e}") from None
        return str(path), base_cache[key]

    runs: list[Run] = []
    ranges = [range(len(a.values)) for a in exp.axes]
    for point in itertools.product(*ranges):
        grid_vals: dict[str, Any] = {}
        params: dict[str, Any] = {}
        fields: dict[str, Any] = dict(exp.overrides)
        parts = []
        for a, i in zip(exp.axes, point):
            for k, v in zip(a.keys, a.values[i]):
                grid_vals[k] = v
                fields[k] = v
            params[a.name] = a.label(i)
            fields[a.name] = a.label(i)
            parts.append(_name_part(a, i))
        group = exp.name_template and _fill(exp.name_template, fields) or "-".join(parts) or exp.name
        group = _sanitise(group)
        base_src, base_cfg = base_config(exp.base, fields)
        for seed in exp.seeds:
            name = f"{group}-s{seed}"
            overrides = {**grid_vals, "seed": seed}
            try:
                cfg = load_config(base_cfg, {**exp.overrides, **extra, **overrides})
            except ConfigError as e:
                raise _err(exp.source, f"run {name}: {e}") from None
            runs.append(
                Run(
                    name=name,
                    group=group,
                    seed=seed,
                    overrides=overrides,
                    params=dict(params),
                    config=cfg,
                    base=base_src,
                )
            )
    names: dict[str, Run] = {}
    for r in runs:
        if r.name in names:
            raise _err(
                exp.source,
                f"output.name gives the same run name {r.name!r} to "
                f"{names[r.name].describe()!r} and {r.describe()!r}: "
                "the template must use every grid axis",
            )
        names[r.name] = r
    return runs
