"""``EnsembleEpsilonGreedy``: the thesis's three-phase schedule for each of S simulations.

All simulations step together, so all memories fill at the same step (``capacity`` steps);
episodes end at different steps, so epsilon is per simulation. Random numbers come from one
generator per simulation, drawn in blocks, so a simulation's stream is the same whatever the
other members of the batch are.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type


class EnsembleEpsilonGreedy(TensorDictModuleBase):
    """Replaces ``action`` ``[S]`` by a random action with each simulation's epsilon; writes
    ``epsilon`` ``[S, 1]``. Reads ``steps`` ``[S]`` (0 on an episode's first step)."""

    def __init__(
        self,
        seeds: list[int],
        capacity: int,
        eps_init: float = 1.0,
        eps_decay: float = 0.995,
        eps_min: float = 0.2,
        n_actions: int = 4,
        block: int = 512,
    ) -> None:
        super().__init__()
        self.in_keys = ["action", "steps"]
        self.out_keys = ["action", "epsilon"]
        self.capacity, self.eps_decay, self.eps_min = capacity, eps_decay, eps_min
        self.n_actions, self.block = n_actions, block
        members = len(seeds)
        self.eps = torch.full((members,), float(eps_init), dtype=torch.float64)
        self.episodes = torch.zeros(members, dtype=torch.int64)
        self.calls = 0
        self.generators = [torch.Generator().manual_seed(s) for s in seeds]
        self._uniform = torch.empty(members, block)
        self._random = torch.empty(members, block, dtype=torch.int64)
        self._cursor = block

    def state(self) -> dict:
        """Counters, generators and the undrawn random numbers, as tensors and plain data."""
        return {
            "eps": self.eps.clone(),
            "episodes": self.episodes.clone(),
            "calls": self.calls,
            "generators": [g.get_state() for g in self.generators],
            "uniform": self._uniform.clone(),
            "random": self._random.clone(),
            "cursor": self._cursor,
        }

    def load_state(self, state: dict) -> None:
        self.eps, self.episodes = state["eps"].clone(), state["episodes"].clone()
        self.calls, self._cursor = int(state["calls"]), int(state["cursor"])
        for g, s in zip(self.generators, state["generators"]):
            g.set_state(s)
        self._uniform, self._random = state["uniform"].clone(), state["random"].clone()

    def _refill(self) -> None:
        for i, generator in enumerate(self.generators):
            self._uniform[i] = torch.rand(self.block, generator=generator)
            self._random[i] = torch.randint(self.n_actions, (self.block,), generator=generator)
        self._cursor = 0

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict
        full = self.calls >= self.capacity
        if self.calls > 0:
            new_episode = tensordict.get("steps").reshape(-1) == 0
            self.episodes += new_episode
            if full:
                decayed = torch.clamp(self.eps * self.eps_decay, min=self.eps_min)
                self.eps = torch.where(new_episode, decayed, self.eps)
        epsilon = self.eps if full else torch.ones_like(self.eps)
        if self._cursor == self.block:
            self._refill()
        explore = self._uniform[:, self._cursor] < epsilon
        random = self._random[:, self._cursor]
        self._cursor += 1
        tensordict.set("action", torch.where(explore, random, tensordict.get("action")))
        tensordict.set("epsilon", epsilon.to(torch.float32).unsqueeze(-1))
        self.calls += 1
        return tensordict
