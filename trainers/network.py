"""The thesis's Q-network ``D - hidden - 4`` for S simulations at once (S = 1 for one run).

``QNetwork`` holds S independent MLPs (sigmoid hidden layer, linear output, Xavier uniform
weights, zero biases; thesis section 4.3) evaluated as one batched matmul. Every engine uses
it, so one simulation computes exactly the same numbers whether it runs alone or as member 0
of a batch of one.

Member ``i`` sees inputs zero-padded from its own width ``D_i`` to the widest member's; its
weights for the padded inputs start at 0 and, since those inputs are always 0, get zero
gradient and stay 0, so padding changes no result beyond float rounding. Each member is
initialised from its own generator (seeded with its simulation's seed), independently of the
other members.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from warehouse import N_ACTIONS


class QNetwork(nn.Module):
    """S thesis MLPs. ``forward``: ``[S, D]`` -> ``[S, 4]`` (one input per member) or
    ``[S, B, D]`` -> ``[S, B, 4]``; member ``i`` only ever sees row ``i``. Parameters:
    ``w1`` ``[S, D, H]``, ``b1`` ``[S, 1, H]``, ``w2`` ``[S, H, 4]``, ``b2`` ``[S, 1, 4]``,
    float32."""

    def __init__(
        self, widths: list[int], seeds: list[int], hidden: int = 50, n_actions: int = N_ACTIONS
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

    @property
    def members(self) -> int:
        return self.w1.shape[0]

    @property
    def n_actions(self) -> int:
        """The output width: 4 moves, 5 with the collect action."""
        return self.w2.shape[2]

    @property
    def layers(self) -> list[int]:
        """``[D, hidden, 4]`` of member 0 (the thesis's 32-50-4 on simple_3)."""
        return [self.widths[0], self.w1.shape[2], self.w2.shape[2]]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        single = x.dim() == 2
        if single:
            x = x.unsqueeze(1)
        hidden = torch.sigmoid(torch.baddbmm(self.b1, x, self.w1))
        q = torch.baddbmm(self.b2, hidden, self.w2)
        return q.squeeze(1) if single else q

    def member(self, i: int) -> nn.Sequential:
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

    def member_state(self, i: int) -> dict[str, torch.Tensor]:
        """The state dict of a one-member ``QNetwork`` holding member ``i`` (unpadded)."""
        fan_in = self.widths[i]
        return {
            "w1": self.w1[i : i + 1, :fan_in].detach().clone(),
            "b1": self.b1[i : i + 1].detach().clone(),
            "w2": self.w2[i : i + 1].detach().clone(),
            "b2": self.b2[i : i + 1].detach().clone(),
        }


def policy_entries(state: dict[str, torch.Tensor]) -> dict:
    """A trained policy as checkpoint entries, the one format every engine and the suites write
    and :func:`policy_network` reads: ``n_inputs`` (the input width) and ``network`` (the
    one-member state dict ``state``, from :meth:`QNetwork.member_state`)."""
    return {"n_inputs": int(state["w1"].shape[1]), "network": state}


def policy_network(entries: dict, hidden: int) -> QNetwork:
    """The one-member :class:`QNetwork` of :func:`policy_entries`' entries (``hidden`` units).
    Raises ``KeyError`` for a missing entry, ``RuntimeError`` / ``ValueError`` for weights
    that do not fit."""
    net = QNetwork([int(entries["n_inputs"])], [0], hidden)
    net.load_state_dict(entries["network"])
    return net


def _xavier(fan_out: int, fan_in: int, generator: torch.Generator) -> torch.Tensor:
    bound = math.sqrt(6.0 / (fan_in + fan_out))
    return (torch.rand(fan_out, fan_in, generator=generator) * 2 - 1) * bound


class RobotQ(nn.Module):
    """The members' Q-values of every robot of a fleet: ``[S, ..., n, D]`` -> ``[S, ..., n, 4]``.

    With ``agent_id`` a one-hot robot index (n entries) is appended to each robot's
    observation first, so the network's input width is ``D + n``. With ``masked``, the forward
    takes a second input ``[S, ..., n]`` bool and zeroes the values of robots that are not on
    the grid (the mixers' convention: a robot that has left adds nothing to the team value).
    """

    def __init__(self, net: QNetwork, robots: int, agent_id: bool = False) -> None:
        super().__init__()
        self.net, self.robots, self.agent_id = net, robots, agent_id

    @property
    def n_actions(self) -> int:
        return self.net.n_actions

    def forward(self, obs: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        obs = with_robot_ids(obs, obs.shape[-2] if self.agent_id else 0)
        members = obs.shape[0]
        q = self.net(obs.reshape(members, -1, obs.shape[-1])).reshape(*obs.shape[:-1], -1)
        return q if mask is None else q * mask.unsqueeze(-1).to(q.dtype)


def robot_ids(agent_id: bool, robots: int) -> int:
    """How many one-hot robot ids end each robot's network input: n with ``agent_id`` in a
    fleet of n, else 0. The one rule for training, acting, checkpoints and greedy play."""
    return robots if agent_id and robots > 1 else 0


def with_robot_ids(obs: torch.Tensor, ids: int, index: torch.Tensor | None = None) -> torch.Tensor:
    """``obs`` ``[..., k, D]`` with each row's one-hot robot index among ``ids`` robots
    appended (``[..., k, D + ids]``); ``index`` int64 ``[k]``: which robots the k rows are
    (default: all of them, k = ids, in order). ``ids`` = 0: ``obs`` unchanged."""
    if not ids:
        return obs
    onehot = torch.eye(ids, dtype=obs.dtype)
    if index is not None:
        onehot = onehot[index]
    return torch.cat([obs, onehot.expand(*obs.shape[:-2], *onehot.shape)], dim=-1)
