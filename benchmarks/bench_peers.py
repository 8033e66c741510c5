"""multiprox against a peer simulator on one matched task: env steps per second, one thread.

    python benchmarks/bench_peers.py [--steps 2000] [--repeats 3] [--load 1] [--social proxemic|base]
                                     [--out FILE.json]

The task: circle crossing, 15 humans driven by ORCA, random actions, R_p on (multiprox) or the
peer's Python social reward, dt = 0.25 s, 1 robot, or 5 robots with all 5 agents present for the
whole episode (``keep_finished=True`` here; the peer's robots never leave). Cases, each timed in
this one process (one numba thread, one torch thread), interleaved per repeat so that all see the
same machine load:

* ``multiprox parallel_env``: the PettingZoo shell every client library steps (one world);
* ``multiprox VectorEnv``, B = 64 (the batched core the built-in trainer uses), world steps/s;
* ``navground_learning parallel_env`` (navground 0.7.0, C++ ORCA; ``Antipodal`` scenario of
  radius 6 m, a ``Discs`` sensor of 5 neighbours within 5 m, ``SocialReward``, holonomic ``Omni``
  robots, velocity actions): installed by the optional ``peers`` extra
  (``pip install -e ".[peers]"``); without it those rows are skipped with one line.

``--load N`` repeats everything beside N busy processes (``while True: pass``). Prints JSON (and
writes it to ``--out``): the median env steps/s per case, quiet and loaded, and the ratios
multiprox / peer. ``--social base`` runs multiprox without R_p (the peer keeps its reward): the
cost of the simulator and the shells alone.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

HUMANS = 15
SOCIAL = "proxemic"  # multiprox's social term (--social)


def multiprox_parallel(robots: int):
    from multiprox.env import parallel_env

    env = parallel_env(num_robots=robots, num_humans=HUMANS, keep_finished=robots > 1, social=SOCIAL)
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def step():
        if not env.agents:
            env.reset()
        acts = {a: rng.uniform(-1.0, 1.0, 2) for a in env.agents}
        env.step(acts)

    return step


def multiprox_vector(robots: int, worlds: int = 64):
    from multiprox.env import VectorEnv

    env = VectorEnv(worlds, None, num_robots=robots, num_humans=HUMANS, social=SOCIAL)
    env.reset(seed=0)
    rng = np.random.default_rng(0)

    def step():
        env.step(rng.uniform(-1.0, 1.0, (worlds, robots, 2)))

    return step


def navground_parallel(robots: int):
    from navground import sim
    from navground.learning.config import ControlActionConfig, DefaultObservationConfig
    from navground.learning.indices import Indices
    from navground.learning.parallel_env import shared_parallel_env
    from navground.learning.rewards import SocialReward

    group = (
        "  - tags: [{tag}]\n    number: {n}\n    radius: 0.3\n    control_period: 0.25\n"
        "    kinematics: {{type: Omni, max_speed: 1.0}}\n"
        "    behavior: {{type: ORCA, optimal_speed: 1.0, horizon: 5.0}}\n"
        "    state_estimation: {{type: Bounded, range: 10.0}}\n"
    )
    scenario = sim.load_scenario(
        "type: Antipodal\nradius: 6.0\nposition_noise: 0.5\ntolerance: 0.5\ngroups:\n"
        + group.format(tag="robot", n=robots)
        + group.format(tag="human", n=HUMANS + 1 - robots if robots > 1 else HUMANS)
    )
    sensor = sim.load_state_estimation(
        "type: Discs\nnumber: 5\nrange: 5.0\nmax_speed: 1.0\nmax_radius: 0.3\n"
    )
    env = shared_parallel_env(
        scenario=scenario,
        sensor=sensor,
        indices=Indices(set(range(robots))),
        action=ControlActionConfig(use_acceleration_action=False, max_speed=1.0),
        observation=DefaultObservationConfig(
            flat=True, include_target_direction=True, include_target_distance=True
        ),
        reward=SocialReward(),
        time_step=0.25,
        max_duration=25.0,
        terminate_on_success=False,
    )
    env.reset(seed=0)
    spaces = {a: env.action_space(a) for a in env.possible_agents}
    for s in spaces.values():
        s.seed(0)

    def step():
        if not env.agents:
            env.reset()
        _, _, term, trunc, _ = env.step({a: spaces[a].sample() for a in env.agents})
        if env.agents and (all(term.values()) or all(trunc.values())):
            env.reset()

    return step


def have_navground() -> bool:
    try:
        import navground.learning  # noqa: F401
    except ImportError:
        return False
    return True


def timed(step, steps: int, warmup: int) -> float:
    for _ in range(warmup):
        step()
    t = time.perf_counter()
    for _ in range(steps):
        step()
    return steps / (time.perf_counter() - t)


def cases(peer: bool):
    out = {
        "multiprox parallel_env, 1 robot": (multiprox_parallel, 1, 1),
        "multiprox parallel_env, 5 robots": (multiprox_parallel, 5, 1),
        "multiprox VectorEnv B=64, 1 robot": (multiprox_vector, 1, 64),
        "multiprox VectorEnv B=64, 3 robots": (multiprox_vector, 3, 64),
    }
    if peer:
        out["navground_learning parallel_env, 1 robot"] = (navground_parallel, 1, 1)
        out["navground_learning parallel_env, 5 robots"] = (navground_parallel, 5, 1)
    return out


def measure(steps: int, repeats: int, peer: bool) -> dict:
    made = {name: (make(robots), worlds) for name, (make, robots, worlds) in cases(peer).items()}
    rates = {name: [] for name in made}
    for _ in range(repeats):
        for name, (step, worlds) in made.items():
            n = max(steps // worlds, 20)
            rates[name].append(worlds * timed(step, n, warmup=max(n // 10, 5)))
    return {name: {"env_steps_per_s": round(statistics.median(v), 1), "all": [round(x) for x in v]}
            for name, v in rates.items()}  # fmt: skip


def ratios(res: dict) -> dict:
    out = {}
    for k in ("1 robot", "5 robots"):
        ours = res.get(f"multiprox parallel_env, {k}")
        peer = res.get(f"navground_learning parallel_env, {k}")
        if ours and peer:
            out[f"parallel_env / navground, {k}"] = round(
                ours["env_steps_per_s"] / peer["env_steps_per_s"], 2
            )
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=2000, help="env steps per timing (world steps for B=64)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--load", type=int, default=0, metavar="N", help="also measure beside N busy processes")
    p.add_argument("--social", default="proxemic", help="multiprox's social term (default: proxemic, R_p)")
    p.add_argument("--out", type=Path)
    args = p.parse_args()
    global SOCIAL
    SOCIAL = args.social
    peer = have_navground()
    if not peer:
        print("bench_peers: navground_learning is not installed (pip install -e '.[peers]'): "
              "peer rows skipped", file=sys.stderr)  # fmt: skip
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from bench_train import machine

    out = {"machine": machine(), "settings": {k: str(v) for k, v in vars(args).items()}}
    out["quiet"] = measure(args.steps, args.repeats, peer)
    out["quiet_ratios"] = ratios(out["quiet"])
    if args.load:
        busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.load)]
        try:
            time.sleep(0.5)
            out["loaded"] = measure(args.steps, args.repeats, peer)
        finally:
            for b in busy:
                b.kill()
                b.wait()
        out["loaded_ratios"] = ratios(out["loaded"])
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
