"""The update's segment attention kernels alone, forward and backward, in process CPU time.

    python benchmarks/bench_segment.py [--rows 512] [--heads 4] [--head-dim 16] [--repeats 20]

Rows of an update minibatch (512 rows of AttnGraph small: 32 chunks x 16 steps) with entity
counts drawn like a 15-human crowd seen through the field of view (skewed: a third of the slots
on average, some rows full); the self-attention of AttnGraph's humans
(``segment_self_attention``) and MultiSoc's hop 1 with the ego's queries and a third of the other
nodes as queries (``segment_graph_attention``). Best and median of ``--repeats`` timed calls after
a warm-up; ``time.process_time``, so two trees compared in alternating processes
(``PYTHONPATH=<tree> python -P benchmarks/bench_segment.py``) give robust ratios on a busy
machine. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")


def _time(f, repeats):
    f()
    ts = []
    for _ in range(repeats):
        t0 = time.process_time()
        f()
        ts.append(time.process_time() - t0)
    return {"best_ms": round(1e3 * min(ts), 3), "median_ms": round(1e3 * statistics.median(ts), 3)}


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rows", type=int, default=512)
    p.add_argument("--slots", type=int, default=15)
    p.add_argument("--heads", type=int, default=4)
    p.add_argument("--head-dim", type=int, default=16)
    p.add_argument("--repeats", type=int, default=20)
    args = p.parse_args(argv)

    import torch

    from multiprox.graph.common import Packing
    from multiprox.graph.segment_attention import segment_graph_attention, segment_self_attention

    torch.set_num_threads(1)
    g = torch.Generator().manual_seed(0)
    # skewed counts: mostly a few entities, some rows full (about a third of the slots on average)
    counts = torch.clamp((torch.rand(args.rows, generator=g) ** 2 * (args.slots + 1)).long(), 0, args.slots)
    pk = Packing(torch.arange(args.slots) < counts[:, None])
    n, e = int(counts.sum()), args.heads * args.head_dim
    qkv = torch.randn(n, 3 * e, generator=g, requires_grad=True)
    ok = torch.ones(args.rows, dtype=torch.int64)
    queries = torch.unique(torch.cat([pk.starts[counts > 0], torch.randperm(n, generator=g)[: n // 3]]))
    out = {**vars(args), "entities": n, "pairs": int((counts * counts).sum())}

    def self_fwd():
        with torch.no_grad():
            segment_self_attention(qkv.detach().requires_grad_(), pk, args.heads)

    y = segment_self_attention(qkv, pk, args.heads)
    gy = torch.randn(y.shape, generator=g)

    def self_bwd():
        segment_self_attention(qkv, pk, args.heads).backward(gy)

    def graph_bwd():
        o, pr = segment_graph_attention(qkv, pk, args.heads, ok, queries=queries)
        (o.sum() + pr.sum()).backward()

    out["self_forward"] = _time(self_fwd, args.repeats)
    out["self_forward_backward"] = _time(self_bwd, args.repeats)
    out["graph_forward_backward"] = _time(graph_bwd, args.repeats)
    out["loadavg"] = os.getloadavg()
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
