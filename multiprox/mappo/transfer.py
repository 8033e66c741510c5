"""One host-to-device copy per rollout step.

The worlds run on the CPU (numpy / numba); the networks may run on an accelerator. Everything a
rollout step sends to the device -- the next observation, the rewards and episode flags, the
reset flags, the global state, and at time-limit steps the final observation -- goes as one
float32 block (:class:`DeviceBatch`): one copy from a pinned host buffer, then views on the
device, with bool fields restored exactly (0/1 in float32). The actions come back as one
device-to-host copy. On the CPU the same code runs (the block is a fresh tensor per step), so
the CUDA path is the tested path.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch


class DeviceBatch:
    """``batch(arrays)``: numpy arrays (name -> array) -> device tensors (name -> tensor, same
    shape; float32, or bool where the array is bool) in one copy."""

    def __init__(self, device: torch.device | str):
        self.device = torch.device(device)
        self.pinned = self.device.type == "cuda"
        self._host: torch.Tensor | None = None

    def _host_block(self, total: int) -> torch.Tensor:
        if not self.pinned:  # the CPU tensors returned alias the block: a fresh one every call
            return torch.empty(total, dtype=torch.float32)
        if self._host is None or self._host.numel() < total:
            self._host = torch.empty(max(total, 1), dtype=torch.float32, pin_memory=True)
        return self._host[:total]

    def __call__(self, arrays: Mapping[str, np.ndarray]) -> dict[str, torch.Tensor]:
        items = [(k, np.asarray(a)) for k, a in arrays.items()]
        total = sum(a.size for _, a in items)
        host = self._host_block(total)
        flat = host.numpy()
        off = 0
        for _, a in items:
            flat[off : off + a.size] = a.reshape(-1)  # float32 cast (bools: exactly 0 / 1)
            off += a.size
        # a blocking copy: the pinned block is reused at the next call
        block = host.to(self.device) if self.pinned else host
        out, off = {}, 0
        for k, a in items:
            t = block[off : off + a.size].reshape(a.shape)
            out[k] = t != 0 if a.dtype == np.bool_ else t
            off += a.size
        return out


def rows(obs: Mapping[str, np.ndarray], lead_dims: int = 2) -> dict[str, np.ndarray]:
    """Env arrays with ``lead_dims`` leading axes (B, K) -> one row axis (as ``obs_to_torch``)."""
    out = {}
    for k, v in obs.items():
        v = np.asarray(v)
        out[k] = v.reshape(int(np.prod(v.shape[:lead_dims])), *v.shape[lead_dims:])
    return out
