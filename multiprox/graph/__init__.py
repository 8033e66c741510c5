"""Policy networks in plain torch: masked attention, AttnGraph and MultiSoc.

    net = make_network("attngraph" | "multisoc", preset="small", critic_state_dim=0, **sizes)
    mean, value, h = net(obs, h, reset, state=None)
    means, values, h_last = net.forward_sequence(obs_seq, h0, resets, state_seq=None)

See docs/networks.md.
"""

from .attention import MultiHeadAttention, masked_attention, masked_softmax
from .attngraph import AttnGraph
from .common import EGO_DIM, RecurrentGraphPolicy
from .multisoc import NODE_DIM, MultiSoc, build_nodes

NETWORKS = {AttnGraph.name: AttnGraph, MultiSoc.name: MultiSoc}


def make_network(name: str, **config) -> RecurrentGraphPolicy:
    """Build a network by name; ``make_network(net.name, **net.config())`` rebuilds ``net``."""
    try:
        cls = NETWORKS[name]
    except KeyError:
        raise ValueError(f"unknown network {name!r}; choose from {sorted(NETWORKS)}") from None
    return cls(**config)


__all__ = [
    "EGO_DIM",
    "NETWORKS",
    "NODE_DIM",
    "AttnGraph",
    "MultiHeadAttention",
    "MultiSoc",
    "RecurrentGraphPolicy",
    "build_nodes",
    "make_network",
    "masked_attention",
    "masked_softmax",
]
