"""Benchmark: proxemic cost per robot-step, numba kernel vs the float64 numpy reference.

    python benchmarks/bench_proxemic.py [--rows 256] [--humans 15] [--repeats 15]
        [--anisotropic] [--detect P] [--processes N]

15 humans per robot row (uniform in the 5 m disk; all detected, or each with probability
``--detect``), 101 x 101 grid, a batch of
``--rows`` robot rows for the kernel and ``--ref-rows`` for the reference (it is ~100x
slower).  Times are the minimum over repeats (robust to other load on the machine), both
wall clock and process CPU time; the kernel is measured single-thread and with all numba
threads; the ratio compares single-thread kernel to the (single-threaded numpy) reference
measured in the same run.  Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numba
import numpy as np

from multiprox.reward.proxemic import (
    ProxemicParams,
    proxemic_cost,
    proxemic_cost_reference,
    proxemic_tables,
)


def _crowd(rng, B, H, R, detect=1.0):
    r = R * np.sqrt(rng.uniform(0, 1, (B, H)))
    th = rng.uniform(-np.pi, np.pi, (B, H))
    mask = np.ones((B, H), bool) if detect >= 1.0 else rng.uniform(0, 1, (B, H)) < detect
    return np.stack([r * np.cos(th), r * np.sin(th)], -1), mask


def _time(fn, repeats):
    wall = cpu = float("inf")
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rows", type=int, default=256)
    ap.add_argument("--ref-rows", type=int, default=16)
    ap.add_argument("--humans", type=int, default=15)
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--anisotropic", action="store_true")
    ap.add_argument("--detect", type=float, default=1.0,
                    help="each human detected with this probability (training, 15 humans: about "
                         "a third are), so rows hold every count, not only multiples of five")  # fmt: skip
    ap.add_argument("--baseline", metavar="REF",
                    help="also time the kernel of git REF (its multiprox/reward/proxemic.py), "
                         "interleaved, single-thread, and compare the outputs bit for bit")  # fmt: skip
    ap.add_argument("--processes", type=int, default=1,
                    help="run the benchmark in N separate processes and report min / median / "
                         "max of each figure (timings differ by a few percent between processes: "
                         "memory layout)")  # fmt: skip
    args = ap.parse_args()
    if args.processes > 1:
        _many_processes(args.processes)
        return

    p = ProxemicParams()
    rng = np.random.default_rng(0)
    xy, mask = _crowd(rng, args.rows, args.humans, p.fov_range, args.detect)
    vel = rng.normal(0, 1, xy.shape) if args.anisotropic else None
    kw = {"human_vel": vel, "anisotropic": args.anisotropic}
    nr = min(args.ref_rows, args.rows)
    kw_ref = {"human_vel": None if vel is None else vel[:nr], "anisotropic": args.anisotropic}
    proxemic_tables(p)
    t0 = time.perf_counter()
    c = proxemic_cost(xy, mask, p, **kw)  # compile / load the cache
    first_call = time.perf_counter() - t0
    ref = proxemic_cost_reference(xy[:nr], mask[:nr], p, **kw_ref)
    max_err = float(np.abs(c[:nr] - ref).max())

    old = _baseline_module(args.baseline) if args.baseline else None
    if old is not None:
        c_old = old.proxemic_cost(xy, mask, p, **kw)
    n_threads = numba.config.NUMBA_NUM_THREADS
    res = {}
    for _rep in range(2):  # interleave kernel and reference measurements
        numba.set_num_threads(1)
        w1, c1 = _time(lambda: proxemic_cost(xy, mask, p, **kw), args.repeats)
        numba.set_num_threads(n_threads)
        wa, _ca = _time(lambda: proxemic_cost(xy, mask, p, **kw), args.repeats)
        wr, cr = _time(lambda: proxemic_cost_reference(xy[:nr], mask[:nr], p, **kw_ref),
                       max(3, args.repeats // 5))  # fmt: skip
        if old is not None:
            numba.set_num_threads(1)
            wb, _cb = _time(lambda: old.proxemic_cost(xy, mask, p, **kw), args.repeats)
            res["base_wall"] = min(res.get("base_wall", float("inf")), wb / args.rows)
        for key, val in [("k1_wall", w1 / args.rows), ("k1_cpu", c1 / args.rows),
                         ("kall_wall", wa / args.rows), ("ref_wall", wr / nr),
                         ("ref_cpu", cr / nr)]:  # fmt: skip
            res[key] = min(res.get(key, float("inf")), val)
    us = 1e6
    out = {
        "benchmark": "proxemic_cost per robot-step",
        "anisotropic": args.anisotropic,
        "grid": f"{p.grid_side}x{p.grid_side}",
        "humans": args.humans,
        "humans_detected_mean": round(float(mask.sum(1).mean()), 2),
        "rows": args.rows,
        "ref_rows": nr,
        "kernel_us_per_robot_step_1thread": round(res["k1_wall"] * us, 2),
        "kernel_cpu_us_per_robot_step_1thread": round(res["k1_cpu"] * us, 2),
        "kernel_us_per_robot_step_all_threads": round(res["kall_wall"] * us, 2),
        "threads": n_threads,
        "reference_us_per_robot_step": round(res["ref_wall"] * us, 1),
        "reference_cpu_us_per_robot_step": round(res["ref_cpu"] * us, 1),
        "speedup_1thread_vs_reference": round(res["ref_wall"] / res["k1_wall"], 1),
        "speedup_1thread_vs_reference_cpu": round(res["ref_cpu"] / res["k1_cpu"], 1),
        "speedup_all_threads_vs_reference": round(res["ref_wall"] / res["kall_wall"], 1),
        "max_abs_diff_vs_reference": max_err,
        "first_call_s": round(first_call, 2),
        "cpu": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "numba": numba.__version__,
        "numpy": np.__version__,
    }
    if old is not None:
        out["baseline"] = args.baseline
        out["baseline_kernel_us_per_robot_step_1thread"] = round(res["base_wall"] * us, 2)
        out["speedup_1thread_vs_baseline"] = round(res["base_wall"] / res["k1_wall"], 2)
        out["bit_identical_to_baseline"] = bool(np.array_equal(c, c_old))
        out["max_abs_diff_vs_baseline"] = float(np.abs(c - c_old).max())
    print(json.dumps(out, indent=2))


def _baseline_module(ref: str):
    """REF's proxemic module, loaded from ``git show REF:multiprox/reward/proxemic.py``."""
    import atexit
    import importlib.util
    import shutil
    import subprocess
    import sys
    import tempfile

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    src = subprocess.run(["git", "-C", root, "show", f"{ref}:multiprox/reward/proxemic.py"],
                         check=True, capture_output=True, text=True).stdout  # fmt: skip
    tmp = tempfile.mkdtemp(prefix="bench_proxemic_")
    atexit.register(shutil.rmtree, tmp, ignore_errors=True)
    path = os.path.join(tmp, "baseline_proxemic.py")
    with open(path, "w") as f:
        f.write(src)
    spec = importlib.util.spec_from_file_location("baseline_proxemic", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def _many_processes(n: int) -> None:
    """Run this benchmark in n fresh processes; every timing becomes {min, median, max}."""
    import subprocess
    import sys

    argv, skip = [], False
    for a in sys.argv[1:]:  # the same arguments without --processes
        if skip or a.startswith("--processes"):
            skip = a == "--processes"
            continue
        argv.append(a)
    runs = [json.loads(subprocess.run([sys.executable, __file__, *argv], check=True,
                                      capture_output=True, text=True).stdout)
            for _ in range(n)]  # fmt: skip
    out = dict(runs[0], processes=n)
    for k, v in runs[0].items():
        if isinstance(v, bool):  # bit_identical_to_baseline: in every process
            out[k] = all(r[k] for r in runs)
        elif isinstance(v, float) and k != "humans_detected_mean":  # timings and ratios
            vals = sorted(r[k] for r in runs)
            out[k] = {"min": vals[0], "median": float(np.median(vals)), "max": vals[-1]}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
