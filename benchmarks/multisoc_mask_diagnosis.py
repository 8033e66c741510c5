"""Why does MultiSoc collide? For the zoo MultiSoc policy on the shared 100 episodes (eval seed
10000): how many of the detected humans its hard edge mask keeps, and whether the human it
collided with was kept in the 4 steps before (docs/results.md, "MultiSoc and several robots").

    python benchmarks/multisoc_mask_diagnosis.py
"""

import numpy as np
import torch
from multiprox.mappo.checkpoint import load_policy
from multiprox.env.world import World
from multiprox.contract import Outcome

policy, cfg = load_policy("zoo:multisoc-small-base-cc15-2e6")
net = policy.net.eval()
B = 100
w = World(cfg, B)
w.seed(10000)
w.reset()
h = policy.initial_hidden(B)
first = torch.ones(B, dtype=torch.bool)
T = cfg.env.time_limit
kept_hist = {}  # (b, t) -> kept human mask (H,)
det_counts, kept_counts = [], []
coll = []
done = np.zeros(B, bool)
H = w.H
for t in range(T):
    obs = w.observations()
    o = {k: torch.as_tensor(v.reshape(B, *v.shape[2:])) for k, v in obs.items()}
    with torch.no_grad():
        nodes, mask, s = net.graph(o)
        keep = (s >= net.mask_threshold) & mask
        a, *_, h = policy.act(o, h, first, deterministic=True)
    hk = keep[:, 1 + 0 :].numpy()  # one robot: nodes = ego, humans
    hm = mask[:, 1:].numpy()
    active = w.state.robot_active[:, 0]
    for b in np.flatnonzero(active):
        det_counts.append(hm[b].sum())
        kept_counts.append(hk[b].sum())
        kept_hist[(b, t)] = (hk[b].copy(), hm[b].copy())
    act = np.where(w.state.robot_active[..., None], a.numpy().reshape(B, 1, 2).astype(np.float64), 0.0)
    res = w.step(act)
    first[:] = False
    for b in np.flatnonzero(res.outcome[:, 0] == Outcome.COLLISION):
        d = np.linalg.norm(w.state.human_pos[b] - w.state.robot_pos[b, 0], axis=-1)
        j = int(np.argmin(d))
        coll.append((b, t, j))
    if w.episode_done().all():
        break
det_counts, kept_counts = np.array(det_counts), np.array(kept_counts)
print(
    "robot-steps",
    len(det_counts),
    "detected humans per step: mean",
    det_counts.mean().round(2),
    "kept by the hard mask: mean",
    kept_counts.mean().round(2),
    "share kept",
    (kept_counts.sum() / max(det_counts.sum(), 1)).round(3),
)
print(
    "steps with >4 detected:",
    (det_counts > 4).mean().round(3),
    "kept when >4 detected:",
    kept_counts[det_counts > 4].mean().round(2),
)
# humans are indexed in the obs in their own order? check: mask index j == human j
k_last, d_last, n = 0, 0, 0
for b, t, j in coll:
    for dt in range(1, 5):
        if (b, t - dt) in kept_hist:
            hk, hm = kept_hist[(b, t - dt)]
            n += 1
            d_last += hm[j]
            k_last += hk[j]
print(
    "collisions",
    len(coll),
    "in the 4 steps before: colliding human detected",
    d_last,
    "of",
    n,
    "kept",
    k_last,
)
