"""The Q-network for S simulations at once (S = 1 for one run): the thesis's ``D - hidden - 4``
by default, deeper MLPs on request.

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

#: Hidden-layer activations the network can use ("sigmoid": the thesis's).
ACTIVATIONS = {"sigmoid": torch.sigmoid, "relu": torch.relu}


class QNetwork(nn.Module):
    """S MLPs ``D - H x L - A`` (``L = hidden_layers`` hidden layers of ``hidden`` units,
    linear output; the thesis's is ``D - 50 - 4`` with sigmoid). ``forward``: ``[S, D]`` ->
    ``[S, A]`` (one input per member) or ``[S, B, D]`` -> ``[S, B, A]``; member ``i`` only ever
    sees row ``i``. Parameters, float32: ``w1`` ``[S, D, H]``, ``b1`` ``[S, 1, H]``, then
    ``w2``/``b2`` ... ``w{L+1}`` ``[S, H, A]``, ``b{L+1}`` ``[S, 1, A]`` (one hidden layer:
    ``w1, b1, w2, b2``, as every run before hidden_layers had). ``width``: pad the inputs to
    at least this width (a batch its widest members left keeps its ``D``). ``dueling``: the
    output layer has ``A + 1`` units, a state value V and A advantages, and ``Q = V + adv -
    mean(adv)`` (Wang et al., 2016: the values' shared part learned once, the small
    differences between actions on their own)."""

    def __init__(
        self,
        widths: list[int],
        seeds: list[int],
        hidden: int = 50,
        n_actions: int = N_ACTIONS,
        hidden_layers: int = 1,
        activation: str = "sigmoid",
        width: int | None = None,
        dueling: bool = False,
    ) -> None:
        super().__init__()
        if len(widths) != len(seeds):
            raise ValueError("one width and one seed per member")
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {', '.join(ACTIVATIONS)}")
        members, width = len(widths), max(max(widths), width or 0)
        sizes = [width] + [hidden] * hidden_layers + [n_actions + int(dueling)]
        weights = [torch.zeros(members, a, b) for a, b in zip(sizes, sizes[1:])]
        for i, (fan_in, seed) in enumerate(zip(widths, seeds)):
            generator = torch.Generator().manual_seed(seed)
            weights[0][i, :fan_in] = _xavier(sizes[1], fan_in, generator).T
            for w, (a, b) in zip(weights[1:], zip(sizes[1:], sizes[2:])):
                w[i] = _xavier(b, a, generator).T
        for k, w in enumerate(weights, start=1):
            setattr(self, f"w{k}", nn.Parameter(w))
            setattr(self, f"b{k}", nn.Parameter(torch.zeros(members, 1, w.shape[2])))
        self.depth = len(weights)  # hidden_layers + 1 weight layers
        self.dueling = dueling
        self.activation = activation
        self._act = ACTIVATIONS[activation]
        self.widths = list(widths)

    def _pairs(self) -> list[tuple[nn.Parameter, nn.Parameter]]:
        return [(getattr(self, f"w{k}"), getattr(self, f"b{k}")) for k in range(1, self.depth + 1)]

    @property
    def members(self) -> int:
        return self.w1.shape[0]

    @property
    def n_actions(self) -> int:
        """The output width: 4 moves, 5 with the collect action."""
        return self._pairs()[-1][0].shape[2] - int(self.dueling)

    @property
    def layers(self) -> list[int]:
        """``[D, H, ..., A]`` of member 0 (the thesis's 32-50-4 on simple_3; A is the output
        layer's width, A + 1 when dueling)."""
        return [self.widths[0]] + [w.shape[2] for w, _ in self._pairs()]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        single = x.dim() == 2
        if single:
            x = x.unsqueeze(1)
        if self.depth == 2:  # the thesis's one hidden layer: the hot path, written out
            hidden = self._act(torch.baddbmm(self.b1, x, self.w1))
            q = torch.baddbmm(self.b2, hidden, self.w2)
        else:
            pairs = self._pairs()
            for w, b in pairs[:-1]:
                x = self._act(torch.baddbmm(b, x, w))
            w, b = pairs[-1]
            q = torch.baddbmm(b, x, w)
        if self.dueling:
            q = dueling_values(q)
        return q.squeeze(1) if single else q

    def member(self, i: int) -> nn.Sequential:
        """Member ``i`` as a plain ``nn.Sequential`` (Linear, activation, ..., Linear) copy."""
        fan_in = self.widths[i]
        modules: list[nn.Module] = []
        pairs = self._pairs()
        for k, (w, b) in enumerate(pairs):
            rows = fan_in if k == 0 else w.shape[1]
            linear = nn.Linear(rows, w.shape[2])
            with torch.no_grad():
                linear.weight.copy_(w[i, :rows].T)
                linear.bias.copy_(b[i, 0])
            modules.append(linear)
            if k < len(pairs) - 1:
                modules.append(nn.Sigmoid() if self.activation == "sigmoid" else nn.ReLU())
        if self.dueling:
            modules.append(Dueling())
        return nn.Sequential(*modules)

    def member_state(self, i: int) -> dict[str, torch.Tensor]:
        """The state dict of a one-member ``QNetwork`` holding member ``i`` (unpadded)."""
        fan_in = self.widths[i]
        state = {}
        for k, (w, b) in enumerate(self._pairs(), start=1):
            w = w[i : i + 1, :fan_in] if k == 1 else w[i : i + 1]
            state[f"w{k}"] = w.detach().clone()
            state[f"b{k}"] = b[i : i + 1].detach().clone()
        return state


def dueling_values(out: torch.Tensor) -> torch.Tensor:
    """``[..., 1 + A]`` (V, then A advantages) -> ``[..., A]`` Q-values ``V + adv - mean(adv)``."""
    advantages = out[..., 1:]
    return out[..., :1] + advantages - advantages.mean(dim=-1, keepdim=True)


class Dueling(nn.Module):
    """:func:`dueling_values` as a module (the last layer of a dueling member's copy)."""

    def forward(self, out: torch.Tensor) -> torch.Tensor:
        return dueling_values(out)


def policy_entries(state: dict[str, torch.Tensor], n_inputs: int | None = None) -> dict:
    """A trained policy as checkpoint entries, the one format every engine and the suites write
    and :func:`trainers.q_networks.policy_network` reads: ``n_inputs`` (the input width: given,
    or read from an MLP's first weights) and ``network`` (the one-member state dict ``state``,
    from ``member_state``)."""
    width = int(state["w1"].shape[1]) if n_inputs is None else int(n_inputs)
    return {"n_inputs": width, "network": state}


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
