"""The acting policy of every DQN engine: Q-network, argmax and the thesis's exploration in one
TorchRL module.

TorchRL's ``EGreedyModule`` anneals linearly per frame; the thesis's schedule is per episode
(:mod:`trainers.schedule`). ``ThesisPolicy`` reads observations ``[S * n, D]`` laid out as S
simulations of n robots (one run: ``[n, D]`` with S = 1; the batched engine: ``[S, D]`` with
n = 1), computes the Q-values of every member with the shared :class:`~trainers.network.QNetwork`,
takes the argmax and, under ``ExplorationType.RANDOM``, replaces it by a random action with each
simulation's epsilon. It learns of a new episode from the env's step counter (0 on an
episode's first step), so the schedule is exact whatever the collector's batch size, and it
writes the epsilon it used under ``"epsilon"``.

Random numbers come from one generator per simulation (seed ``s + EXPLORATION_SEED``), drawn
in blocks of ``block`` steps, so a simulation's stream is the same whatever else runs beside
it. Counters, generators and undrawn numbers are its state for checkpoints.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type

from warehouse import N_ACTIONS

from .keys import EPSILON_KEY
from .network import QNetwork
from .schedule import ThesisSchedule


class ThesisPolicy(TensorDictModuleBase):
    """Greedy-or-random actions for S simulations of n robots.

    Args:
        net: the members' Q-network (S members).
        schedule: the members' epsilon schedule.
        seeds: one exploration seed per member.
        robots: n, robots per simulation.
        obs_key, action_key, steps_key: where observations ``[S * n, D]`` float32 are read,
            actions ``[S * n]`` int64 written and step counters ``[S * n]`` int64 read.
        mask_key: where ``[S * n]`` bool live-robot flags are read (fleets), or None.
        value_key: where Q-values ``[S * n, 4]`` are written, or None.
    """

    def __init__(
        self,
        net: QNetwork,
        schedule: ThesisSchedule,
        seeds: list[int],
        robots: int = 1,
        obs_key="observation",
        action_key="action",
        steps_key="steps",
        mask_key=None,
        value_key=None,
        block: int = 512,
    ) -> None:
        super().__init__()
        self.net, self.schedule = net, schedule
        self.members, self.robots, self.block = len(seeds), robots, block
        self.obs_key, self.action_key, self.steps_key = obs_key, action_key, steps_key
        self.mask_key, self.value_key = mask_key, value_key
        self.in_keys = [obs_key, steps_key] + ([mask_key] if mask_key else [])
        self.out_keys = [action_key, EPSILON_KEY] + ([value_key] if value_key else [])
        self.calls = 0
        self.generators = [torch.Generator().manual_seed(s) for s in seeds]
        self._uniform = torch.empty(self.members, block, robots)
        self._random = torch.empty(self.members, block, robots, dtype=torch.int64)
        self._cursor = block

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        obs = tensordict.get(self.obs_key)
        shape = obs.shape[:-1]
        with torch.no_grad():
            q = self.net(obs.reshape(self.members, self.robots, obs.shape[-1]))
        action = q.argmax(dim=-1)  # [S, n]
        if self.value_key is not None:
            tensordict.set(self.value_key, q.reshape(*shape, q.shape[-1]))
        if exploration_type() in (ExplorationType.RANDOM, None):
            action = self._explore(tensordict, action)
        tensordict.set(self.action_key, action.reshape(shape))
        return tensordict

    def _explore(self, tensordict: TensorDictBase, greedy: torch.Tensor) -> torch.Tensor:
        members, robots = self.members, self.robots
        if self.mask_key is not None:
            alive = tensordict.get(self.mask_key).reshape(members, robots)
        else:
            alive = torch.ones(members, robots, dtype=torch.bool)
        if self.calls > 0:
            first_step = tensordict.get(self.steps_key).reshape(members, robots) == 0
            self.schedule.end_episodes((first_step & alive).any(dim=1).numpy())
        epsilon = torch.from_numpy(self.schedule.epsilon())
        if self._cursor == self.block:
            self._refill()
        explore = self._uniform[:, self._cursor] < epsilon[:, None]
        action = torch.where(explore, self._random[:, self._cursor], greedy)
        self._cursor += 1
        self.schedule.record(alive.sum(dim=1).numpy())
        self.calls += 1
        batch = tensordict.shape
        tensordict.set(EPSILON_KEY, epsilon.to(torch.float32).reshape(*batch, 1))
        return action

    def _refill(self) -> None:
        shape = (self.block, self.robots)
        for i, generator in enumerate(self.generators):
            self._uniform[i] = torch.rand(shape, generator=generator)
            self._random[i] = torch.randint(N_ACTIONS, shape, generator=generator)
        self._cursor = 0

    def exploration_state(self) -> dict:
        """Schedule, counters, generators and undrawn numbers, as tensors and plain data."""
        return {
            "schedule": self.schedule.state_dict(),
            "calls": self.calls,
            "generators": [g.get_state() for g in self.generators],
            "uniform": self._uniform.clone(),
            "random": self._random.clone(),
            "cursor": self._cursor,
        }

    def load_exploration_state(self, state: dict) -> None:
        self.schedule.load_state_dict(state["schedule"])
        self.calls, self._cursor = int(state["calls"]), int(state["cursor"])
        for g, s in zip(self.generators, state["generators"]):
            g.set_state(s)
        self._uniform, self._random = state["uniform"].clone(), state["random"].clone()
