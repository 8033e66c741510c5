"""ORCA alone: multiprox's batched numba port against pyrvo (RVO2 C++), same scenes, same run.

    python benchmarks/bench_orca.py [--repeats R] [--quick]

Prints one JSON object.  For each N in (15, 50) and B in (1, 64):

* ``pyrvo``: one RVOSimulator per world, built once; every world-step sets every agent's
  position, velocity and preferred velocity (pyrvo has setters for all three), calls
  ``do_step`` and reads every agent's velocity back, i.e. what an env stepping pyrvo world by
  world must do.  ``pyrvo_core_estimate`` removes the Python get/set cost: it times the same
  loop without ``do_step`` and subtracts (repeated ``do_step`` alone would let the agents walk
  apart, so it is not timed directly).
* ``numba``: one ``compute_velocities`` call for all B worlds (inputs already float64 arrays),
  after a warm-up call (compile excluded), with 1 and with 2 numba threads.

Rates are world-steps per second (B worlds advanced once = B world-steps); ``speedup`` is
numba's rate over pyrvo's full loop.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numba

from multiprox.env.orca import OrcaParams, compute_velocities

DT = 0.25
PARAMS = OrcaParams(neighbor_dist=10.0, max_neighbors=10, time_horizon=5.0, time_horizon_obst=5.0)


def make_scenes(B, N, seed):
    """Circle-crossing-like crowd: positions on a 6*sqrt(2) m circle plus noise, mid-walk."""
    rng = np.random.default_rng(seed)
    ang = rng.uniform(0, 2 * np.pi, (B, N))
    rad = 6.0 * np.sqrt(2.0) * rng.uniform(0.0, 1.0, (B, N))
    pos = np.stack([rad * np.cos(ang), rad * np.sin(ang)], -1)
    goal = -pos
    d = goal - pos
    pref = d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)
    vel = pref * rng.uniform(0.3, 1.0, (B, N, 1))
    radius = np.full((B, N), 0.46)
    max_speed = np.ones((B, N))
    f32 = lambda a: a.astype(np.float32).astype(np.float64)
    return f32(pos), f32(vel), f32(pref), f32(radius), f32(max_speed)


def bench_pyrvo(pos, vel, pref, radius, max_speed, repeats):
    import pyrvo

    B, N = radius.shape
    p = PARAMS
    sims = []
    for b in range(B):
        sim = pyrvo.RVOSimulator(
            DT, p.neighbor_dist, p.max_neighbors, p.time_horizon, p.time_horizon_obst, 0.3, 1.0
        )
        for i in range(N):
            sim.add_agent(
                tuple(pos[b, i]),
                p.neighbor_dist,
                p.max_neighbors,
                p.time_horizon,
                p.time_horizon_obst,
                float(radius[b, i]),
                float(max_speed[b, i]),
                tuple(vel[b, i]),
            )
        sims.append(sim)
    posl, vell, prefl = pos.tolist(), vel.tolist(), pref.tolist()
    out = np.empty((B, N, 2))

    def full_step():
        for b in range(B):
            sim = sims[b]
            pb, vb, qb = posl[b], vell[b], prefl[b]
            for i in range(N):
                sim.set_agent_position(i, pb[i])
                sim.set_agent_velocity(i, vb[i])
                sim.set_agent_pref_velocity(i, qb[i])
            sim.do_step()
            for i in range(N):
                out[b, i] = sim.get_agent_velocity(i).to_tuple()

    def set_get_only():
        for b in range(B):
            sim = sims[b]
            pb, vb, qb = posl[b], vell[b], prefl[b]
            for i in range(N):
                sim.set_agent_position(i, pb[i])
                sim.set_agent_velocity(i, vb[i])
                sim.set_agent_pref_velocity(i, qb[i])
            for i in range(N):
                out[b, i] = sim.get_agent_velocity(i).to_tuple()

    full_step()
    t_full = _best(full_step, repeats)
    t_setget = _best(set_get_only, repeats)
    full_step()  # leave `out` holding doStep's velocities
    return B / t_full, B / max(t_full - t_setget, 1e-12), out


def bench_numba(pos, vel, pref, radius, max_speed, repeats, threads):
    numba.set_num_threads(threads)
    f = lambda: compute_velocities(pos, vel, pref, radius, max_speed, PARAMS, DT)
    out = f()
    return pos.shape[0] / _best(f, repeats), out


def _best(fn, repeats):
    """Best (min) time per call over `repeats` batches of calls lasting >= ~0.05 s each.

    The minimum, not the median: the machine may be shared, and other load only adds time."""
    t0 = time.perf_counter()
    fn()
    one = max(time.perf_counter() - t0, 1e-7)
    inner = max(1, int(0.05 / one))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner)
    return float(np.min(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="N=15 only, 3 repeats")
    args = ap.parse_args(argv)
    repeats = 3 if args.quick else args.repeats
    max_threads = numba.config.NUMBA_NUM_THREADS
    load0 = os.getloadavg()[0]
    t0 = time.perf_counter()
    compute_velocities(*make_scenes(1, 3, 0), PARAMS, DT)  # compile / load cache
    compile_s = time.perf_counter() - t0

    results = []
    for N in (15,) if args.quick else (15, 50):
        for B in (1, 64):
            scenes = make_scenes(B, N, seed=1000 + N)
            r_full, r_core, ref = bench_pyrvo(*scenes, repeats)
            row = {
                "N": N,
                "B": B,
                "pyrvo_world_steps_per_s": round(r_full, 1),
                "pyrvo_core_estimate_world_steps_per_s": round(r_core, 1),
            }
            for th in sorted({1, min(2, max_threads)}):
                r, out = bench_numba(*scenes, repeats, th)
                row[f"numba_{th}thread_world_steps_per_s"] = round(r, 1)
                row[f"speedup_{th}thread_vs_pyrvo"] = round(r / r_full, 2)
                row[f"speedup_{th}thread_vs_pyrvo_core_estimate"] = round(r / r_core, 2)
            err = np.linalg.norm(out - ref, axis=-1)
            row["max_abs_diff_vs_pyrvo"] = float(err.max())
            row["frac_within_1e-4"] = float((err <= 1e-4).mean())
            results.append(row)
    numba.set_num_threads(max_threads)
    print(
        json.dumps(
            {
                "benchmark": "orca_compute_velocities_vs_pyrvo",
                "command": "python benchmarks/bench_orca.py",
                "machine": {
                    "cpu_count": os.cpu_count(),
                    "numba_max_threads": max_threads,
                    "platform": platform.platform(),
                    "python": platform.python_version(),
                    "numba": numba.__version__,
                    "numpy": np.__version__,
                    "threading_layer": numba.threading_layer(),
                    "loadavg_1min_at_start": round(load0, 2),
                    "loadavg_1min_at_end": round(os.getloadavg()[0], 2),
                },
                "params": {
                    "dt": DT,
                    "neighbor_dist": PARAMS.neighbor_dist,
                    "max_neighbors": PARAMS.max_neighbors,
                    "time_horizon": PARAMS.time_horizon,
                    "time_horizon_obst": PARAMS.time_horizon_obst,
                    "obstacles": None,
                },
                "first_call_s_incl_compile_or_cache_load": round(compile_s, 2),
                "results": results,
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
