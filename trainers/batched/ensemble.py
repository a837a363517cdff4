"""``EnsembleMLP``: S independent thesis MLPs ``D - hidden - 4`` evaluated as one batched matmul.

Member ``i`` sees inputs ``[..., D]`` zero-padded from its own width ``D_i``; its weights for the
padded inputs start at 0 and, since those inputs are always 0, get zero gradient and stay 0, so
padding changes nothing. Each member is initialised from its own seed (Xavier uniform with its
own fan-in, zero biases), independently of the other members.
"""

from __future__ import annotations

import math

import torch
from torch import nn


class EnsembleMLP(nn.Module):
    """Inputs ``[S, D]`` -> Q-values ``[S, 4]`` (acting) or ``[S, B, D]`` -> ``[S, B, 4]``
    (learning); member ``i`` only ever sees row ``i``."""

    def __init__(
        self, widths: list[int], seeds: list[int], hidden: int = 50, n_actions: int = 4
    ) -> None:
        super().__init__()
        if len(widths) != len(seeds):
            raise ValueError("one width and one seed per member")
        members, width = len(widths), max(widths)
        w1 = torch.zeros(members, width, hidden)
        w2 = torch.zeros(members, hidden, n_actions)
        for i, (fan_in, seed) in enumerate(zip(widths, seeds)):
            generator = torch.Generator().manual_seed(seed)
            w1[i, :fan_in] = _xavier(hidden, fan_in, generator).T
            w2[i] = _xavier(n_actions, hidden, generator).T
        self.w1 = nn.Parameter(w1)
        self.b1 = nn.Parameter(torch.zeros(members, 1, hidden))
        self.w2 = nn.Parameter(w2)
        self.b2 = nn.Parameter(torch.zeros(members, 1, n_actions))
        self.widths = list(widths)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        single = x.dim() == 2
        if single:
            x = x.unsqueeze(1)
        hidden = torch.sigmoid(torch.baddbmm(self.b1, x, self.w1))
        q = torch.baddbmm(self.b2, hidden, self.w2)
        return q.squeeze(1) if single else q

    def member(self, i: int) -> nn.Module:
        """Member ``i`` as a plain ``nn.Sequential`` (Linear, Sigmoid, Linear) copy."""
        fan_in = self.widths[i]
        hidden, n_actions = self.w2.shape[1], self.w2.shape[2]
        net = nn.Sequential(nn.Linear(fan_in, hidden), nn.Sigmoid(), nn.Linear(hidden, n_actions))
        with torch.no_grad():
            net[0].weight.copy_(self.w1[i, :fan_in].T)
            net[0].bias.copy_(self.b1[i, 0])
            net[2].weight.copy_(self.w2[i].T)
            net[2].bias.copy_(self.b2[i, 0])
        return net


def _xavier(fan_out: int, fan_in: int, generator: torch.Generator) -> torch.Tensor:
    bound = math.sqrt(6.0 / (fan_in + fan_out))
    return (torch.rand(fan_out, fan_in, generator=generator) * 2 - 1) * bound
