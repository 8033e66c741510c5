"""One process of the concurrent numba-cache test (tests/test_numba_cache.py): computes isotropic
and anisotropic R_p, an ORCA step, a social-force step, two of the world's step kernels and the
update's segment attention with the compiled kernels (loaded from, or compiled into, the cache
directory the test gives it) and compares each with its reference: the float64 numpy R_p, RVO2
through pyrvo, the float64 numpy social force and step kernels, padded torch attention. Prints one JSON line;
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
    # two of the world's step kernels against their float64 numpy versions (tests/step_kernels_numpy.py)
    import step_kernels_numpy as skref

    from multiprox.env import step_kernels as sk
    from multiprox.env.sensing import other_robot_index

    B, K, H = 3, 2, 6
    rpos, rvel, hpos, hvel = (rng.uniform(-2, 2, (B, n_, 2)) for n_ in (K, K, H, H))
    rtheta, rrad, hrad = (
        rng.uniform(-3, 3, (B, K)),
        rng.uniform(0.2, 0.5, (B, K)),
        rng.uniform(0.2, 0.5, (B, H)),
    )
    acting = rng.random((B, K)) < 0.75
    actions, vpref = rng.uniform(-2, 2, (B, K, 2)), rng.uniform(0.5, 1.5, (B, K))
    out = np.empty((B, K, 2))
    sk.robot_velocities(actions, vpref, rtheta, acting, out)
    errs["step_robot_velocities"] = (
        float(np.abs(out - skref.robot_velocities(actions, vpref, rtheta, acting)).max()) / 1e-12
    )
    others = other_robot_index(K)
    R = others.shape[1]
    outs = skref.sense_outputs(B, K, H, R)
    args = (rpos, rvel, rtheta, rrad, acting, hpos, hvel, hrad, others, 2.0, 1.5, 2.0)
    sk.sense(*args, *outs)
    worst = 0.0
    for got, want in zip(outs, skref.sense(*args)):
        worst = max(worst, float(np.abs(np.asarray(got, float) - np.asarray(want, float)).max(initial=0.0)))
    errs["step_sense"] = worst / 1e-12
    # the update's segment attention (forward and backward) against padded torch attention
    import torch

    from multiprox.graph.common import Packing
    from multiprox.graph.segment_attention import segment_self_attention

    counts = torch.tensor([3, 0, 5, 1])
    pk = Packing(torch.arange(5) < counts[:, None])
    qkv = torch.tensor(rng.standard_normal((int(counts.sum()), 24)), dtype=torch.float32, requires_grad=True)
    fast = segment_self_attention(qkv, pk, 2)
    fast.sum().backward()
    g_fast, qkv.grad = qkv.grad.clone(), None
    q, k, v = pk.pad(qkv).reshape(4, pk.width, 3, 2, 4).permute(2, 0, 3, 1, 4).unbind(0)
    w = torch.softmax((q @ k.transpose(-2, -1) / 2.0).masked_fill(~pk.mask[:, None, None, :], -1e30), -1)
    slow = pk.unpad((w @ v).transpose(1, 2).reshape(4, pk.width, 8))
    slow.sum().backward()
    errs["segment_attention"] = (
        max(float((fast - slow).detach().abs().max()), float((g_fast - qkv.grad).abs().max())) / 1e-5
    )
    ok = all(np.isfinite(e) and e <= 1.0 for e in errs.values())
    print(json.dumps({"ok": ok, "errors_over_tolerance": errs}))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main(int(sys.argv[1]) if len(sys.argv) > 1 else 0))
