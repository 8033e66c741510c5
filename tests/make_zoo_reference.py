"""Write the zoo's test reference (tests/data/zoo_reference.json and zoo_open_loop.npz).

    python tests/make_zoo_reference.py          # after adding or replacing a zoo entry

For every entry: the per-episode outcomes and metrics of its recorded evaluation (the episode
set of the index), re-run here, with where they came from (CPU, library versions, kernel
switches); and the open-loop check's data: the observations of 8 worlds over 12 steps of the
`straight` reference policy (seeded, no network in the loop) and the entry's deterministic
actions on them. tests/test_zoo.py compares a fresh run against these: exactly on the machine
that wrote them, statistically anywhere else (docs/zoo.md, "On another machine").
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE / "data"
OPEN_LOOP_WORLDS, OPEN_LOOP_STEPS, OPEN_LOOP_SEED = 8, 12, 777


def provenance() -> dict:
    """The zoo's provenance record plus what picks the kernels: torch's CPU capability (AVX2,
    AVX512, DEFAULT under ``ATEN_CPU_CAPABILITY=default``) and the CPU numba compiles for."""
    import torch

    from multiprox import jit
    from multiprox.zoo.publish import provenance as zoo_provenance

    return {**zoo_provenance(), "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "numba_cpu": jit._cpu_name()}  # fmt: skip


def open_loop_observations(cfg) -> dict:
    """obs[key] of shape (T, B, K, ...) from seeded resets driven by the straight policy."""
    from multiprox.env.world import World
    from multiprox.eval.runner import StraightPolicy

    world = World(cfg, OPEN_LOOP_WORLDS)
    world.seed(OPEN_LOOP_SEED)
    world.reset()
    pol = StraightPolicy()
    seq = []
    first = np.ones((world.B, world.K), dtype=bool)
    for _ in range(OPEN_LOOP_STEPS):
        obs = world.observations()
        seq.append({k: np.array(v) for k, v in obs.items()})
        world.step(np.where(world.state.robot_active[..., None], pol(obs, world, first), 0.0))
        first[:] = False
    return {k: np.stack([o[k] for o in seq]) for k in seq[0]}


def policy_actions(name: str, obs: dict) -> np.ndarray:
    """The entry's deterministic actions on the observation sequence, (T, B, K, 2) float32."""
    import torch

    from multiprox.mappo.checkpoint import load_policy

    policy, _ = load_policy(f"zoo:{name}")
    T, B, K = next(iter(obs.values())).shape[:3]
    N = B * K
    h = policy.initial_hidden(N)
    out = []
    with torch.no_grad():
        for t in range(T):
            t_obs = {k: torch.as_tensor(v[t].reshape(N, *v.shape[3:])) for k, v in obs.items()}
            reset = torch.full((N,), t == 0)
            res = policy.act(t_obs, h, reset, deterministic=True)
            h = res[-1]
            out.append(res[0].numpy().reshape(B, K, 2))
    return np.stack(out).astype(np.float32)


def main() -> int:
    from multiprox import zoo
    from multiprox.eval.runner import LearnedPolicy, run_suite
    from multiprox.mappo.checkpoint import load_policy

    ref = {"provenance": provenance(), "entries": {}}
    arrays = {}
    for name, e in sorted(zoo.entries().items()):
        _, cfg = load_policy(f"zoo:{name}")
        ev = e.evaluation
        res = run_suite(cfg, LearnedPolicy(f"zoo:{name}"), episodes=ev["episodes"], seed=ev["eval_seed"],
                        record=False)  # fmt: skip
        eps = res["episodes"]
        ref["entries"][name] = {
            "sha256": e.sha256,
            "aggregate": {k: res["aggregate"][k] for k in ("SR", "CR", "TO", "MD", "SC_0.45")},
            "outcomes": [x["outcome"] for x in eps],
            "MD": [x["MD"] for x in eps],
            "SC_0.45": [x["SC_0.45"] for x in eps],
        }
        obs = open_loop_observations(cfg)
        for k, v in obs.items():
            arrays[f"{name}/obs/{k}"] = v
        arrays[f"{name}/actions"] = policy_actions(name, obs)
        print(name, ref["entries"][name]["aggregate"], flush=True)
    DATA.mkdir(exist_ok=True)
    (DATA / "zoo_reference.json").write_text(json.dumps(ref, indent=1, allow_nan=True) + "\n")
    np.savez_compressed(DATA / "zoo_open_loop.npz", **arrays)
    return 0


if __name__ == "__main__":
    sys.exit(main())
