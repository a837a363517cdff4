"""The acting policy of every DQN engine: Q-network, argmax and the thesis's exploration in one
TorchRL module.

TorchRL's ``EGreedyModule`` anneals linearly per frame; the thesis's schedule is per episode
(:mod:`trainers.schedule`). ``ThesisPolicy`` reads observations ``[S * n, D]`` laid out as S
simulations of n robots (one run: ``[n, D]`` with S = 1; the batched engine: ``[S, D]`` with
n = 1; ``[S * W * n, D]`` when each simulation steps W worlds, a run on many maps), computes
the Q-values of every member with the shared :class:`~trainers.network.QNetwork`, takes the
argmax and, under ``ExplorationType.RANDOM``, replaces it by a random action with each
simulation's epsilon. It learns of a new episode from the env's step counter (0 on an
episode's first step), so the schedule is exact whatever the collector's batch size, and it
writes the epsilon it used under ``"epsilon"``.

Random numbers come from one generator per simulation (seed ``s + EXPLORATION_SEED``), drawn
in blocks of ``block`` steps, so a simulation's stream is the same whatever else runs beside
it. Counters, generators and undrawn numbers are its state for checkpoints.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.envs.utils import ExplorationType, exploration_type

from .keys import EPSILON_KEY
from .network import QNetwork, RobotQ
from .schedule import ThesisSchedule


class ThesisPolicy(TensorDictModuleBase):
    """Greedy-or-random actions for S simulations of n robots.

    Args:
        net: the members' Q-network (S members), or a module over ``[S, n, D]`` that
            evaluates it per robot (:class:`~trainers.network.RobotQ`, for robot ids).
        schedule: the members' epsilon schedule.
        seeds: one exploration seed per member.
        robots: n, robots per simulation.
        worlds: W, worlds each simulation steps together (one learner over many worlds;
            1: its one world). Observations are then ``[S * W * n, D]``, world-major.
        obs_key, action_key, steps_key: where observations ``[S * n, D]`` float32 are read,
            actions ``[S * n]`` int64 written and step counters ``[S * n]`` int64 read.
        mask_key: where ``[S * n]`` bool live-robot flags are read (fleets), or None.
        value_key: where Q-values ``[S * n, 4]`` are written, or None.
    """

    def __init__(
        self,
        net: QNetwork | RobotQ,
        schedule: ThesisSchedule,
        seeds: list[int],
        robots: int = 1,
        obs_key="observation",
        action_key="action",
        steps_key="steps",
        mask_key=None,
        value_key=None,
        block: int = 512,
        worlds: int = 1,
    ) -> None:
        super().__init__()
        self.net = net
        self.in_keys = [obs_key, steps_key] + ([mask_key] if mask_key else [])
        self.out_keys = [action_key, EPSILON_KEY] + ([value_key] if value_key else [])
        # Plain attributes, out of nn.Module's __setattr__ path (this runs every env step).
        self.__dict__["_s"] = _PolicyState(
            schedule, len(seeds), robots, block, obs_key, action_key, steps_key, mask_key,
            value_key, [torch.Generator().manual_seed(s) for s in seeds], net.n_actions, worlds,
        )  # fmt: skip

    @property
    def schedule(self) -> ThesisSchedule:
        return self._s.schedule

    @property
    def generators(self) -> list[torch.Generator]:
        return self._s.generators

    @property
    def calls(self) -> int:
        return self._s.calls

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        s = self._s
        obs = tensordict.get(s.obs_key)
        shape = obs.shape[:-1]
        with torch.no_grad():
            if s.worlds == 1:
                q = self.net(obs.reshape(s.members, s.robots, obs.shape[-1]))
            else:
                q = self.net(obs.reshape(s.members, s.worlds, s.robots, obs.shape[-1]))
        action = q.argmax(dim=-1).reshape(s.members, s.worlds * s.robots)  # [S, W * n]
        if s.value_key is not None:
            tensordict.set(s.value_key, q.reshape(*shape, q.shape[-1]))
        if exploration_type() in (ExplorationType.RANDOM, None):
            action = self._explore(tensordict, action.numpy())
        tensordict.set(s.action_key, action.reshape(shape))
        return tensordict

    def _explore(self, tensordict: TensorDictBase, greedy: np.ndarray) -> torch.Tensor:
        s = self._s
        members, worlds, robots = s.members, s.worlds, s.robots
        if s.mask_key is not None:
            alive = tensordict.get(s.mask_key).numpy().reshape(members, worlds, robots)
        else:
            alive = None
        if s.calls > 0:
            first = tensordict.get(s.steps_key).numpy().reshape(members, worlds, robots) == 0
            if alive is not None:
                first &= alive
            ended = first.any(axis=2)  # [S, W]: the world's episode ended at the last step
            s.schedule.end_episodes(ended[:, 0] if worlds == 1 else ended.sum(axis=1))
        epsilon = s.schedule.epsilon()
        if s.cursor == s.block:
            s.refill()
        explore = s.uniform[:, s.cursor] < epsilon[:, None]
        action = np.where(explore, s.random[:, s.cursor], greedy)
        s.cursor += 1
        # one stored row per world and env step (a team row in a fleet)
        s.schedule.record(worlds)
        s.calls += 1
        eps = np.repeat(epsilon.astype(np.float32), worlds)  # [S * W]
        tensordict.set(EPSILON_KEY, torch.from_numpy(eps).reshape(*tensordict.shape, 1))
        return torch.from_numpy(action)

    def exploration_state(self) -> dict:
        """Schedule, counters, generators and undrawn numbers, as tensors and plain data."""
        s = self._s
        return {
            "schedule": s.schedule.state_dict(),
            "calls": s.calls,
            "generators": [g.get_state() for g in s.generators],
            "uniform": torch.from_numpy(s.uniform.copy()),
            "random": torch.from_numpy(s.random.copy()),
            "cursor": s.cursor,
        }

    def load_exploration_state(self, state: dict) -> None:
        s = self._s
        s.schedule.load_state_dict(state["schedule"])
        s.calls, s.cursor = int(state["calls"]), int(state["cursor"])
        for g, saved in zip(s.generators, state["generators"]):
            g.set_state(saved)
        s.uniform, s.random = state["uniform"].numpy().copy(), state["random"].numpy().copy()


class _PolicyState:
    """The policy's per-step state: counters, keys and the undrawn random numbers
    ``[S, block, n]`` (uniform float32, actions int64) of each member's generator."""

    def __init__(
        self, schedule, members, robots, block, obs_key, action_key, steps_key, mask_key,
        value_key, generators, n_actions=4, worlds=1,
    ) -> None:  # fmt: skip
        self.schedule, self.members, self.robots, self.block = schedule, members, robots, block
        self.worlds = worlds
        self.n_actions = n_actions  # random actions are drawn from 0..n_actions-1
        self.obs_key, self.action_key, self.steps_key = obs_key, action_key, steps_key
        self.mask_key, self.value_key, self.generators = mask_key, value_key, generators
        self.calls, self.cursor = 0, block
        self.uniform = np.empty((members, block, worlds * robots), dtype=np.float32)
        self.random = np.empty((members, block, worlds * robots), dtype=np.int64)

    def refill(self) -> None:
        shape = (self.block, self.worlds * self.robots)
        for i, generator in enumerate(self.generators):
            self.uniform[i] = torch.rand(shape, generator=generator).numpy()
            self.random[i] = torch.randint(self.n_actions, shape, generator=generator).numpy()
        self.cursor = 0
