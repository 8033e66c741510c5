"""A GRU over a whole sequence with resets, as one autograd node (the PPO update's recurrence).

``RecurrentGraphPolicy.forward_sequence`` runs the GRU over the ``T`` steps of a chunk. Through
``nn.GRUCell`` that is two small matrix products and a dozen small element-wise ops per step,
each recorded by autograd and each given its own backward node: on the CPU, at the update's
batch of a few dozen rows, the per-op overhead is most of the cost. Here:

* the input gates of all ``T`` steps are one matrix product (``x W_ih^T + b_ih``, ``(T*N, 3H)``);
* the loop runs without autograd and keeps what the backward needs (the gate activations);
* the backward is written out (the GRU's own derivative, the loop backwards in time), with the
  weight gradients as two matrix products over the whole sequence.

The maths are ``nn.GRUCell``'s (PyTorch's gate order r, z, n)::

    r = sigmoid(gi_r + gh_r),  z = sigmoid(gi_z + gh_z),  n = tanh(gi_n + r * gh_n)
    h' = (h - n) * z + n               with h zeroed first on rows that reset at this step

equal to the cell's outputs up to float rounding (the products are batched differently). Acting
and evaluation keep ``nn.GRUCell``.
"""

from __future__ import annotations

import torch
from torch.nn import functional as F


class _GRUSequence(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x, h0, resets, w_ih, w_hh, b_ih, b_hh):
        t, n, _ = x.shape
        hs = w_hh.shape[1]
        gi = F.linear(x, w_ih, b_ih)  # (T, N, 3H)
        restart = resets.to(torch.bool).unsqueeze(-1)  # (T, N, 1)
        zero = torch.zeros((), dtype=x.dtype)
        out = x.new_empty(t, n, hs)
        h_prev = x.new_empty(t, n, hs)  # the hidden entering each step, after its reset
        rz = x.new_empty(t, n, 2 * hs)
        new = x.new_empty(t, n, hs)
        ghn = x.new_empty(t, n, hs)
        h = h0
        w_hh_t = w_hh.t()
        for i in range(t):
            # where(), not a multiply: a stale non-finite hidden cannot leak through a reset
            hp = torch.where(restart[i], zero, h, out=h_prev[i])
            gh = torch.addmm(b_hh, hp, w_hh_t)  # (N, 3H)
            g = gi[i]
            torch.sigmoid(torch.add(g[:, : 2 * hs], gh[:, : 2 * hs]), out=rz[i])
            ghn[i] = gh[:, 2 * hs :]
            torch.tanh(torch.addcmul(g[:, 2 * hs :], rz[i, :, :hs], ghn[i]), out=new[i])
            h = torch.addcmul(new[i], hp - new[i], rz[i, :, hs:], out=out[i])
        ctx.save_for_backward(x, restart, w_ih, w_hh, h_prev, rz, new, ghn)
        return out

    @staticmethod
    def backward(ctx, d_out):
        x, restart, w_ih, w_hh, h_prev, rz, new, ghn = ctx.saved_tensors
        t, n, hs = h_prev.shape
        dgi = x.new_empty(t, n, 3 * hs)
        dgh = x.new_empty(t, n, 3 * hs)
        dh = torch.zeros_like(h_prev[0])
        zero = torch.zeros((), dtype=x.dtype)
        for i in range(t - 1, -1, -1):
            dh = dh + d_out[i]
            r, z, nn_, hp = rz[i, :, :hs], rz[i, :, hs:], new[i], h_prev[i]
            dn = dh * (1.0 - z)
            dz = dh * (hp - nn_)
            dan = dn * (1.0 - nn_ * nn_)
            dr = dan * ghn[i]
            dgh[i, :, 2 * hs :] = dan * r
            dgi[i, :, 2 * hs :] = dan
            rz_i = rz[i]
            drz = torch.cat([dr, dz], -1) * rz_i * (1.0 - rz_i)
            dgi[i, :, : 2 * hs] = drz
            dgh[i, :, : 2 * hs] = drz
            dhp = torch.addmm(dh * z, dgh[i], w_hh)
            dh = torch.where(restart[i], zero, dhp)
        dgi2, dgh2 = dgi.reshape(t * n, -1), dgh.reshape(t * n, -1)
        dx = (dgi2 @ w_ih).reshape(x.shape) if ctx.needs_input_grad[0] else None
        dw_ih = dgi2.t() @ x.reshape(t * n, -1)
        dw_hh = dgh2.t() @ h_prev.reshape(t * n, hs)
        return dx, dh, None, dw_ih, dw_hh, dgi2.sum(0), dgh2.sum(0)


def gru_sequence(gru: torch.nn.GRUCell, x: torch.Tensor, h0: torch.Tensor, resets: torch.Tensor):
    """``x (T, N, in)``, ``h0 (N, H)``, ``resets (T, N)`` -> the hidden states ``(T, N, H)`` of
    the loop ``h = gru(x_t, where(reset_t, 0, h))``, with gradients."""
    return _GRUSequence.apply(x, h0, resets, gru.weight_ih, gru.weight_hh, gru.bias_ih, gru.bias_hh)


__all__ = ["gru_sequence"]
