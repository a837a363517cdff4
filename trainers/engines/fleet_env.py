"""``BatchedFleetEnv``: S fleet worlds of one map as one TorchRL env, stepped by the batched rules.

:func:`warehouse.rules.step` and :func:`warehouse.rules.observe` take a leading batch
dimension, so S simulations of one fleet world step as one numpy computation. The output is
the PettingZoo wrapper's fleet layout (:mod:`trainers.engines.wrapper`) with a batch dimension
``[S]`` in front, entry for entry the same numbers, so the fleet engines share every
conversion (:mod:`trainers.engines.fleet_rows`) and a batch of one reproduces a run through
PettingZoo exactly:

- ``("robot", "observation")`` float32 ``[S, n, D]`` (zeros for robots that left at an earlier
  step), ``("robot", "action")`` int64 ``[S, n]``, ``("robot", "mask")`` bool ``[S, n]`` (on
  the grid), ``("robot", "reward")`` float32 ``[S, n, 1]``, ``("robot", "done" | "terminated" |
  "truncated")`` bool ``[S, n, 1]`` (True for robots that left earlier),
  ``("robot", "info", "blocked" | "bumped" | "carrying" | "steps")`` float32 ``[S, n]`` and
  ``("robot", "info", "position")`` ``[S, n, 2]`` (zeros for robots that left earlier);
- root ``done`` / ``terminated`` / ``truncated`` bool ``[S, 1]``: every robot's flag.

Worlds reset individually (TorchRL's ``"_reset"`` masks).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from warehouse import N_ACTIONS, ObservationConfig, Rewards, rules
from warehouse.types import State

from ..keys import GROUP
from ..worlds import WorldSpec

FLAG_KEYS = ("done", "terminated", "truncated")
#: The info entries held as columns of one float array, in this order (and ``position``).
INFO_COLUMNS = ("blocked", "bumped", "carrying", "steps")


class BatchedFleetEnv(EnvBase):
    """S copies of one fleet world (see the module doc)."""

    def __init__(self, world: WorldSpec, members: int, rewards: Rewards = Rewards()) -> None:
        super().__init__(batch_size=torch.Size([members]), device="cpu")
        self.world, self.rewards = world, rewards
        self.layout = world.layout()
        self.config = ObservationConfig(world.vision, world.pieces_array, world.position)
        self.max_steps = world.max_steps
        s, n = members, self.layout.n_robots
        self.robots, self.width = n, self.config.size(self.layout)
        self._state = rules.initial_state(self.layout, s)
        self._last = self._reset_output(np.ones(s, dtype=bool), None)
        self._pending: dict | None = None
        robot = Composite(
            observation=Bounded(0.0, 1.0, (s, n, self.width), dtype=torch.float32),
            mask=Categorical(2, (s, n), dtype=torch.bool),
            info=Composite(
                blocked=Unbounded((s, n)),
                bumped=Unbounded((s, n)),
                carrying=Unbounded((s, n)),
                position=Unbounded((s, n, 2)),
                steps=Unbounded((s, n)),
                shape=(s, n),
            ),
            shape=(s, n),
        )
        self.observation_spec = Composite({GROUP: robot}, shape=(s,))
        self.action_spec = Composite(
            {GROUP: Composite(action=Categorical(N_ACTIONS, (s, n)), shape=(s, n))}, shape=(s,)
        )
        self.reward_spec = Composite(
            {GROUP: Composite(reward=Unbounded((s, n, 1)), shape=(s, n))}, shape=(s,)
        )
        flags = {k: Categorical(2, (s, n, 1), dtype=torch.bool) for k in FLAG_KEYS}
        self.done_spec = Composite(
            {GROUP: Composite(flags, shape=(s, n))},
            done=Categorical(2, (s, 1), dtype=torch.bool),
            terminated=Categorical(2, (s, 1), dtype=torch.bool),
            truncated=Categorical(2, (s, 1), dtype=torch.bool),
            shape=(s,),
        )

    # -- TorchRL ---------------------------------------------------------------------------

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            mask = tensordict.get("_reset", None)
            if mask is None and (GROUP, "_reset") in tensordict.keys(include_nested=True):
                mask = tensordict.get((GROUP, "_reset")).reshape(len(self._state.steps), -1).any(-1)
        if mask is None and self._pending is not None:
            self._restore(self._pending)
            return self._last.clone()
        worlds = len(self._state.steps)
        chosen = np.ones(worlds, dtype=bool) if mask is None else mask.reshape(-1).numpy()
        fresh = rules.initial_state(self.layout, worlds)
        state = self._state
        self._state = State(
            positions=np.where(chosen[:, None, None], fresh.positions, state.positions),
            owner=np.where(chosen[:, None], fresh.owner, state.owner),
            active=np.where(chosen[:, None], fresh.active, state.active),
            steps=np.where(chosen, fresh.steps, state.steps),
        )
        self._last = self._reset_output(chosen, self._last)
        return self._last.clone()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._pending = None
        actions = tensordict.get((GROUP, "action")).numpy()
        acted = self._state.active
        self._state, out = rules.step(
            self.layout, self._state, actions, self.rewards, self.max_steps
        )
        obs = rules.observe(self.layout, self._state, self.config) * acted[..., None]
        left = ~acted
        terminated = out.terminated | left
        truncated = out.truncated | left
        done = terminated | truncated
        steps = np.repeat(self._state.steps[:, None], self.robots, axis=1)
        columns = [out.blocked, out.bumped, self._state.carrying(), steps]
        info = np.stack(columns, axis=-1).astype(np.float32) * acted[..., None]
        position = self._state.positions.astype(np.float32) * acted[..., None]
        self._last = self._output(obs, self._state.active, terminated, truncated, info, position)
        step = self._last.clone()
        reward = (out.reward * acted)[..., None].astype(np.float32)
        step.set((GROUP, "reward"), torch.from_numpy(reward))
        step.set("done", torch.from_numpy(done.all(-1, keepdims=True)))
        step.set("terminated", torch.from_numpy(terminated.all(-1, keepdims=True)))
        step.set("truncated", torch.from_numpy(truncated.all(-1, keepdims=True)))
        return step

    def _set_seed(self, seed: int | None) -> None:
        """The worlds are deterministic; nothing to seed."""

    # -- checkpoints -----------------------------------------------------------------------

    def snapshot(self) -> dict:
        """Every world's state and the last output, for a checkpoint."""
        state = self._state
        return {
            "positions": torch.from_numpy(state.positions.copy()),
            "owner": torch.from_numpy(state.owner.copy()),
            "active": torch.from_numpy(state.active.copy()),
            "steps": torch.from_numpy(state.steps.copy()),
            "last": self._last.clone(),
        }

    def restore_on_next_reset(self, snapshot: dict) -> None:
        """Make full resets continue ``snapshot`` until the next step."""
        self._pending = snapshot

    def _restore(self, snapshot: dict) -> None:
        self._state = State(
            positions=snapshot["positions"].numpy().copy(),
            owner=snapshot["owner"].numpy().copy(),
            active=snapshot["active"].numpy().copy(),
            steps=snapshot["steps"].numpy().copy(),
        )
        self._last = snapshot["last"].clone()

    # -- outputs ---------------------------------------------------------------------------

    def _reset_output(self, chosen: np.ndarray, last: TensorDict | None) -> TensorDict:
        """The reset output: fresh worlds where ``chosen``, the last output elsewhere."""
        state = self._state
        worlds = len(state.steps)
        obs = rules.observe(self.layout, state, self.config)
        info = np.zeros((worlds, self.robots, 4), dtype=np.float32)
        position = state.positions.astype(np.float32)
        no = np.zeros((worlds, self.robots), dtype=bool)
        fresh = self._output(obs, state.active, no, no, info, position)
        if last is None:
            return fresh
        where = torch.from_numpy(chosen)
        return fresh.apply(lambda new, old: _pick(where, new, old), last)

    def _output(self, obs, active, terminated, truncated, info, position) -> TensorDict:
        """Every entry but the reward (a reset has none)."""
        s, n = self.batch_size[0], self.robots
        columns = {key: torch.from_numpy(info[..., k].copy()) for k, key in enumerate(INFO_COLUMNS)}
        columns["position"] = torch.from_numpy(position)
        group = TensorDict(
            {
                "observation": torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32)),
                "mask": torch.from_numpy(active.copy()),
                "done": torch.from_numpy((terminated | truncated)[..., None]),
                "terminated": torch.from_numpy(terminated[..., None].copy()),
                "truncated": torch.from_numpy(truncated[..., None].copy()),
                "info": TensorDict(columns, batch_size=[s, n]),
            },
            batch_size=[s, n],
        )
        zeros = torch.zeros(s, 1, dtype=torch.bool)
        return TensorDict(
            {GROUP: group, "done": zeros, "terminated": zeros.clone(), "truncated": zeros.clone()},
            batch_size=[s],
        )


def _pick(where: torch.Tensor, new: torch.Tensor, old: torch.Tensor) -> torch.Tensor:
    mask = where.reshape(-1, *([1] * (new.dim() - 1)))
    return torch.where(mask, new, old)
