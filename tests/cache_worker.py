"""One process of the concurrent numba-cache test (tests/test_numba_cache.py): computes isotropic
and anisotropic R_p, an ORCA step and a social-force step with the compiled kernels (loaded from,
or compiled into, the cache directory the test gives it) and compares each with its reference:
the float64 numpy R_p, RVO2 through pyrvo, the float64 numpy social force. Prints one JSON line;
exit status 0 when every result agrees, 1 when one does not, anything else when it crashed."""

import json
import sys

import numpy as np


def main(seed: int) -> int:
    from multiprox.env.orca import OrcaParams, compute_velocities
    from multiprox.env.social_force import (
        SocialForceParams,
        social_force_velocities,
        social_force_velocities_reference,
    )
    from multiprox.reward.proxemic import (
        ProxemicParams,
        proxemic_cost,
        proxemic_cost_reference,
        proxemic_error_bound,
    )

    rng = np.random.default_rng(seed)
    errs = {}
    # R_p, both metrics, 6 robot rows of 0-15 humans
    B, H = 6, 15
    xy = rng.uniform(-5.0, 5.0, (B, H, 2))
    vel = rng.uniform(-1.5, 1.5, (B, H, 2))
    mask = rng.random((B, H)) < 0.6
    mask[0] = False
    bound = proxemic_error_bound(ProxemicParams(), H)
    for aniso in (False, True):
        a = proxemic_cost(xy, mask, human_vel=vel, anisotropic=aniso)
        b = proxemic_cost_reference(xy, mask, human_vel=vel, anisotropic=aniso)
        errs[f"proxemic_aniso={aniso}"] = float(np.abs(a - b).max()) / bound
    # ORCA: one RVO2 doStep of 12 agents (float32-representable inputs, as pyrvo rounds to float32)
    import pyrvo

    f32 = lambda a: np.asarray(a, np.float32).astype(np.float64)  # noqa: E731
    n = 12
    pos, v = f32(rng.uniform(-3, 3, (n, 2))), f32(rng.uniform(-1, 1, (n, 2)))
    pref, radius, vmax = f32(rng.uniform(-1.2, 1.2, (n, 2))), f32(rng.uniform(0.2, 0.4, n)), f32(np.ones(n))
    p = OrcaParams(10.0, 10, 5.0, 5.0)
    sim = pyrvo.RVOSimulator(
        0.25, p.neighbor_dist, p.max_neighbors, p.time_horizon, p.time_horizon_obst, 0.3, 1.0
    )
    for i in range(n):
        sim.add_agent(tuple(pos[i]), p.neighbor_dist, p.max_neighbors, p.time_horizon, p.time_horizon_obst,
                      float(radius[i]), float(vmax[i]), tuple(v[i]))  # fmt: skip
        sim.set_agent_pref_velocity(i, tuple(pref[i]))
    sim.do_step()
    ref = np.array([sim.get_agent_velocity(i).to_tuple() for i in range(n)]).reshape(-1, 2)
    ours = compute_velocities(pos[None], v[None], pref[None], radius[None], vmax[None], params=p, dt=0.25)[0]
    errs["orca"] = float(np.abs(ours - ref).max()) / 1e-4
    # social force, 3 worlds of 10 humans
    pos3, vel3 = rng.uniform(-4, 4, (3, 10, 2)), rng.uniform(-1, 1, (3, 10, 2))
    goal3, rad3, vp3 = (
        rng.uniform(-4, 4, (3, 10, 2)),
        rng.uniform(0.2, 0.5, (3, 10)),
        rng.uniform(0.5, 1.5, (3, 10)),
    )
    sp = SocialForceParams()
    a = social_force_velocities(pos3, vel3, goal3, rad3, vp3, params=sp, dt=0.25)
    b = social_force_velocities_reference(pos3, vel3, goal3, rad3, vp3, params=sp, dt=0.25)
    errs["social_force"] = float(np.abs(a - b).max()) / 1e-9
    ok = all(np.isfinite(e) and e <= 1.0 for e in errs.values())
    print(json.dumps({"ok": ok, "errors_over_tolerance": errs}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 0))
