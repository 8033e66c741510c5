"""``multiprox sweep EXPERIMENT.yaml``: train every run of an experiment grid that is not complete,
evaluate every run on the experiment's shared episode set, and write the experiment's table and
figures.

Layout of a sweep folder (``output.dir``, or ``--out``)::

    SWEEP/sweep.json                 manifest: every run, its overrides, status, timings, errors
    SWEEP/runs/NAME/                 one trainer run folder per run (config.yaml, checkpoint.pt,
                                     final.pt, progress.csv, summary.json)
    SWEEP/runs/NAME/eval/sweep-e{EPISODES}-s{SEED}.json   cached evaluation of final.pt
    SWEEP/results.json               per-run aggregates, table rows, figure data
    SWEEP/table.{csv,md,tex}         Table I layout, one row per group (run without its seed)
    SWEEP/figures/*.png              curves (metric vs parameter) or SR/MD heatmaps

The run folders, not the manifest, are the truth: a run with ``final.pt`` is complete and is not
trained again; one with ``checkpoint.pt`` (or only the ``config.yaml`` / ``progress.csv`` of a
run killed before its first checkpoint) but no ``final.pt`` was interrupted and is resumed
(``train(cfg, dir, resume=True)``, which restarts a run without a checkpoint from update 0 with
its log truncated); anything else is trained from scratch. An evaluation is
reused when its cache file matches the episode count, the episode seed and the ``final.pt`` it
was computed from (size and mtime). So re-running the same command after a crash, a kill or a
lost cluster node picks up exactly the work that is left.
"""

from __future__ import annotations

import json
import math
import os
import time
import traceback
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path

import numpy as np

from multiprox.config import (
    ConfigError,
    load_config,
    training_settings,
)
from multiprox.experiments.grid import (
    Experiment,
    Run,
    format_value,
)
from multiprox.eval.cache import cached_evaluation, eval_cache_path, evaluate_run  # noqa: F401 (re-exported)
from multiprox.eval.runner import crowd_label, training_variants
from multiprox.eval.tables import NAMES_MD, summarise_seeds, write_tables
from multiprox.mappo.run_folder import ERROR, FINAL, config_mismatch, run_state  # noqa: F401 (re-exported)
from multiprox.mappo.stop import request_stop, signal_name, stop_requested
from multiprox.mappo.trainer import train
from multiprox.utils import MAX_THREADS_ENV, FolderBusyError, FolderLock, atomic_write_text, jsonable

IDENTITY_KEYS = ("env.scenario", "policy.network", "reward.social")
TRAINER_ENV = "MULTIPROX_SWEEP_TRAINER"  # "module:function" to train with something else

# ----------------------------------------------------------------------------------------------
# one run: train (or resume, or skip), then evaluate (or reuse the cached evaluation)
# ----------------------------------------------------------------------------------------------


def _trainer() -> Callable:
    spec = os.environ.get(TRAINER_ENV)
    if spec:
        import importlib

        mod, _, fn = spec.partition(":")
        return getattr(importlib.import_module(mod), fn or "train")
    return train


def make_task(run: Run, run_dir: Path, episodes: int, seed: int, device: str, quiet: bool) -> dict:
    """Everything a worker needs to execute one run (plain, picklable data)."""
    return {
        "name": run.name,
        "group": run.group,
        "run_dir": str(run_dir),
        "config": run.config.to_dict(),
        "episodes": episodes,
        "eval_seed": seed,
        "eval_device": device,
        "quiet": quiet,
    }


def _result(task: dict, **kw) -> dict:
    base = {
        "name": task["name"],
        "status": "failed",
        "stage": None,
        "error": None,
        "traceback": None,
        "trained": None,
        "train_seconds": None,
        "evaluated": None,
        "eval_seconds": None,
        "aggregate": None,
        "summary": None,
        "host": os.uname().nodename,
    }
    base.update(kw)
    return base


def cached_result(task: dict) -> dict | None:
    """The result of a run that needs no work (complete, same config, evaluation cached)."""
    d = task["run_dir"]
    if run_state(d) != "complete" or config_mismatch(d, task["config"]):
        return None
    hit = cached_evaluation(d, task["episodes"], task["eval_seed"])
    if hit is None:
        return None
    return _result(task, status="done", trained="skipped", evaluated="cached", aggregate=hit["aggregate"])


def execute_run(task: dict) -> dict:
    """Train (or resume, or skip) and evaluate one run; never raises for a failure of the run
    itself: the returned dict has ``status`` "done" or "failed" with ``stage``, ``error`` and
    ``traceback``; ``run_dir/error.txt`` holds the traceback of the last failure (except for a
    refused config, which leaves the folder untouched). A run another process is training (its
    folder locked, :class:`~multiprox.utils.FolderLock`) is left to it: status "busy", and its
    folder is not touched."""
    run_dir = Path(task["run_dir"])
    stage = "config"
    t_train = None
    if stop_requested() is not None:  # the sweep is stopping: start nothing
        why = f"not started: stopped by {signal_name(stop_requested())}"
        return _result(task, status="interrupted", error=why)
    try:
        cfg = load_config(task["config"])
        state = run_state(run_dir)
        if state in ("complete", "interrupted"):
            diff = config_mismatch(run_dir, task["config"])
            if diff:
                raise ConfigError(
                    f"run folder {run_dir} holds a {state} run of a different config ("
                    + "; ".join(diff)
                    + "); choose another --out (e.g. a --steps budget gets its "
                    "own folder) or delete that run folder"
                )
        stage = "train"
        if state == "complete":
            trained = "skipped"
        else:
            run_cfg = load_config(cfg, {"train.progress_bar": False}) if task.get("quiet") else cfg
            t0 = time.perf_counter()
            summary = _trainer()(run_cfg, str(run_dir), resume=(state == "interrupted"))
            t_train = round(time.perf_counter() - t0, 2)
            trained = "resumed" if state == "interrupted" else "new"
            if isinstance(summary, dict) and summary.get("stopped_by"):
                return _result(
                    task,
                    status="interrupted",
                    stage="train",
                    error=f"stopped by {summary['stopped_by']} after update {summary.get('updates')} "
                    "(checkpoint saved; rerun the sweep to resume it)",
                    trained=trained,
                    train_seconds=t_train,
                    summary=jsonable(summary),
                )
            if not (run_dir / FINAL).is_file():
                raise RuntimeError(f"the trainer returned without writing {run_dir / FINAL}")
        stage = "eval"
        t0 = time.perf_counter()
        data, was_cached = evaluate_run(
            run_dir, cfg, task["episodes"], task["eval_seed"], device=task.get("eval_device", "cpu")
        )
        (run_dir / ERROR).unlink(missing_ok=True)
        return _result(
            task,
            status="done",
            trained=trained,
            train_seconds=t_train,
            evaluated="cached" if was_cached else "computed",
            eval_seconds=None if was_cached else round(time.perf_counter() - t0, 2),
            aggregate=data["aggregate"],
            summary=jsonable(summary) if trained != "skipped" else None,
        )
    except FolderBusyError as e:  # another process (a second sweep) is training this run
        return _result(task, status="busy", stage=stage, error=str(e))
    except Exception as e:  # noqa: BLE001 -- one run's failure must not stop the sweep
        tb = traceback.format_exc()
        if stage != "config":  # a refused run's folder (maybe a finished run) is left untouched
            try:
                run_dir.mkdir(parents=True, exist_ok=True)
                atomic_write_text(run_dir / ERROR, f"stage: {stage}\n{tb}")
            except OSError:
                pass
        return _result(
            task, stage=stage, error=f"{type(e).__name__}: {e}", traceback=tb, train_seconds=t_train
        )


def failed_result(task: dict, stage: str, exc: BaseException) -> dict:
    """A result for a run whose worker died (pool broken, Ray worker lost, ...)."""
    return _result(
        task,
        stage=stage,
        error=f"{type(exc).__name__}: {exc}",
        traceback="".join(traceback.format_exception(exc)),
    )


# ----------------------------------------------------------------------------------------------
# local backend
# ----------------------------------------------------------------------------------------------


_PARENT_PID: int | None = None


def _init_worker(threads: int, parent: int | None = None) -> None:
    import signal

    import torch

    torch.set_num_threads(threads)
    os.environ[MAX_THREADS_ENV] = str(threads)  # "all cores" (update_threads = 0) means its share
    global _PARENT_PID
    _PARENT_PID = parent

    def on_signal(signum, frame):
        # SIGTERM (from the sweep, or from the kernel when the sweep dies: once per exiting thread
        # of it, so possibly twice) asks the trainer to stop after its update; a SIGINT after a
        # stop request (a second Ctrl-C, or the sweep's second signal) interrupts at once
        if signum == signal.SIGINT and stop_requested() is not None:
            raise KeyboardInterrupt
        if not _BUSY and _parent_gone():  # idle, blocked on the task queue: nothing to save
            os._exit(0)
        if stop_requested() is None:
            request_stop(signum)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    _die_with_parent()


def _die_with_parent() -> None:
    """Linux: the kernel sends this process SIGTERM when its parent dies (the sweep killed with
    SIGKILL): the worker checkpoints and exits instead of training on as an orphan."""
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover -- not Linux
        pass
    if _parent_gone():  # it died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


def _execute_in_worker(task: dict) -> dict:
    """:func:`execute_run` in a pool worker; a worker whose sweep died exits after it (an
    orphan would otherwise wait for work forever)."""
    global _BUSY
    _BUSY = True
    try:
        res = execute_run(task)
    except BaseException:
        if _parent_gone():
            os._exit(1)
        raise
    finally:
        _BUSY = False
    if _parent_gone():
        os._exit(0)
    return res


_BUSY = False  # a pool worker is running a task (else it waits on the task queue)


def _parent_gone() -> bool:
    return _PARENT_PID is not None and os.getppid() != _PARENT_PID


def run_local(
    tasks: list[dict],
    on_result: Callable[[dict, dict], None],
    workers: int = 1,
    on_start: Callable[..., None] | None = None,
) -> None:
    """Execute ``tasks`` in this process (``workers=1``) or in a pool of ``workers`` spawned
    processes (each with ``cpu_count // workers`` torch threads).

    Stopping (:func:`multiprox.mappo.trainer.request_stop`: the sweep command's SIGTERM or
    SIGINT handler): no further run starts; in a pool, every worker is sent SIGTERM, so each
    running trainer checkpoints after its current update and returns (status ``interrupted``),
    and the pool is shut down with its queued runs cancelled; a second signal sends the workers
    SIGINT (they stop at once) and interrupts the sweep. Workers get SIGTERM from the
    kernel if the sweep process dies, so none is orphaned."""
    if workers <= 1 or len(tasks) <= 1:
        for t in tasks:
            if stop_requested() is not None:
                break
            if on_start:
                on_start(t)
            on_result(t, execute_run(t))
        return
    import multiprocessing as mp
    import signal
    import threading
    from concurrent.futures import ProcessPoolExecutor, as_completed

    threads = max(1, (os.cpu_count() or 1) // workers)
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=mp.get_context("spawn"),
        initializer=_init_worker,
        initargs=(threads, os.getpid()),
    )

    def tell_workers(sig=signal.SIGTERM):
        for pid in list(getattr(pool, "_processes", None) or {}):
            try:
                os.kill(pid, sig)
            except OSError:
                pass

    old = {}
    if threading.current_thread() is threading.main_thread():

        def on_signal(signum, frame):
            if stop_requested() is not None:  # a second signal: the workers stop at once too
                tell_workers(signal.SIGINT)
                raise KeyboardInterrupt
            request_stop(signum)
            tell_workers()

        old = {n: signal.signal(n, on_signal) for n in (signal.SIGTERM, signal.SIGINT)}
    try:
        futures = {}
        for t in tasks:
            futures[pool.submit(_execute_in_worker, t)] = t
            if on_start:
                on_start(t, "submitted")
        if stop_requested() is not None:  # a signal came while the pool was starting
            tell_workers()
        for fut in as_completed(futures):
            t = futures[fut]
            if fut.cancelled():
                continue
            try:
                res = fut.result()
            except Exception as e:  # noqa: BLE001 -- the worker process died (BrokenProcessPool)
                res = failed_result(t, "worker", e)
            on_result(t, res)
            if stop_requested() is not None:
                for f in futures:
                    f.cancel()  # the runs not started yet
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        for n, h in old.items():
            signal.signal(n, h)


# ----------------------------------------------------------------------------------------------
# the manifest
# ----------------------------------------------------------------------------------------------


# statuses of runs a process is not working on ("busy": another process is): they never replace
# another process's entry in sweep.json
IDLE_STATUSES = ("pending", "not_selected", "busy")


def _json_kind(x) -> str:
    kinds = {
        type(None): "null",
        bool: "boolean",
        int: "number",
        float: "number",
        str: "string",
        list: "array",
    }
    return kinds.get(type(x), type(x).__name__)


class Manifest:
    """``sweep.json``: the runs of the sweep and their status, rewritten atomically on every
    change (a reader never sees a half-written file).

    Several sweep processes may share a folder: every write happens under a lock on the folder
    and merges the file on disk entry by entry. Every changed entry carries the time ``t`` of
    its change and its writer ``w``; for each run the non-idle entry (any status but
    ``IDLE_STATUSES``) with the latest ``t`` wins, and an idle entry never replaces another
    writer's non-idle one. So each run's
    entry comes from the process that last worked on it; a ``running`` entry left by a killed
    process stays until a process works on that run again (the run folders are the truth)."""

    def __init__(self, path: Path, exp: Experiment, runs: list[Run], run_dirs: dict[str, Path], info: dict):
        self.path = path
        self.data = {
            "format": "multiprox-sweep",
            "experiment": exp.name,
            "source": exp.source,
            "description": exp.description,
            **info,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "updated": None,
            "runs": OrderedDict(),
        }
        for r in runs:
            self.data["runs"][r.name] = {
                "group": r.group,
                "seed": r.seed,
                "overrides": jsonable(r.overrides),
                "dir": str(run_dirs[r.name]),
                "status": "pending",
            }
        self.writer = f"{os.uname().nodename}:{os.getpid()}:{id(self):x}"

    def set(self, run_name: str, /, **kw) -> None:
        """Change a run's entry without writing the file (stamped with the time of the change
        and this manifest's writer id ``w``)."""
        entry = self.data["runs"][run_name]
        entry.update(jsonable(kw))
        entry["t"] = time.time()
        entry["w"] = self.writer

    def update(self, run_name: str, /, **kw) -> None:
        self.set(run_name, **kw)
        self.write()

    def _merge_from_disk(self) -> None:
        try:
            disk = json.loads(self.path.read_text())
        except (OSError, ValueError):
            return
        if not isinstance(disk, dict):
            raise ConfigError(
                f"{self.path} is not a sweep manifest (it holds a JSON {_json_kind(disk)}, not an "
                "object); move it away or delete it (the run folders hold the results) and rerun"
            )
        if disk.get("experiment") != self.data["experiment"] or not isinstance(disk.get("runs"), dict):
            return
        for name, theirs in disk["runs"].items():
            ours = self.data["runs"].get(name)
            if ours is None or not isinstance(theirs, dict) or theirs.get("status") in IDLE_STATUSES:
                continue
            if theirs.get("w") == self.writer:  # our own earlier write: memory is newer
                continue
            if ours["status"] in IDLE_STATUSES or theirs.get("t", 0.0) > ours.get("t", 0.0):
                self.data["runs"][name] = theirs

    def write(self) -> None:
        """Rewrite the manifest, merged with what other sweep processes on the same folder wrote."""
        with FolderLock(self.path.parent, name=f".{self.path.name}.lock", wait=True):
            self._merge_from_disk()
            self.data["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S")
            counts: dict[str, int] = {}
            for r in self.data["runs"].values():
                counts[r["status"]] = counts.get(r["status"], 0) + 1
            self.data["counts"] = counts
            atomic_write_text(self.path, json.dumps(self.data, indent=1))


# ----------------------------------------------------------------------------------------------
# outputs: results.json, the table, the figures
# ----------------------------------------------------------------------------------------------


def _display(v) -> str:
    return NAMES_MD.get(v, format_value(v)) if isinstance(v, str) else format_value(v)


def _row_variants(runs: list[Run]) -> dict[str, str]:
    """Each run's ``variant``: what sets its training apart from the sweep's other runs of the
    same scenario, network and reward (:func:`multiprox.eval.runner.training_variants`, as
    ``multiprox eval`` labels rows: ``lam=3``, ``num_humans=10``)."""
    idents = [
        {"scenario": r.config.env.scenario, "method": r.config.policy.network,
         "reward": r.config.reward.social, "crowd": crowd_label(r.config), "seed": r.seed,
         "run": r.name, "settings": training_settings(r.config)}
        for r in runs
    ]  # fmt: skip
    return dict(zip((r.name for r in runs), training_variants(idents)))


def _metric_stats(aggs: list[dict], metric: str) -> tuple[float, float]:
    vals = np.array([np.nan if a.get(metric) is None else float(a[metric]) for a in aggs], float)
    vals = vals[np.isfinite(vals)]
    if not vals.size:
        return float("nan"), float("nan")
    return float(vals.mean()), float(vals.std())


def _facets(exp: Experiment, name: str | None) -> list:
    if name is None:
        return [None]
    a = exp.axis(name)
    return [a.label(i) for i in range(len(a.values))]


def _axis_labels(exp: Experiment, name: str) -> list:
    a = exp.axis(name)
    return [a.label(i) for i in range(len(a.values))]


def _axis_name(exp: Experiment, ref: str | None) -> str | None:
    return None if ref is None else exp.axis(ref).name


class _Selection:
    """The aggregates of the runs of one figure: by axis values, the reference runs apart."""

    def __init__(self, runs: list[Run], aggs: dict[str, dict], reference):
        self.runs, self.aggs, self.ref = runs, aggs, dict(reference or ())

    def is_ref(self, r: Run) -> bool:
        return bool(self.ref) and all(r.overrides.get(k) == v for k, v in self.ref.items())

    @staticmethod
    def value(r: Run, k: str):
        return r.params[k] if k in r.params else r.overrides[k]

    def __call__(self, **want) -> list[dict]:
        return [
            self.aggs[r.name]
            for r in self.runs
            if r.name in self.aggs
            and not self.is_ref(r)
            and all(k is None or self.value(r, k) == v for k, v in want.items())
        ]

    def reference(self, fk: str | None, fv) -> list[dict]:
        """The reference runs of facet value ``fv``."""
        return [
            self.aggs[r.name]
            for r in self.runs
            if r.name in self.aggs and self.is_ref(r) and (fk is None or self.value(r, fk) == fv)
        ]


def make_figures(exp: Experiment, runs: list[Run], aggs: dict[str, dict], out_dir: Path) -> dict:
    """Draw the experiment's figure (curves or heatmaps) from per-run aggregates; returns the
    plotted numbers (for results.json) keyed by figure file."""
    fig = exp.figure
    if fig.kind == "table":
        return {}
    from multiprox.eval import plots  # matplotlib Figure objects, no pyplot state (import time)

    fdir = out_dir / "figures"
    fdir.mkdir(parents=True, exist_ok=True)
    select = _Selection(runs, aggs, fig.reference)
    data = {}
    if fig.kind == "curves":
        data = _curve_figures(exp, runs, select, fdir, plots)
    elif fig.kind == "heatmaps":
        data = _heatmap_figures(exp, select, fdir, plots)
    return jsonable(data)


def _figure_title(exp: Experiment, fk: str | None, fv) -> str:
    title = exp.figure.title or exp.description or exp.name
    return f"{title} ({_display(fv)})" if fk else title


def _curve_figures(exp: Experiment, runs: list[Run], select: _Selection, fdir: Path, plots) -> dict:
    fig, ref = exp.figure, select.ref
    sk, fk = _axis_name(exp, fig.series), _axis_name(exp, fig.facet)
    try:
        xk = _axis_name(exp, fig.x)
        xs = _axis_labels(exp, xk)
    except KeyError:  # a key inside a zip group: the values the curve runs have, in grid order
        xk = fig.x
        xs = list(dict.fromkeys(r.overrides[xk] for r in runs if not select.is_ref(r)))
    series = _facets(exp, sk)
    curve_label = None
    if ref:
        ref_label = ", ".join(_display(v) for v in ref.values())
        others = {tuple(r.overrides.get(k) for k in ref) for r in runs if not select.is_ref(r)}
        if len(others) == 1:
            curve_label = ", ".join(_display(v) for v in next(iter(others)))
    data = {}
    for fv in _facets(exp, fk):
        metric_curves = {}
        for m in fig.metrics:
            curves = {}
            for sv in series:
                st = [
                    _metric_stats(
                        select(**{xk: x, **({sk: sv} if sk else {}), **({fk: fv} if fk else {})}), m
                    )
                    for x in xs
                ]
                label = _display(sv) if sk else (curve_label or m)
                curves[label] = (np.array([s[0] for s in st]), np.array([s[1] for s in st]))
            if ref:  # the reference runs (of this facet): one flat band
                mean, std = _metric_stats(select.reference(fk, fv), m)
                curves[ref_label] = (np.full(len(xs), mean), np.full(len(xs), std))
            metric_curves[m] = curves
        fname = f"curves_{format_value(fv)}.png" if fk else "curves.png"
        plots.plot_metrics_vs_param(
            xs, metric_curves, str(fdir / fname), xlabel=fig.xlabel or xk, title=_figure_title(exp, fk, fv)
        )
        data[f"figures/{fname}"] = {
            "x": xs,
            "metrics": {
                m: {lab: {"mean": c[0].tolist(), "std": c[1].tolist()} for lab, c in cs.items()}
                for m, cs in metric_curves.items()
            },
        }
    return data


def _heatmap_figures(exp: Experiment, select: _Selection, fdir: Path, plots) -> dict:
    fig = exp.figure
    rk, ck, fk = (_axis_name(exp, fig.rows), _axis_name(exp, fig.cols), _axis_name(exp, fig.facet))
    rows, cols = _axis_labels(exp, rk), _axis_labels(exp, ck)
    data = {}
    for fv in _facets(exp, fk):
        grids = {m: np.full((len(rows), len(cols), 2), np.nan) for m in ("SR", "MD")}
        for i, rv in enumerate(rows):
            for j, cv in enumerate(cols):
                sel = select(**{rk: rv, ck: cv, **({fk: fv} if fk else {})})
                for m, g in grids.items():
                    g[i, j] = _metric_stats(sel, m)
        fname = f"heatmaps_{format_value(fv)}.png" if fk else "heatmaps.png"
        # rows are FOV apertures in degrees; plot_heatmaps takes radians
        angles = [math.radians(float(v)) for v in rows]
        plots.plot_heatmaps(
            angles,
            [float(c) for c in cols],
            grids["SR"][..., 0],
            grids["MD"][..., 0],
            str(fdir / fname),
            sr_std=grids["SR"][..., 1],
            md_std=grids["MD"][..., 1],
            title=_figure_title(exp, fk, fv),
        )
        data[f"figures/{fname}"] = {
            "rows": rows,
            "cols": cols,
            **{m: {"mean": g[..., 0].tolist(), "std": g[..., 1].tolist()} for m, g in grids.items()},
        }
    return data


def write_outputs(
    exp: Experiment, runs: list[Run], results: dict[str, dict], out_dir: Path, episodes: int, seed: int
) -> dict:
    """results.json, table.{csv,md,tex} and figures from the runs that have an aggregate."""
    aggs = {n: r["aggregate"] for n, r in results.items() if r.get("aggregate") is not None}
    groups: OrderedDict[str, list[Run]] = OrderedDict()
    for r in runs:
        groups.setdefault(r.group, []).append(r)
    variants = _row_variants(runs)
    rows = []
    for g, rs in groups.items():
        have = [aggs[r.name] for r in rs if r.name in aggs]
        if not have:
            continue
        r0 = rs[0]
        row = summarise_seeds(
            have,
            scenario=r0.config.env.scenario,
            method=r0.config.policy.network,
            reward=r0.config.reward.social,
        )
        if variants[r0.name]:
            row["variant"] = variants[r0.name]
        row["group"] = g
        rows.append(row)
    title = exp.figure.title or f"{exp.name}: {episodes} episodes (seed {seed}), mean ± std over seeds"
    md = write_tables(rows, str(out_dir), title=title) if rows else ""
    figs = make_figures(exp, runs, aggs, out_dir) if aggs else {}
    doc = {
        "experiment": exp.name,
        "source": exp.source,
        "episodes": episodes,
        "seed": seed,
        "runs": [
            {
                "name": r.name,
                "group": r.group,
                "seed": r.seed,
                "overrides": r.overrides,
                "params": r.params,
                "scenario": r.config.env.scenario,
                "method": r.config.policy.network,
                "reward": r.config.reward.social,
                "status": results.get(r.name, {}).get("status", "missing"),
                "aggregate": aggs.get(r.name),
            }
            for r in runs
        ],
        "rows": rows,
        "figures": figs,
        "missing": [r.name for r in runs if r.name not in aggs],
    }
    atomic_write_text(out_dir / "results.json", json.dumps(jsonable(doc), indent=1))
    return {"markdown": md, "rows": rows, "figures": sorted(figs)}
