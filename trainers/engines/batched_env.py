"""``BatchedWarehouseEnv``: S single-robot worlds as one TorchRL env, stepped by table lookups.

A thin TorchRL adapter over :class:`warehouse.stepper.TableStepper` (the stepper the PettingZoo
env uses for one robot, here with B = S): each world can have its own map and observation
settings; their compiled tables are concatenated with offsets, and observations are
zero-padded to the widest world, so one gather steps all S.

Keys (batch_size ``[S]``): ``observation`` float32 ``[S, D]``, ``action`` int64 ``[S]``,
``steps`` int64 ``[S]`` (steps taken in the current episode, 0 after a reset), ``carrying``
int64 ``[S]``, ``reward`` float32 ``[S, 1]``, ``done`` / ``terminated`` / ``truncated`` bool
``[S, 1]``. Worlds reset individually (TorchRL's ``"_reset"`` mask).
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from warehouse import ObservationConfig, Rewards, n_actions
from warehouse.stepper import TableStepper

from ..worlds import WorldSpec


class BatchedWarehouseEnv(EnvBase):
    """S single-robot warehouse worlds with a shared step limit (see the module doc): a thin
    TorchRL adapter over :class:`warehouse.stepper.TableStepper`."""

    def __init__(
        self, worlds: list[WorldSpec], max_steps: int = 500, rewards: Rewards = Rewards()
    ) -> None:
        super().__init__(batch_size=torch.Size([len(worlds)]), device="cpu")
        self.worlds = list(worlds)
        self.max_steps = max_steps
        layouts = []
        for spec in self.worlds:
            layout = spec.layout()
            if layout.n_robots != 1:
                raise ValueError(
                    f"the batched engine steps one robot per world; "
                    f"{spec.map} has {layout.n_robots}"
                )
            layouts.append(
                (layout, ObservationConfig(spec.vision, spec.pieces_array, spec.position))
            )
        modes = {spec.collect for spec in self.worlds}
        if len(modes) != 1:
            raise ValueError("a batch of simulations shares one collect mode")
        collect = modes.pop()
        self._world = TableStepper(layouts, rewards, max_steps, collect)
        self.obs_widths = self._world.obs_widths
        width = max(self.obs_widths)
        self._pending: tuple[np.ndarray, np.ndarray] | None = None
        s = len(worlds)
        self.observation_spec = Composite(
            observation=Bounded(0.0, 1.0, (s, width), dtype=torch.float32),
            steps=Unbounded((s,), dtype=torch.int64),
            carrying=Unbounded((s,), dtype=torch.int64),
            shape=(s,),
        )
        self.action_spec = Categorical(n_actions(collect), shape=(s,), dtype=torch.int64)
        self.reward_spec = Unbounded((s, 1), dtype=torch.float32)
        self.done_spec = Composite(
            done=Categorical(2, (s, 1), dtype=torch.bool),
            terminated=Categorical(2, (s, 1), dtype=torch.bool),
            truncated=Categorical(2, (s, 1), dtype=torch.bool),
            shape=(s,),
        )

    def _observe(self, done: torch.Tensor | None = None) -> TensorDict:
        world = self._world
        zeros = torch.zeros(world.batch, 1, dtype=torch.bool)
        return TensorDict(
            {
                "observation": torch.from_numpy(world.observe()[:, 0]),
                "steps": torch.from_numpy(world.steps.copy()),
                "carrying": torch.from_numpy(world.carrying()),
                "done": zeros if done is None else done,
                "terminated": zeros.clone(),
                "truncated": zeros.clone(),
            },
            batch_size=self.batch_size,
        )

    def snapshot(self) -> dict[str, torch.Tensor]:
        """Every world's state index and step count, for a checkpoint."""
        return {
            "state": torch.from_numpy(self._world.index.copy()),
            "steps": torch.from_numpy(self._world.steps.copy()),
        }

    def restore_on_next_reset(self, snapshot: dict[str, torch.Tensor]) -> None:
        """Make full resets continue ``snapshot`` until the next step (collectors reset
        without arguments, possibly more than once, before stepping)."""
        self._pending = (snapshot["state"].numpy().copy(), snapshot["steps"].numpy().copy())

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None and self._pending is not None:
            self._world.restore_indices(*self._pending)
        elif mask is None:
            self._world.reset()
        else:
            self._world.reset(mask.reshape(-1).numpy())
        return self._observe()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._pending = None
        action = tensordict.get("action").numpy()
        out = self._world.step(action[:, None])
        terminated = torch.from_numpy(out.terminated)
        truncated = torch.from_numpy(out.truncated)
        result = self._observe(terminated | truncated)
        result.set("terminated", terminated)
        result.set("truncated", truncated)
        result.set("reward", torch.from_numpy(out.reward))
        return result

    def _set_seed(self, seed: int | None) -> None:
        """The worlds are deterministic; nothing to seed."""
