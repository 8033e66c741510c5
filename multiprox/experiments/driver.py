"""A whole sweep, from an experiment file to its tables: what ``multiprox sweep`` does.

    plan = plan_sweep("potential_weight", out="results/potential_weight")
    code = run_sweep(plan, backend="local")    # 0 done, 1 a run failed, 3 runs busy, 128+N a signal

:func:`plan_sweep` expands the grid and picks the folders and the evaluation episode set;
:func:`run_sweep` reuses what the run folders already hold (complete runs with a cached
evaluation), trains and evaluates the rest (:func:`multiprox.experiments.sweep.run_local` or
Ray), records every run's state in ``sweep.json`` as it goes, writes the tables and figures, and
reports on stdout / stderr. Bad input (the experiment, ``--set``, a Ray request) is a
:class:`~multiprox.config.ConfigError`.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from multiprox.config import CONFIG_DIR, ConfigError, parse_overrides
from multiprox.contract import HEADLINE_METRICS
from multiprox.experiments.grid import Experiment, ExperimentError, Run, expand, load_experiment
from multiprox.experiments.sweep import (
    Manifest,
    cached_result,
    execute_run,
    failed_result,
    make_task,
    run_local,
    write_outputs,
)
from multiprox.mappo.run_folder import ERROR, run_state
from multiprox.mappo.stop import signal_name, stop_on_signals, stop_requested


def resolve_experiment_path(arg: str) -> str:
    """An existing file as given, else ``configs/experiments/ARG`` or ``ARG.yaml`` there."""
    if os.path.exists(arg):
        return arg
    root = CONFIG_DIR / "experiments"
    for cand in (root / arg, root / f"{arg}.yaml"):
        if cand.is_file():
            return str(cand)
    return arg


def parse_set(items: list[str]) -> dict[str, Any]:
    """``--set key=value`` items, parsed as ``multiprox train`` and ``eval`` parse them
    (:func:`multiprox.config.parse_overrides`: ``3e-4`` is a number), errors as ExperimentError."""
    try:
        return parse_overrides(items)
    except ConfigError as e:
        raise ExperimentError(str(e)) from None


def fmt(v) -> str:
    """A metric for a progress line: two decimals, ``-`` when missing or not finite."""
    return "-" if v is None or not math.isfinite(float(v)) else f"{float(v):.2f}"


@dataclass
class SweepPlan:
    """An expanded experiment: its runs, the selected ones, their folders, the episode set."""

    exp: Experiment
    runs: list[Run]
    selected: list[Run]
    out_dir: Path
    run_dirs: dict[str, Path]
    episodes: int
    eval_seed: int
    argv: list[str] = field(default_factory=list)

    def task(self, r: Run, quiet: bool) -> dict:
        return make_task(r, self.run_dirs[r.name], self.episodes, self.eval_seed, self.exp.eval_device, quiet)


def plan_sweep(
    experiment: str,
    overrides: Sequence[str] = (),
    steps: int | None = None,
    out: str | None = None,
    only: Sequence[str] = (),
    episodes: int | None = None,
    eval_seed: int | None = None,
    argv: Sequence[str] = (),
) -> SweepPlan:
    """Expand ``experiment`` (a file, or a name in ``configs/experiments/``) with ``overrides``
    and ``steps``; ``only``: the runs whose name contains any of these substrings. The sweep
    folder is ``out``, else the experiment's ``output.dir`` (with ``-steps<N>`` for ``steps``);
    run folders are ``<sweep>/runs/NAME`` or the experiment's shared ``output.runs``."""
    exp = load_experiment(resolve_experiment_path(experiment))
    runs = expand(exp, parse_set(list(overrides)), steps=steps)
    selected = [r for r in runs if not only or any(s in r.name for s in only)]
    if only and not selected:
        raise ExperimentError(f"no run name contains {' or '.join(map(repr, only))} (e.g. {runs[0].name})")
    suffix = f"-steps{steps}" if steps else ""
    out_dir = Path(out or (exp.out_dir + suffix))
    # run folders: <sweep>/runs, or the experiment's output.runs (shared between experiments)
    runs_root = out_dir / "runs" if (out or not exp.runs_dir) else Path(exp.runs_dir + suffix)
    if eval_seed is None:
        eval_seed = exp.eval_seed if exp.eval_seed is not None else runs[0].config.eval.seed
    return SweepPlan(
        exp=exp,
        runs=runs,
        selected=selected,
        out_dir=out_dir,
        run_dirs={r.name: runs_root / r.name for r in runs},
        episodes=episodes or exp.eval_episodes or runs[0].config.eval.episodes,
        eval_seed=eval_seed,
        argv=list(argv),
    )


def dry_run(plan: SweepPlan) -> int:
    """List the selected runs (one line each, with their folder's state); train nothing."""
    for r in plan.selected:
        print(f"{r.name}  [{run_state(plan.run_dirs[r.name])}]  {r.describe()}")
    print(
        f"# {len(plan.selected)} of {len(plan.runs)} runs of {plan.exp.name}; sweep folder "
        f"{plan.out_dir}; eval {plan.episodes} episodes, seed {plan.eval_seed}; nothing trained (--dry-run)",
        file=sys.stderr,
    )
    return 0


def run_sweep(plan: SweepPlan, backend: str = "local", workers: int = 1, address: str | None = None) -> int:
    """Train, evaluate and tabulate ``plan``; returns the exit code of ``multiprox sweep``: 0 all
    selected runs done, 1 a run failed, 3 some runs busy in another process, 128 + N stopped by
    signal N (SIGTERM / SIGINT: no further run starts, the running ones checkpoint)."""
    quiet = backend == "ray" or workers > 1
    plan.out_dir.mkdir(parents=True, exist_ok=True)
    meta = {
        "sweep_dir": str(plan.out_dir),
        "backend": backend,
        "argv": plan.argv,
        "eval": {"episodes": plan.episodes, "seed": plan.eval_seed},
    }
    manifest = Manifest(plan.out_dir / "sweep.json", plan.exp, plan.runs, plan.run_dirs, meta)
    results, pending = _reuse_finished(plan, manifest, quiet)
    print(
        f"multiprox sweep {plan.exp.name}: {len(plan.runs)} runs, {len(plan.selected)} selected, "
        f"{len(plan.selected) - len(pending)} already done, {len(pending)} to run "
        f"({backend}); folder {plan.out_dir}",
        flush=True,
    )
    stopped = None
    if pending:
        # SIGTERM / SIGINT: no further run starts, the running ones checkpoint and stop (in a pool
        # every worker is told), then the tables are written from what is done
        with stop_on_signals():
            _execute(plan, pending, results, manifest, backend, workers, address)
            stopped = stop_requested()
    for r in plan.runs:  # runs other processes finished meanwhile (busy here, or outside --only)
        if results.get(r.name, {}).get("status") in (None, "busy"):
            hit = cached_result(plan.task(r, quiet))
            if hit is not None:
                results[r.name] = hit
    out = write_outputs(plan.exp, plan.runs, results, plan.out_dir, plan.episodes, plan.eval_seed)
    if out["markdown"]:
        print("\n" + out["markdown"])
    return _report(plan, results, out, stopped)


def _reuse_finished(plan: SweepPlan, manifest: Manifest, quiet: bool) -> tuple[dict, list]:
    """The results of runs that need no work (complete, same config, evaluation cached), and
    the tasks of the selected runs that do; runs outside the selection are reported with what
    their folders hold."""
    results: dict[str, dict] = {}
    pending = []
    for r in plan.selected:
        t = plan.task(r, quiet)
        hit = cached_result(t)
        if hit is not None:
            results[r.name] = hit
            manifest.set(r.name, status="done", trained="skipped", evaluated="cached")
        else:
            pending.append(t)
    selected_names = {r.name for r in plan.selected}
    for r in plan.runs:  # runs outside --only: report (and tabulate) what their folders already hold
        if r.name in selected_names:
            continue
        hit = cached_result(plan.task(r, quiet))
        if hit is not None:
            results[r.name] = hit
            manifest.set(r.name, status="done", trained="skipped", evaluated="cached")
        else:
            manifest.data["runs"][r.name]["status"] = "not_selected"
    manifest.write()
    return results, pending


def _execute(plan, pending, results, manifest, backend, workers, address) -> None:
    """Run the pending tasks on the backend, recording each start and result."""
    done_count = [0]

    def on_start(task, status="running"):
        manifest.update(task["name"], status=status, started=time.strftime("%Y-%m-%dT%H:%M:%S"))

    def on_result(task, res):
        done_count[0] += 1
        results[task["name"]] = res
        manifest.update(
            task["name"],
            **{k: v for k, v in res.items() if k != "aggregate"},
            finished=time.strftime("%Y-%m-%dT%H:%M:%S"),
        )
        _print_result(f"[{done_count[0]}/{len(pending)}] {task['name']}", res)

    if backend == "ray":
        from multiprox.experiments.ray_backend import run_ray  # optional: ray

        try:
            run_ray(
                pending,
                on_result,
                execute_run,
                failed_result,
                address=address,
                resources=plan.exp.resources,
                num_cpus=workers if workers > 1 else None,
                on_start=on_start,
            )
        except RuntimeError as e:  # ray missing, impossible resource request
            raise ConfigError(str(e)) from None
    else:
        run_local(pending, on_result, workers=workers, on_start=on_start)


def _print_result(head: str, res: dict) -> None:
    if res["status"] == "done":
        a = res["aggregate"] or {}
        secs = res["train_seconds"]
        tr = res["trained"] + (f" {secs:.1f}s" if secs is not None else "")
        shown = " ".join(f"{m}={fmt(a.get(m))}" for m in HEADLINE_METRICS)
        print(f"{head}: trained {tr}, eval {res['evaluated']}: {shown}", flush=True)
    elif res["status"] == "busy":
        print(f"{head}: left to another process: {res['error']}", flush=True)
    elif res["status"] == "interrupted":
        print(f"{head}: {res['error']}", file=sys.stderr, flush=True)
    else:
        print(f"{head}: FAILED in {res['stage']}: {res['error']}", file=sys.stderr, flush=True)


def _report(plan: SweepPlan, results: dict, out: dict, stopped: int | None) -> int:
    """The closing lines and the exit code."""
    selected = plan.selected
    status = {n: results.get(n, {}).get("status") for n in (r.name for r in selected)}
    if stopped is not None:
        left = [n for n, st in status.items() if st not in ("done", "busy")]
        print(
            f"multiprox sweep: stopped by {signal_name(stopped)}: {len(left)} of {len(selected)} runs "
            "not finished (the running ones saved a checkpoint); rerun the same command to go on",
            file=sys.stderr,
        )
        return 128 + stopped
    failed = [n for n, st in status.items() if st not in ("done", "busy")]
    busy = [n for n, st in status.items() if st == "busy"]
    print(
        f"wrote {plan.out_dir}/results.json, table.{{csv,md,tex}}"
        + (f", {', '.join(out['figures'])}" if out["figures"] else "")
        + ", sweep.json"
    )
    if busy:
        print(
            f"multiprox sweep: {len(busy)} of {len(selected)} runs are being trained by another "
            f"process ({', '.join(busy)}): rerun this command when it is done to tabulate them",
            file=sys.stderr,
        )
    if failed:
        print(f"multiprox sweep: {len(failed)} of {len(selected)} runs FAILED:", file=sys.stderr)
        for n in failed:
            res = results.get(n, {})
            where = plan.run_dirs[n] / ERROR
            hint = f" (see {where})" if where.is_file() else ""
            print(f"  {n}: {res.get('stage')}: {res.get('error')}{hint}", file=sys.stderr)
        return 1
    return 3 if busy else 0
