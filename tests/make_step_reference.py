"""Write the world-step reference (tests/data/step_reference.npz and step_reference.json).

    python tests/make_step_reference.py        # only when the simulator's results change on purpose

Seeded episodes through both shells -- ``VectorEnv`` (B = 1 and 8, auto-resets) and the PettingZoo
``parallel_env`` (both agent modes, resets when an episode ends) -- over every configuration
branch of ``World.step`` (1, 2, 3 and 5 robots; both scenarios; base, distance, velocity and every
reading of R_p; ORCA, social-force and mixed humans; FOV apertures below 360 deg; the three
observation frames; robots visible to humans; random goal changes; time-limit truncations):
every observation, reward, flag and info of every step. tests/test_step_reference.py replays them
and compares exactly on the machine and library versions that wrote the file (the provenance of
tests/make_zoo_reference.py), with a tolerance on the first steps elsewhere.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
DATA = HERE / "data"
NPZ, META = DATA / "step_reference.npz", DATA / "step_reference.json"

# name -> (shell, worlds, steps, overrides); every case starts from reset(seed=<index>)
CASES = {
    "vec_b1_k1_circle_rp": ("vector", 1, 160, {"num_robots": 1, "social": "proxemic"}),
    "vec_b8_k3_circle_rp_tl": (
        "vector", 8, 90, {"num_robots": 3, "social": "proxemic", "time_limit": 30},
    ),
    "vec_b8_k1_corridor_base": ("vector", 8, 90, {"num_robots": 1, "scenario": "corridor"}),
    "vec_b1_k3_corridor_rp": (
        "vector", 1, 160, {"num_robots": 3, "scenario": "corridor", "social": "proxemic"},
    ),
    "vec_b4_k3_aniso_pose_fov_world_visible_mixed": (
        "vector", 4, 90,
        {"num_robots": 3, "social": "proxemic_anisotropic", "reward.proxemic.difference": "pose",
         "fov_angle": 200.0, "env.observation.frame": "world", "env.robots.visible_to_humans": True,
         "human_model": "mixed", "time_limit": 40},
    ),
    "vec_b4_k2_corridor_shaping_goal_sf_goalchange": (
        "vector", 4, 90,
        {"num_robots": 2, "scenario": "corridor", "reward.proxemic.difference": "shaping",
         "social": "proxemic", "env.observation.frame": "goal", "human_model": "social_force",
         "env.humans.random_goal_change.enabled": True, "env.sensing.robot_range": 3.0,
         "fov_angle": 120.0},
    ),
    "vec_b8_k2_circle_distance_visible": (
        "vector", 8, 60,
        {"num_robots": 2, "social": "distance", "env.robots.visible_to_humans": True, "time_limit": 25},
    ),
    "vec_b2_k3_circle_velocity_orca_nbrs": (
        "vector", 2, 60,
        {"num_robots": 3, "social": "velocity", "env.orca.max_neighbors": 4, "time_limit": 25},
    ),
    "pz_k1_circle_rp": ("parallel", 1, 200, {"num_robots": 1, "social": "proxemic"}),
    "pz_k3_corridor_base_keep": (
        "parallel", 1, 200, {"num_robots": 3, "scenario": "corridor", "keep_finished": True},
    ),
    "pz_k5_circle_rp_keep": (
        "parallel", 1, 200,
        {"num_robots": 5, "social": "proxemic", "keep_finished": True, "time_limit": 60},
    ),
    "pz_k3_circle_rp_remove_tl": (
        "parallel", 1, 160, {"num_robots": 3, "social": "proxemic", "time_limit": 40},
    ),
}  # fmt: skip


def _actions(rng: np.random.Generator, shape: tuple[int, ...], step: int) -> np.ndarray:
    """Random velocities, some beyond v_pref (clipped) and, once, a huge finite one."""
    a = rng.uniform(-1.6, 1.6, shape)
    if step == 7:
        a.reshape(-1, 2)[0] = (3.0e300, -1.0e299)
    return a


def _vector(worlds: int, steps: int, seed: int, overrides: dict) -> dict:
    from multiprox.env import VectorEnv

    env = VectorEnv(worlds, None, **overrides)
    rng = np.random.default_rng(1000 + seed)
    rec: dict[str, list] = {}

    def put(key, value):
        rec.setdefault(key, []).append(np.array(value))

    obs = env.reset(seed=seed)
    for k, v in obs.items():
        put(f"reset/obs/{k}", v)
    put("reset/state", env.state())
    for t in range(steps):
        obs, rew, term, trunc, info = env.step(_actions(rng, (worlds, env.num_robots, 2), t))
        for k, v in obs.items():
            put(f"obs/{k}", v)
        put("reward", rew)
        put("terminated", term)
        put("truncated", trunc)
        for k in ("acting", "active", "outcome", "world_done", "final_state", "state"):
            put(f"info/{k}", info[k])
        for k, v in info["final_obs"].items():
            put(f"info/final_obs/{k}", v)
        for k, v in info["reward_terms"].items():
            put(f"info/reward_terms/{k}", v)
    return {k: np.stack(v) for k, v in rec.items()}


def _parallel(steps: int, seed: int, overrides: dict) -> dict:
    """Per step, arrays over ``possible_agents`` (absent agents: NaN / False, ``present`` 0)."""
    from multiprox.env import parallel_env

    env = parallel_env(**overrides)
    agents = list(env.possible_agents)
    keys = env.info_keys()
    dim = env.observation_space(agents[0]).shape[0]
    rng = np.random.default_rng(2000 + seed)
    rec: dict[str, list] = {}

    def put_dicts(prefix, obs, infos, rewards=None, terms=None, truncs=None):
        o = np.full((len(agents), dim), np.nan, np.float32)
        present = np.zeros(len(agents), bool)
        info = np.full((len(agents), len(keys)), np.nan)
        for i, a in enumerate(agents):
            if a in obs:
                present[i] = True
                o[i] = obs[a]
                info[i] = [float(infos[a][k]) for k in keys]
                assert list(infos[a]) == list(keys)
        rec.setdefault(f"{prefix}obs", []).append(o)
        rec.setdefault(f"{prefix}present", []).append(present)
        rec.setdefault(f"{prefix}info", []).append(info)
        if rewards is not None:
            rec.setdefault("reward", []).append(np.array([rewards.get(a, np.nan) for a in agents]))
            rec.setdefault("terminated", []).append(np.array([terms.get(a, False) for a in agents]))
            rec.setdefault("truncated", []).append(np.array([truncs.get(a, False) for a in agents]))
            rec.setdefault("state", []).append(env.state())

    obs, infos = env.reset(seed=seed)
    put_dicts("reset/", obs, infos)
    resets = []
    for t in range(steps):
        if not env.agents:
            obs, infos = env.reset()
            resets.append(t)
            put_dicts("reset/", obs, infos)
        acts = _actions(rng, (len(agents), 2), t)
        live = {a: acts[i] for i, a in enumerate(agents) if a in env.agents}
        obs, rewards, terms, truncs, infos = env.step(live)
        put_dicts("", obs, infos, rewards, terms, truncs)
    out = {k: np.stack(v) for k, v in rec.items()}
    out["reset_steps"] = np.array(resets, dtype=np.int64)
    return out


def record(name: str) -> dict[str, np.ndarray]:
    """The recorded arrays of one case (keys ``field`` -> (steps, ...))."""
    shell, worlds, steps, overrides = CASES[name]
    seed = list(CASES).index(name)
    if shell == "vector":
        return _vector(worlds, steps, seed, overrides)
    return _parallel(steps, seed, overrides)


def main() -> int:
    from make_zoo_reference import provenance

    arrays, summary = {}, {}
    for name in CASES:
        rec = record(name)
        for k, v in rec.items():
            arrays[f"{name}/{k}"] = v
        ends = rec.get("info/world_done", rec.get("reset_steps"))
        summary[name] = {"episode_ends": int(np.sum(ends)) if ends.dtype == bool else len(ends)}
        print(name, summary[name], flush=True)
    DATA.mkdir(exist_ok=True)
    np.savez_compressed(NPZ, **arrays)
    META.write_text(json.dumps({"provenance": provenance(), "cases": summary}, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(HERE))
    sys.exit(main())
