"""A small convolutional Q-network over the agnostic observation's view (``network = "cnn"``).

The agnostic observation (docs/RULES.md section 10.4) is L layers of an R x C egocentric view,
flattened row-major one layer after the other, then E extra inputs (the carried count, and a
fleet's one-hot robot index if any): ``D = L R C + E``. ``ConvQNetwork`` reads the view back
as an image ``[L, R, C]`` and evaluates, for each of S simulations at once:

    conv 3x3 (L -> K, stride 1) -> activation -> conv 3x3 (K -> K, stride 2) -> activation
    -> flatten (K R2 C2 features) ++ the E extra inputs -> the MLP head (QNetwork) -> A values

with ``K = conv_channels``, ``R1 = R - 2``, ``R2 = (R1 - 3) // 2 + 1`` (likewise C), no
padding. The S members' convolutions run as one grouped convolution (``groups = S``); every
parameter has the leading member dimension ``[S, ...]``, as :class:`~trainers.network.QNetwork`'s
do, so the batched engine's members leave, checkpoint and resume the same way. Each member is
initialised from its own generator (Xavier uniform, zero biases), independently of the others.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from warehouse import N_ACTIONS

from .network import ACTIVATIONS, QNetwork

#: The head's generators are seeded with the member's seed plus this (the convolutions use the
#: seed itself), so the two never share a random stream.
HEAD_SEED_OFFSET = 2**32


def conv_output(rows: int, cols: int) -> tuple[int, int]:
    """``(R2, C2)``: the second convolution's output size for an ``R x C`` view."""
    return (rows - 5) // 2 + 1, (cols - 5) // 2 + 1


class ConvQNetwork(nn.Module):
    """S CNNs (see the module doc): ``[S, B, D]`` -> ``[S, B, A]`` or ``[S, D]`` -> ``[S, A]``.

    ``view``: ``(L, R, C)``, the observation's layers and view size. Parameters, float32:
    ``c1_weight`` ``[S, K, L, 3, 3]``, ``c1_bias`` ``[S, K]``, ``c2_weight`` ``[S, K, K, 3,
    3]``, ``c2_bias`` ``[S, K]``, then the head's (``head.w1`` ``[S, K R2 C2 + E, H]`` ...).
    Every member has the same input width D (the agnostic observation's length)."""

    def __init__(
        self,
        widths: list[int],
        seeds: list[int],
        view: tuple[int, int, int],
        channels: int = 16,
        hidden: int = 256,
        n_actions: int = N_ACTIONS,
        hidden_layers: int = 2,
        activation: str = "relu",
        dueling: bool = False,
    ) -> None:
        super().__init__()
        layers, rows, cols = view
        if rows < 5 or cols < 5:
            raise ValueError(f"the view is {rows}x{cols}; the CNN needs at least 5x5")
        self.cells = layers * rows * cols
        if len(set(widths)) != 1 or widths[0] < self.cells:
            raise ValueError(
                f"the CNN reads an agnostic view of {layers} x {rows}x{cols} cells: every "
                f"member's input must be that long or longer, got widths {sorted(set(widths))}"
            )
        self.view, self.channels = (layers, rows, cols), channels
        self.extra = widths[0] - self.cells
        out_rows, out_cols = conv_output(rows, cols)
        self.features = channels * out_rows * out_cols
        members = len(widths)
        # the head first: it checks the seeds (one per member) and the activation
        self.head = QNetwork(
            [self.features + self.extra] * members,
            [seed + HEAD_SEED_OFFSET for seed in seeds],
            hidden,
            n_actions,
            hidden_layers,
            activation,
            dueling=dueling,
        )
        c1 = torch.zeros(members, channels, layers, 3, 3)
        c2 = torch.zeros(members, channels, channels, 3, 3)
        for i, seed in enumerate(seeds):
            generator = torch.Generator().manual_seed(seed)
            c1[i] = _xavier_conv(channels, layers, generator)
            c2[i] = _xavier_conv(channels, channels, generator)
        self.c1_weight, self.c2_weight = nn.Parameter(c1), nn.Parameter(c2)
        self.c1_bias = nn.Parameter(torch.zeros(members, channels))
        self.c2_bias = nn.Parameter(torch.zeros(members, channels))
        self.activation = activation
        self._act = ACTIVATIONS[activation]
        self.widths = list(widths)

    @property
    def members(self) -> int:
        return self.c1_weight.shape[0]

    @property
    def n_actions(self) -> int:
        return self.head.n_actions

    @property
    def layers(self) -> list[int]:
        """``[D, K, K, H, ..., A]``: the input, the two convolutions' channels, the head."""
        return [self.widths[0], self.channels, self.channels] + self.head.layers[1:]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        single = x.dim() == 2
        if single:
            x = x.unsqueeze(1)
        members, batch = x.shape[0], x.shape[1]
        layers, rows, cols = self.view
        grid = x[..., : self.cells].reshape(members, batch, layers, rows, cols)
        grid = grid.transpose(0, 1).reshape(batch, members * layers, rows, cols)
        k = self.channels
        h = F.conv2d(grid, self.c1_weight.reshape(members * k, layers, 3, 3),
                     self.c1_bias.reshape(-1), groups=members)  # fmt: skip
        h = self._act(h)
        h = F.conv2d(h, self.c2_weight.reshape(members * k, k, 3, 3),
                     self.c2_bias.reshape(-1), stride=2, groups=members)  # fmt: skip
        h = self._act(h).reshape(batch, members, self.features).transpose(0, 1)
        q = self.head(torch.cat([h, x[..., self.cells :]], dim=-1))
        return q.squeeze(1) if single else q

    def member(self, i: int) -> ConvMember:
        """Member ``i`` as a plain module of ``nn.Conv2d`` and ``nn.Linear`` layers (a copy)."""
        layers = self.view[0]
        k = self.channels
        first, second = nn.Conv2d(layers, k, 3), nn.Conv2d(k, k, 3, stride=2)
        with torch.no_grad():
            first.weight.copy_(self.c1_weight[i])
            first.bias.copy_(self.c1_bias[i])
            second.weight.copy_(self.c2_weight[i])
            second.bias.copy_(self.c2_bias[i])
        return ConvMember(self.view, first, second, self.activation, self.head.member(i))

    def member_state(self, i: int) -> dict[str, torch.Tensor]:
        """The state dict of a one-member ``ConvQNetwork`` holding member ``i``."""
        state = {
            name: getattr(self, name)[i : i + 1].detach().clone()
            for name in ("c1_weight", "c1_bias", "c2_weight", "c2_bias")
        }
        state.update({f"head.{k}": v for k, v in self.head.member_state(i).items()})
        return state


def _xavier_conv(out_channels: int, in_channels: int, generator: torch.Generator) -> torch.Tensor:
    """``[out, in, 3, 3]`` Xavier uniform (fan in ``9 in``, fan out ``9 out``, as
    ``torch.nn.init.xavier_uniform_`` counts a convolution's)."""
    bound = math.sqrt(6.0 / (9 * in_channels + 9 * out_channels))
    return (torch.rand(out_channels, in_channels, 3, 3, generator=generator) * 2 - 1) * bound


class ConvMember(nn.Module):
    """One trained CNN for greedy play: observations ``[..., D]`` -> values ``[..., A]``."""

    def __init__(
        self,
        view: tuple[int, int, int],
        first: nn.Conv2d,
        second: nn.Conv2d,
        activation: str,
        head: nn.Sequential,
    ) -> None:
        super().__init__()
        self.view, self.first, self.second, self.head = view, first, second, head
        self.act = nn.Sigmoid() if activation == "sigmoid" else nn.ReLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        lead = x.shape[:-1]
        layers, rows, cols = self.view
        cells = layers * rows * cols
        flat = x.reshape(-1, x.shape[-1])
        h = self.act(self.second(self.act(self.first(flat[:, :cells].reshape(-1, *self.view)))))
        q = self.head(torch.cat([h.flatten(1), flat[:, cells:]], dim=-1))
        return q.reshape(*lead, q.shape[-1])
