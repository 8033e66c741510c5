"""Every training recipe of examples/ and the built-in trainer on the same two tasks, same seeds,
same budget: learning curves, wall time, robot steps/s and peak memory, as JSON.

Tasks (circle crossing, 100-step episodes):

* ``a``: 2 robots, no humans, base reward (SB3, single-robot env: 1 robot);
* ``b``: 3 robots (SB3: 1), 5 humans, the proxemic reward R_p (``social: proxemic``).

Recipes (each with its own default hyperparameters; only the task, seed, budget and threads are
set here):

* ``torchrl_mappo``: ``examples/torchrl_mappo.py`` (batched env, 64 worlds, centralised critic);
* ``torchrl_ippo``: ``examples/torchrl_mappo.py --ippo`` (shared local critic);
* ``benchmarl_mappo``: ``examples/benchmarl_task.py`` (BenchMARL MAPPO, batched env, 10 worlds);
* ``rllib_ppo``: ``examples/rllib_ppo.py`` (new API stack PPO, one shared policy, one world);
* ``rllib_ppo_rllib_defaults``: the same with RLlib's GAE lambda 1.0 and ``vf_clip_param`` 10
  (``--lambda 1 --vf-clip 10``, what the recipe ran before it set them);
* ``cleanrl_ppo``: ``examples/cleanrl_supersuit_ppo.py`` (SuperSuit vector env, 8 worlds);
* ``sb3_ppo``: ``examples/sb3_ppo.py`` (single-robot Gymnasium env, 4 envs);
* ``multiprox_train``: ``multiprox.mappo.train`` with ``configs/quickstart.yaml`` (AttnGraph small).

Budget: ``--budget`` robot steps, where a robot step is one robot slot of one env step (an env step
of K robots is K robot steps, whether or not a robot already finished its episode): every recipe
gets ``budget // K`` env steps (SB3, K = 1: ``budget``), rounded by the recipe to whole iterations
(RLlib and the built-in trainer round up, CleanRL down, TorchRL's collector and SB3 to their
batch): the JSON and the tables give the env and robot steps actually run.

Curves: one point per iteration (rollout) of the recipe, over the robot episodes that ended in it
(training episodes, stochastic policy): success rate, collision rate, mean return, against env and
robot steps. ``final``: the same over the last iterations that hold at least ``--last`` robot
episodes. Each recipe runs in its own process (``nice`` it from the shell), with one torch, numba
and OpenMP thread; ``peak_rss_mib`` is that process's ``ru_maxrss`` (RLlib's Ray daemons, separate
processes, are not counted). One JSON file per task, ``OUT/recipes_task_<a|b>.json``, updated
(atomically) after every run: a rerun of a recipe, seed and budget replaces its entry (the figure
shows each recipe and seed at its largest budget).

    nice -n 5 python benchmarks/recipes.py --task a --budget 150000 --seeds 0
    nice -n 5 python benchmarks/recipes.py --task b --recipes torchrl_mappo,rllib_ppo --seeds 0,1
    python benchmarks/recipes.py --plot docs/img/recipes.png   # the figure, from the JSON
    python benchmarks/recipes.py --table                        # the markdown tables

A recipe whose library is not installed is skipped with one line.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import importlib.metadata
import importlib.util
import json
import math
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
DEFAULT_OUT = ROOT / "benchmarks" / "results"

TASKS = {
    "a": {"scenario": "circle_crossing", "robots": 2, "humans": 0, "social": "base", "time_limit": 100},
    "b": {"scenario": "circle_crossing", "robots": 3, "humans": 5, "social": "proxemic", "time_limit": 100},
}
RECIPES = (
    "torchrl_mappo",
    "torchrl_ippo",
    "benchmarl_mappo",
    "rllib_ppo",
    "rllib_ppo_rllib_defaults",
    "cleanrl_ppo",
    "sb3_ppo",
    "multiprox_train",
)
# the import names each recipe needs beyond multiprox's own dependencies
REQUIRES = {
    "torchrl_mappo": ("torchrl", "tensordict"),
    "torchrl_ippo": ("torchrl", "tensordict"),
    "benchmarl_mappo": ("benchmarl", "torchrl", "tensordict"),
    "rllib_ppo": ("ray",),
    "rllib_ppo_rllib_defaults": ("ray",),
    "cleanrl_ppo": ("supersuit",),
    "sb3_ppo": ("stable_baselines3",),
    "multiprox_train": (),
}
VERSIONS = (
    "torch",
    "torchrl",
    "tensordict",
    "benchmarl",
    "ray",
    "supersuit",
    "stable-baselines3",
    "pettingzoo",
)
SINGLE_ROBOT = {"sb3_ppo"}
THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}


def missing_libraries(recipe: str) -> list[str]:
    return [m for m in REQUIRES[recipe] if importlib.util.find_spec(m) is None]


def robots_of(recipe: str, task: str) -> int:
    return 1 if recipe in SINGLE_ROBOT else TASKS[task]["robots"]


def load_example(name: str):
    spec = importlib.util.spec_from_file_location(f"example_{name}", EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # BenchMARL pickles the task class: importable by name
    spec.loader.exec_module(module)
    return module


def _point(env_steps, k, episodes, success, collision, ret) -> dict:
    return {
        "env_steps": int(env_steps),
        "robot_steps": int(env_steps) * k,
        "episodes": int(episodes),
        "success_rate": float(success),
        "collision_rate": float(collision),
        "mean_return": float(ret),
    }


def _env_args(t: dict, seed: int) -> list[str]:
    return [
        "--scenario",
        t["scenario"],
        "--humans",
        str(t["humans"]),
        "--social",
        t["social"],
        "--seed",
        str(seed),
    ]


# ----------------------------------------------------------------------------------------------
# the recipes: each returns (curve, extra) for a task, seed and env-step budget
# ----------------------------------------------------------------------------------------------


def run_torchrl(t: dict, seed: int, env_steps: int, ippo: bool = False):
    argv = ["--steps", str(env_steps), "--robots", str(t["robots"]), "--threads", "1"]
    argv += ["--time-limit", str(t["time_limit"])] + _env_args(t, seed) + (["--ippo"] if ippo else [])
    history = load_example("torchrl_mappo").main(argv)
    k = t["robots"]
    curve = [
        _point(h["frames"], k, h["episodes"], h["success_rate"], h["collision_rate"], h["mean_return"])
        for h in history
    ]
    return curve, {"argv": argv}


def run_benchmarl(t: dict, seed: int, env_steps: int):
    argv = ["--steps", str(env_steps), "--robots", str(t["robots"]), "--time-limit", str(t["time_limit"])]
    argv += _env_args(t, seed)
    out = load_example("benchmarl_task").main(argv)
    k = t["robots"]
    curve = [
        _point(h["frames"], k, h["episodes"], h["success_rate"], h["collision_rate"], h["mean_return"])
        for h in out["history"]
    ]
    return curve, {"argv": argv}


def run_rllib(t: dict, seed: int, env_steps: int, rllib_defaults: bool = False):
    argv = ["--iterations", "1000000", "--steps", str(env_steps), "--robots", str(t["robots"])]
    argv += ["--lambda", "1.0", "--vf-clip", "10"] if rllib_defaults else []
    argv += ["--time-limit", str(t["time_limit"])] + _env_args(t, seed)
    out = load_example("rllib_ppo").main(argv)
    k = t["robots"]
    curve = [
        _point(
            h["env_steps"],
            k,
            h["robot_episodes"],
            h["robot_success_rate"],
            h["robot_collision_rate"],
            h["robot_mean_return"],
        )
        for h in out["history"]
    ]
    return curve, {"argv": argv}


def run_cleanrl(t: dict, seed: int, env_steps: int):
    k = t["robots"]
    argv = ["--steps", str(env_steps * k), "--robots", str(k)] + _env_args(t, seed)  # --steps: robot steps
    out = load_example("cleanrl_supersuit_ppo").main(argv)
    curve = [
        _point(
            h["robot_steps"] // k, k, h["episodes"], h["success_rate"], h["collision_rate"], h["mean_return"]
        )
        for h in out["history"]
    ]
    return curve, {"argv": argv}


def run_sb3(t: dict, seed: int, env_steps: int):
    argv = ["--steps", str(env_steps)] + _env_args(t, seed)
    out = load_example("sb3_ppo").main(argv)
    curve = [
        _point(h["steps"], 1, h["episodes"], h["success_rate"], h["collision_rate"], h["mean_return"])
        for h in out["history"]
    ]
    evaluation = {k: out[k] for k in ("success_rate", "mean_return", "episodes")}
    return curve, {"argv": argv, "deterministic_eval": evaluation}


def run_multiprox_train(t: dict, seed: int, env_steps: int):
    from multiprox.config import load_config
    from multiprox.mappo import train

    overrides = {
        "seed": seed,
        "env.scenario": t["scenario"],
        "env.num_robots": t["robots"],
        "env.num_humans": t["humans"],
        "env.time_limit": t["time_limit"],
        "reward.social": t["social"],
        "train.total_steps": env_steps,
        "train.progress_bar": False,
        "train.tensorboard": False,
        "train.torch_threads": 1,
        "train.update_threads": 1,
        "train.numba_threads": 1,
    }
    cfg = load_config(ROOT / "configs" / "quickstart.yaml", overrides)
    k = t["robots"]
    with tempfile.TemporaryDirectory(prefix="multiprox_recipes_") as tmp:
        summary = train(cfg, Path(tmp) / "run")
        with open(Path(tmp) / "run" / "progress.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    curve = [
        _point(
            int(r["env_steps"]),
            k,
            int(r["episodes"]),
            float(r["success_rate"]),
            float(r["collision_rate"]),
            float(r["mean_return"]),
        )
        for r in rows
    ]
    for point, r in zip(curve, rows):
        point["acting_robot_steps"] = int(r["robot_steps"])
    sets = " ".join(f"{key}={v}" for key, v in overrides.items())
    command = f"multiprox train configs/quickstart.yaml --out RUN --set {sets}"
    return curve, {"train_command": command, "updates": summary["updates"]}


RUNNERS = {
    "torchrl_mappo": run_torchrl,
    "torchrl_ippo": lambda t, s, n: run_torchrl(t, s, n, ippo=True),
    "benchmarl_mappo": run_benchmarl,
    "rllib_ppo": run_rllib,
    "rllib_ppo_rllib_defaults": lambda t, s, n: run_rllib(t, s, n, rllib_defaults=True),
    "cleanrl_ppo": run_cleanrl,
    "sb3_ppo": run_sb3,
    "multiprox_train": run_multiprox_train,
}


# ----------------------------------------------------------------------------------------------
# one run, its record
# ----------------------------------------------------------------------------------------------


def final_stats(curve: list[dict], last: int) -> dict:
    """Success / collision rate and mean return over the last iterations holding >= ``last``
    robot episodes (all of them if fewer ended), weighted by episodes."""
    n = succ = coll = ret = 0.0
    iters = 0
    for p in reversed(curve):
        if n >= last:
            break
        iters += 1
        if p["episodes"] == 0:
            continue
        e = p["episodes"]
        n += e
        succ += e * p["success_rate"]
        coll += e * p["collision_rate"]
        ret += e * p["mean_return"]
    nan = math.nan
    return {
        "episodes": int(n),
        "iterations": iters,
        "success_rate": succ / n if n else nan,
        "collision_rate": coll / n if n else nan,
        "mean_return": ret / n if n else nan,
    }


def loadavg() -> list[float]:
    try:
        return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]
    except OSError:
        return []


def versions() -> dict:
    out = {}
    for name in VERSIONS:
        with contextlib.suppress(importlib.metadata.PackageNotFoundError):
            out[name] = importlib.metadata.version(name)
    return out


def run_recipe(recipe: str, task: str, seed: int, budget: int, last: int = 200) -> dict:
    """Run one recipe in this process; its record (curve, timing, memory)."""
    import torch

    torch.set_num_threads(1)
    k = robots_of(recipe, task)
    env_steps = budget // k
    load0, w0, c0 = loadavg(), time.perf_counter(), time.process_time()
    curve, extra = RUNNERS[recipe](TASKS[task], seed, env_steps)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    done = curve[-1]["env_steps"] if curve else 0
    return {
        "recipe": recipe,
        "seed": seed,
        "robots": k,
        "budget_robot_steps": budget,
        "budget_env_steps": env_steps,
        "env_steps": done,
        "robot_steps": done * k,
        "wall_s": round(wall, 2),
        "cpu_s": round(cpu, 2),
        "robot_steps_per_s": round(done * k / wall, 1) if wall > 0 else math.nan,
        "env_steps_per_s": round(done / wall, 1) if wall > 0 else math.nan,
        "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "loadavg_start": load0,
        "loadavg_end": loadavg(),
        "final": final_stats(curve, last),
        "curve": curve,
        "versions": versions(),
        **extra,
    }


def run_in_subprocess(recipe: str, task: str, seed: int, budget: int, last: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="multiprox_recipe_") as tmp:
        result = Path(tmp) / "result.json"
        cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", recipe, "--task", task]
        cmd += ["--seeds", str(seed), "--budget", str(budget), "--last", str(last), "--result", str(result)]
        env = {**os.environ, **THREAD_ENV}
        env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
        proc = subprocess.run(cmd, env=env)
        if proc.returncode != 0 or not result.exists():
            raise RuntimeError(
                f"recipe {recipe} (task {task}, seed {seed}) failed with exit code {proc.returncode}"
            )
        return json.loads(result.read_text())


# ----------------------------------------------------------------------------------------------
# the JSON file of a task
# ----------------------------------------------------------------------------------------------


def results_path(out: Path, task: str) -> Path:
    return Path(out) / f"recipes_task_{task}.json"


def _no_nan(x):
    """NaN (a rate over no episodes) as null: strict JSON."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _no_nan(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_no_nan(v) for v in x]
    return x


def write_atomic(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    data = _no_nan(data)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=1, allow_nan=False)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def load_results(path: Path, task: str) -> dict:
    if path.exists():
        return json.loads(path.read_text())
    return {"task": task, "task_config": TASKS[task], "runs": [], "skipped": []}


def record(path: Path, task: str, run: dict | None = None, skipped: dict | None = None) -> dict:
    data = load_results(path, task)
    if run is not None:
        key = (run["recipe"], run["seed"], run["budget_robot_steps"])
        data["runs"] = [r for r in data["runs"] if (r["recipe"], r["seed"], r["budget_robot_steps"]) != key]
        data["runs"].append(run)
        data["skipped"] = [s for s in data["skipped"] if s["recipe"] != run["recipe"]]
    if skipped is not None:
        data["skipped"] = [s for s in data["skipped"] if s["recipe"] != skipped["recipe"]] + [skipped]
    data["runs"].sort(key=lambda r: (r["budget_robot_steps"], RECIPES.index(r["recipe"]), r["seed"]))
    write_atomic(path, data)
    return data


# ----------------------------------------------------------------------------------------------
# table and figure
# ----------------------------------------------------------------------------------------------


def _fmt(x, spec="{:.2f}"):
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else spec.format(x)


def table(data: dict) -> str:
    lines = [
        "| recipe | seed | budget env / robot steps | success (last N robot episodes) | collision | "
        "robot steps/s (per CPU s) | wall time | peak memory | load average |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in data["runs"]:
        f = r["final"]
        load = r["loadavg_start"][:1] + r["loadavg_end"][:1]
        per_cpu = r["robot_steps"] / max(r["cpu_s"], 1e-9)
        lines.append(
            f"| {r['recipe']} | {r['seed']} | {r['env_steps']:,} / {r['robot_steps']:,} | "
            f"{_fmt(f['success_rate'])} (N = {f['episodes']}) | {_fmt(f['collision_rate'])} | "
            f"{r['robot_steps_per_s']:,.0f} ({per_cpu:,.0f}) | {r['wall_s']:.0f} s | "
            f"{r['peak_rss_mib']:.0f} MiB | "
            f"{'-'.join(f'{x:.1f}' for x in load)} |"
        )
    for s in data["skipped"]:
        lines.append(f"| {s['recipe']} | | skipped: {s['reason']} | | | | | | |")
    return "\n".join(lines)


def plot(paths: list[Path], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    datas = [json.loads(p.read_text()) for p in paths if p.exists()]
    metrics = [
        ("success_rate", "success rate"),
        ("collision_rate", "collision rate"),
        ("mean_return", "mean return"),
    ]
    fig, axes = plt.subplots(len(datas), 3, figsize=(15, 3.6 * len(datas)), squeeze=False)
    colors = {name: f"C{i}" for i, name in enumerate(RECIPES)}
    for row, data in zip(axes, datas):
        t = data["task_config"]
        for ax, (key, label) in zip(row, metrics):
            seen = set()
            # a recipe run at several budgets: only its largest (its start is the shorter runs')
            top = {}
            for r in data["runs"]:
                top[r["recipe"], r["seed"]] = max(
                    top.get((r["recipe"], r["seed"]), 0), r["budget_robot_steps"]
                )
            for r in data["runs"]:
                if r["budget_robot_steps"] != top[r["recipe"], r["seed"]]:
                    continue
                pts = [p for p in r["curve"] if p["episodes"] > 0]
                name = r["recipe"]
                ax.plot(
                    [p["robot_steps"] for p in pts],
                    [p[key] for p in pts],
                    color=colors[name],
                    lw=1.2,
                    alpha=0.9 if r["seed"] == 0 else 0.5,
                    label=None if name in seen else name,
                )
                seen.add(name)
            ax.xaxis.set_major_formatter(FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
            ax.set_xlabel("robot steps")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            if key != "mean_return":
                ax.set_ylim(-0.02, 1.02)
        row[0].set_title(
            f"task {data['task']}: {t['robots']} robots (SB3: 1), {t['humans']} humans, {t['social']}",
            loc="left",
        )
        row[0].legend(fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    print(f"wrote {out}")


# ----------------------------------------------------------------------------------------------
# command line
# ----------------------------------------------------------------------------------------------


def parse_args(argv=None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", choices=sorted(TASKS), default="a")
    ap.add_argument("--recipes", default=",".join(RECIPES), help=f"comma-separated, of {', '.join(RECIPES)}")
    ap.add_argument("--seeds", default="0", help="comma-separated seeds")
    ap.add_argument("--budget", type=int, default=150_000, help="robot steps per run (env steps x robots)")
    ap.add_argument("--last", type=int, default=200, help="robot episodes of the final success rate")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="folder of the JSON files")
    ap.add_argument("--in-process", action="store_true", help="run recipes in this process (tests)")
    ap.add_argument("--plot", metavar="PNG", help="only plot the JSON of both tasks in --out into PNG")
    ap.add_argument("--table", action="store_true", help="only print the markdown tables of --out's JSON")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--result", help=argparse.SUPPRESS)
    return ap.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    out = Path(args.out)
    if args.plot or args.table:
        paths = [results_path(out, t) for t in sorted(TASKS)]
        if args.table:
            for p in paths:
                if p.exists():
                    data = json.loads(p.read_text())
                    print(f"task {data['task']}: {data['task_config']}\n\n{table(data)}\n")
        if args.plot:
            plot(paths, Path(args.plot))
        return 0
    seeds = [int(s) for s in args.seeds.split(",") if s]
    if args.worker:  # one run, in the process the parent started
        rec = run_recipe(args.worker, args.task, seeds[0], args.budget, args.last)
        write_atomic(Path(args.result), rec)
        return 0
    recipes = [r.strip() for r in args.recipes.split(",") if r.strip()]
    unknown = [r for r in recipes if r not in RECIPES]
    if unknown:
        raise SystemExit(f"unknown recipe(s) {', '.join(unknown)}; choose from {', '.join(RECIPES)}")
    path = results_path(out, args.task)
    for recipe in recipes:
        missing = missing_libraries(recipe)
        if missing:
            reason = f"{', '.join(missing)} not installed"
            print(f"skip {recipe}: {reason}", flush=True)
            record(path, args.task, skipped={"recipe": recipe, "reason": reason})
            continue
        for seed in seeds:
            print(f"== task {args.task}, {recipe}, seed {seed}, {args.budget} robot steps", flush=True)
            if args.in_process:
                rec = run_recipe(recipe, args.task, seed, args.budget, args.last)
            else:
                rec = run_in_subprocess(recipe, args.task, seed, args.budget, args.last)
            rec["command"] = (
                f"python benchmarks/recipes.py --task {args.task} --recipes {recipe} --seeds {seed} "
                f"--budget {args.budget}"
            )
            record(path, args.task, run=rec)
            f = rec["final"]
            print(
                f"== {recipe} seed {seed}: success {_fmt(f['success_rate'])} over {f['episodes']} robot "
                f"episodes, {rec['robot_steps_per_s']:.0f} robot steps/s, {rec['wall_s']:.0f} s, "
                f"{rec['peak_rss_mib']:.0f} MiB, load {rec['loadavg_start']} -> {rec['loadavg_end']}",
                flush=True,
            )
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
