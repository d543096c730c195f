"""Multiply-accumulate count per frame of the exported (plain-conv) models.

Counts Conv1d (Cout*Cin/groups*K*Lout) and Linear (in*out) MACs by running
one frame through `PlainCNN` with forward hooks. Element-wise work (ELU,
BatchNorm is folded, max-pool, residual adds, sigmoid) is not counted; it is
< 1 % of the total for both models. The kernel MLP is evaluated once at
export and costs nothing per frame.
"""

from __future__ import annotations

import torch
import torch.nn as nn

import model as M


def count(plain: nn.Module, bins: int = 513) -> int:
    total = 0

    def conv_hook(mod, inp, out):
        nonlocal total
        total += out.shape[1] * (mod.in_channels // mod.groups) * mod.kernel_size[0] * out.shape[2]

    def lin_hook(mod, inp, out):
        nonlocal total
        total += mod.in_features * mod.out_features

    hs = []
    for m in plain.modules():
        if isinstance(m, nn.Conv1d):
            hs.append(m.register_forward_hook(conv_hook))
        elif isinstance(m, nn.Linear):
            hs.append(m.register_forward_hook(lin_hook))
    with torch.no_grad():
        plain(torch.zeros(1, bins))
    for h in hs:
        h.remove()
    return total


def summary(name: str, m: M.CKCNN) -> dict:
    plain = M.PlainCNN(m)
    return {
        "model": name,
        "params_trainable": sum(p.numel() for p in m.parameters()),
        "params_exported": sum(p.numel() for p in plain.parameters()),
        "macs_per_frame": count(plain),
    }


if __name__ == "__main__":
    for name, build in M.BUILDERS.items():
        print(summary(name, build()))
