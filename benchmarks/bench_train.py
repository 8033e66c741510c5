"""Training throughput: env (world) steps per second including the PPO updates.

    python benchmarks/bench_train.py [--networks attngraph multisoc] [--presets small paper]
        [--rewards base proxemic] [--humans 15] [--robots 1] [--updates 3] [--repeats 1]
        [--worlds B] [--rollout T] [--threads 1] [--update-threads -1] [--numba-threads 1]
        [--baseline REF] [--load N] [--device cpu|cuda]

Every case (network x preset x reward) runs in a fresh subprocess: one warm-up update (numba /
torch warm-up), then ``--updates`` timed updates (rollout + PPO); it reports the steps/s of the
fastest update (robust to other processes on a shared machine) and of the median one, and the
rollout / update split. Training settings per preset (``--settings auto``): ``small`` uses the
CPU-budget settings of ``configs/experiments/cpu_repro.yaml`` (32 worlds x 64 steps, 4 epochs x 4
minibatches), ``paper`` the paper's (16 worlds x 128 steps, 3 epochs x 2 minibatches);
``--worlds`` / ``--rollout`` override them.

``--baseline REF`` checks REF (a commit, branch or tag) out into a temporary git worktree and
runs every case on both trees, alternating (baseline, current, baseline, ... ``--repeats``
times), so both see the same machine load; it reports the ratio current / baseline per case and
the R_p overhead (1 - proxemic / base steps/s) per tree. Thread options the baseline's config
does not know are left out there.

``--load N`` runs every case a second time beside N busy processes (``while True: pass``, started
before and killed after each loaded case; quiet and loaded alternate per repeat), and reports per
tree the throughput kept under load (median against median) and the slowest loaded update against
the quiet median update: the stall measure (docs/benchmarks.md: kept >= 0.4, worst <= 3x).

``--device cuda`` is the prepared GPU check (rollout on CPU worlds, networks on the GPU): the
paper presets with base and R_p, 15 humans, ``--worlds`` worlds (default 256), numba on every
core; it prints the JSON and the projected time of 1e7 env steps.

Prints JSON (with the load average before and after the run).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SETTINGS = {
    # configs/experiments/cpu_repro.yaml
    "small": {
        "train.num_worlds": 32,
        "train.rollout_steps": 64,
        "train.chunk_len": 16,
        "train.epochs": 4,
        "train.minibatches": 4,
        "train.lr": 3e-4,
        "train.clip": 0.2,
        "train.value_norm": True,
    },
    # the paper's (config defaults)
    "paper": {
        "train.num_worlds": 16,
        "train.rollout_steps": 128,
        "train.chunk_len": 16,
        "train.epochs": 3,
        "train.minibatches": 2,
        "train.lr": 5e-5,
        "train.clip": 0.07,
        "train.value_norm": False,
    },
}


def loadavg() -> str:
    try:
        return " ".join(Path("/proc/loadavg").read_text().split()[:3])
    except OSError:
        return "n/a"


# ---------------------------------------------------------------------------------------------
# one case, in the worker process (multiprox imported from PYTHONPATH: current or baseline tree)
# ---------------------------------------------------------------------------------------------
def run_case(case: dict) -> dict:
    import dataclasses

    import torch

    from multiprox.config import TrainConfig, load_config
    from multiprox.mappo.ppo import ppo_update
    from multiprox.mappo.trainer import Trainer

    over = dict(SETTINGS[case["settings"]])
    over.update(
        {
            "policy.network": case["network"],
            "policy.preset": case["preset"],
            "reward.social": case["reward"],
            "env.num_humans": case["humans"],
            "env.num_robots": case["robots"],
            "train.total_steps": 10**9,
            "train.tensorboard": False,
            "train.progress_bar": False,
            "train.device": case["device"],
            "seed": case["seed"],
        }
    )
    if case.get("worlds"):
        over["train.num_worlds"] = case["worlds"]
    if case.get("rollout"):
        over["train.rollout_steps"] = case["rollout"]
        over["train.chunk_len"] = min(16, case["rollout"])
    try:  # a dataclass (up to the baseline commits) or a pydantic model (today's config)
        known = {f.name for f in dataclasses.fields(TrainConfig)}
    except TypeError:
        known = set(TrainConfig.model_fields)
    skipped = []
    for key, value in (
        ("torch_threads", case["threads"]),
        ("update_threads", case["update_threads"]),
        ("numba_threads", case["numba_threads"]),
    ):
        if key in known:
            over[f"train.{key}"] = value
        else:
            skipped.append(key)
    cfg = load_config(None, over)
    sync = torch.cuda.synchronize if case["device"].startswith("cuda") else (lambda: None)
    with tempfile.TemporaryDirectory() as d:
        tr = Trainer(cfg, d)
        if hasattr(tr, "update_policy"):
            update = tr.update_policy
        else:

            def update():
                return ppo_update(tr.policy, tr.optimizer, tr.buffer, cfg.train, tr.value_norm)

        tr.collect_rollout()
        update()
        rolls, upds = [], []
        for _ in range(case["updates"]):
            sync()
            t0 = time.perf_counter()
            tr.collect_rollout()
            sync()
            t1 = time.perf_counter()
            update()
            sync()
            t2 = time.perf_counter()
            rolls.append(t1 - t0)
            upds.append(t2 - t1)
        steps = tr.steps_per_update
        robots = cfg.env.num_robots
        params = tr.net.num_parameters()
    i = min(range(len(rolls)), key=lambda j: rolls[j] + upds[j])
    med = statistics.median(r + u for r, u in zip(rolls, upds))
    return {
        "params": params,
        "env_steps_per_update": steps,
        "steps_per_s": round(steps / (rolls[i] + upds[i]), 1),
        "steps_per_s_median": round(steps / med, 1),
        "robot_steps_per_s_median": round(robots * steps / med, 1),
        "update_times_s": [round(r + u, 3) for r, u in zip(rolls, upds)],
        "rollout_s": round(rolls[i], 3),
        "rollout_s_median": round(statistics.median(rolls), 3),
        "update_s_median": round(statistics.median(upds), 3),
        "update_s": round(upds[i], 3),
        "torch_threads_rollout": torch.get_num_threads(),
        "options_unknown": skipped,
    }


# ---------------------------------------------------------------------------------------------
# the driver
# ---------------------------------------------------------------------------------------------
def run_in_tree(tree: Path, case: dict, timeout: float) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(tree)
    env["NUMBA_CACHE_DIR"] = str(tree / ".numba_cache")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(case)]
    try:
        p = subprocess.run(cmd, env=env, cwd=str(tree), capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout:.0f} s"}
    if p.returncode != 0:
        return {"error": (p.stderr or p.stdout).strip().splitlines()[-1:] or f"rc {p.returncode}"}
    return json.loads(p.stdout.strip().splitlines()[-1])


BUSY = "while True: pass"  # one CPU-bound process, as a browser tab, a second run or a test suite


class Load:
    """``n`` busy processes beside the benchmark, for the ``with`` block."""

    def __init__(self, n: int):
        self.n, self.procs = n, []

    def __enter__(self):
        self.procs = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(self.n)]
        time.sleep(0.5 if self.n else 0.0)
        return self

    def __exit__(self, *exc):
        for p in self.procs:
            p.kill()
        for p in self.procs:
            p.wait()


def machine() -> dict:
    """The CPU model, its numba name, torch's kernel set, cores, versions and kernel switches."""
    cpu = None
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import llvmlite.binding as ll
    import numba
    import torch

    return {
        "cpu": cpu or platform.processor() or platform.machine(),
        "numba_cpu": numba.config.CPU_NAME or ll.get_host_cpu_name(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numba": numba.__version__,
        **{k: os.environ[k] for k in ("ATEN_CPU_CAPABILITY", "NUMBA_CPU_NAME") if os.environ.get(k)},
    }


def load_summary(quiet: dict, loaded: dict) -> dict:
    """Loaded against quiet: the median throughput kept and the slowest loaded update against the
    quiet median update (the stall measure: the goal is >= 0.4 and <= 3)."""
    if "error" in quiet or "error" in loaded:
        return {}
    q_med = statistics.median(t for r in quiet["runs"] for t in r["update_times_s"])
    worst = max(t for r in loaded["runs"] for t in r["update_times_s"])
    return {
        "kept": round(loaded["steps_per_s_median"] / quiet["steps_per_s_median"], 3),
        "worst_update_over_quiet_median": round(worst / q_med, 2),
    }


def best_of(runs: list[dict]) -> dict:
    ok = [r for r in runs if "error" not in r]
    if not ok:
        return runs[-1]
    best = max(ok, key=lambda r: r["steps_per_s"])
    out = dict(best)
    out["steps_per_s_all"] = [r["steps_per_s"] for r in ok]
    out["steps_per_s_median"] = statistics.median(r["steps_per_s_median"] for r in ok)
    out["robot_steps_per_s_median"] = statistics.median(r.get("robot_steps_per_s_median", 0) for r in ok)
    out["runs"] = [{"update_times_s": r.get("update_times_s", [])} for r in ok]
    return out


def add_baseline_worktree(ref: str) -> tuple[Path, str]:
    sha = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "--verify", f"{ref}^{{commit}}"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    tmp = Path(tempfile.mkdtemp(prefix="bench_baseline_"))
    subprocess.run(
        ["git", "-C", str(REPO), "worktree", "add", "--detach", str(tmp / "tree"), sha],
        check=True,
        capture_output=True,
        text=True,
    )
    return tmp / "tree", sha


def remove_worktree(tree: Path) -> None:
    subprocess.run(
        ["git", "-C", str(REPO), "worktree", "remove", "--force", str(tree)], capture_output=True, text=True
    )
    shutil.rmtree(tree.parent, ignore_errors=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--networks", nargs="+", default=["attngraph", "multisoc"])
    p.add_argument("--presets", nargs="+", default=["small", "paper"])
    p.add_argument("--rewards", nargs="+", default=["base", "proxemic"])
    p.add_argument(
        "--settings",
        choices=["auto", "small", "paper"],
        default="auto",
        help="training settings (auto: the preset's own)",
    )
    p.add_argument("--humans", type=int, default=15)
    p.add_argument("--robots", type=int, default=1)
    p.add_argument("--worlds", type=int, default=0, help="override train.num_worlds")
    p.add_argument("--rollout", type=int, default=0, help="override train.rollout_steps")
    p.add_argument("--updates", type=int, default=3, help="timed updates per process")
    p.add_argument("--repeats", type=int, default=1, help="processes per case and tree")
    p.add_argument("--threads", type=int, default=1, help="train.torch_threads (rollout)")
    p.add_argument(
        "--update-threads", type=int, default=None, help="train.update_threads (default: the config's)"
    )
    p.add_argument(
        "--numba-threads",
        type=int,
        default=None,
        help="train.numba_threads (default: the config's; 0 with --device cuda)",
    )
    p.add_argument("--device", default="cpu")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--baseline", metavar="REF", help="also benchmark REF (git worktree), alternating")
    p.add_argument("--timeout", type=float, default=900, help="seconds per case process")
    p.add_argument("--quick", action="store_true", help="small preset only")
    p.add_argument(
        "--load",
        type=int,
        default=0,
        metavar="N",
        help="also run every case beside N busy processes (quiet and loaded alternate)",
    )
    args = p.parse_args()
    if args.worker:
        print(json.dumps(run_case(json.loads(args.worker))))
        return

    gpu = args.device.startswith("cuda")
    if gpu and args.presets == ["small", "paper"]:
        args.presets = ["paper"]
    if gpu and not args.worlds:
        args.worlds = 256
    presets = ["small"] if args.quick else args.presets
    from multiprox.config import TrainConfig

    defaults = TrainConfig()
    update_threads = (
        args.update_threads if args.update_threads is not None else getattr(defaults, "update_threads", -1)
    )
    numba_threads = (
        args.numba_threads
        if args.numba_threads is not None
        else 0
        if gpu
        else getattr(defaults, "numba_threads", 1)
    )
    cases = [
        {
            "network": n,
            "preset": pr,
            "reward": r,
            "settings": pr if args.settings == "auto" else args.settings,
            "humans": args.humans,
            "robots": args.robots,
            "worlds": args.worlds,
            "rollout": args.rollout,
            "updates": args.updates,
            "threads": args.threads,
            "update_threads": update_threads,
            "numba_threads": numba_threads,
            "device": args.device,
            "seed": args.seed,
        }
        for n in args.networks
        for pr in presets
        for r in args.rewards
    ]
    trees = {"current": REPO}
    info = {"load_before": loadavg()}
    if args.baseline:
        base_tree, sha = add_baseline_worktree(args.baseline)
        trees = {"baseline": base_tree, "current": REPO}
        info["baseline"] = {"ref": args.baseline, "commit": sha}
    info["current_commit"] = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True
    ).stdout.strip()
    results = []
    try:
        for case in cases:
            loads = (0, args.load) if args.load else (0,)
            runs = {(name, n): [] for name in trees for n in loads}
            for _ in range(args.repeats):
                for n in loads:  # quiet, loaded, quiet, ...
                    with Load(n):
                        for name, tree in trees.items():  # alternating: baseline, current, ...
                            runs[(name, n)].append(run_in_tree(tree, case, args.timeout))
            row = {k: case[k] for k in ("network", "preset", "reward")}
            row["robots"] = case["robots"]
            for name in trees:
                row[name] = best_of(runs[(name, 0)])
                if args.load:
                    row[f"{name}_loaded"] = best_of(runs[(name, args.load)])
                    row[f"{name}_load"] = load_summary(row[name], row[f"{name}_loaded"])
            if args.baseline and "steps_per_s" in row["current"] and "steps_per_s" in row["baseline"]:
                row["speedup"] = round(row["current"]["steps_per_s"] / row["baseline"]["steps_per_s"], 2)
            results.append(row)
            print(json.dumps(row), file=sys.stderr, flush=True)
    finally:
        if args.baseline:
            remove_worktree(base_tree)

    overhead = {}
    for row in results:
        if row["reward"] != "proxemic":
            continue
        base = next(
            (
                r
                for r in results
                if r["reward"] == "base" and r["network"] == row["network"] and r["preset"] == row["preset"]
            ),
            None,
        )
        if base is None:
            continue
        for name in trees:
            a, b = base[name].get("steps_per_s"), row[name].get("steps_per_s")
            if a and b:
                overhead.setdefault(f"{row['network']}/{row['preset']}", {})[name] = round(1 - b / a, 3)
    out = {
        "machine": machine(),
        "settings": {k: v for k, v in vars(args).items() if k != "worker"},
        **info,
        "load_after": loadavg(),
        "results": results,
        "proxemic_overhead": overhead,
    }
    if gpu:
        out["projected_1e7_minutes"] = {
            f"{r['network']}/{r['preset']}/{r['reward']}": round(1e7 / r["current"]["steps_per_s"] / 60, 1)
            for r in results
            if r["current"].get("steps_per_s")
        }
        try:
            import torch

            out["machine"]["gpu"] = torch.cuda.get_device_name(0)
        except Exception:  # noqa: BLE001 -- the JSON is the point, not the name
            pass
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
