"""``BatchedWarehouseEnv``: S single-robot worlds as one TorchRL env, stepped by table lookups.

Each world can have its own map and observation settings. Their compiled tables
(:mod:`warehouse.tables`, built from the same rules as the PettingZoo env) are concatenated with
offsets, and observations are zero-padded to the widest world, so one gather steps all S.

Keys (batch_size ``[S]``): ``observation`` float32 ``[S, D]``, ``action`` int64 ``[S]``,
``steps`` int64 ``[S]`` (steps taken in the current episode, 0 after a reset), ``carrying``
int64 ``[S]``, ``reward`` float32 ``[S, 1]``, ``done`` / ``terminated`` / ``truncated`` bool
``[S, 1]``. Worlds reset individually (TorchRL's ``"_reset"`` mask).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from warehouse import ObservationConfig, Rewards, n_actions
from warehouse.tables import compile_observations, compile_transitions

from ..worlds import WorldSpec


class BatchedWarehouseEnv(EnvBase):
    """S single-robot warehouse worlds with a shared step limit (see the module doc)."""

    def __init__(
        self, worlds: list[WorldSpec], max_steps: int = 500, rewards: Rewards = Rewards()
    ) -> None:
        super().__init__(batch_size=torch.Size([len(worlds)]), device="cpu")
        self.worlds = list(worlds)
        self.max_steps = max_steps
        tables, cache = [], {}
        total = 0
        for spec in self.worlds:
            layout = spec.layout()
            if layout.n_robots != 1:
                raise ValueError(
                    f"the batched engine steps one robot per world; "
                    f"{spec.map} has {layout.n_robots}"
                )
            config = ObservationConfig(spec.vision, spec.pieces_array, spec.position)
            key = (layout, config, spec.collect)
            if key not in cache:
                table = compile_transitions(layout, rewards, collect=spec.collect)
                cache[key] = (table, compile_observations(layout, config), total)
                total += table.n_states
            tables.append(cache[key])
        unique = sorted({id(v): v for v in cache.values()}.values(), key=lambda v: v[2])
        self.obs_widths = [obs.shape[1] for _, obs, _ in tables]
        width = max(self.obs_widths)
        obs = torch.zeros(total, width)
        next_state, reward, terminated, carrying = [], [], [], []
        for table, observations, offset in unique:
            obs[offset : offset + table.n_states, : observations.shape[1]] = torch.from_numpy(
                observations.copy()
            )
            next_state.append(torch.from_numpy(table.next_state + offset))
            reward.append(torch.from_numpy(table.reward.copy()))
            terminated.append(torch.from_numpy(table.terminated.copy()))
            carrying.append(torch.from_numpy(table.carrying.copy()))
        self._obs = obs
        self._next = torch.cat(next_state)
        self._reward = torch.cat(reward)
        self._terminated = torch.cat(terminated)
        self._carrying = torch.cat(carrying)
        self._start = torch.tensor([t.start + off for t, _, off in tables])
        self._state = self._start.clone()
        self._steps = torch.zeros(len(worlds), dtype=torch.int64)
        self._pending: tuple[torch.Tensor, torch.Tensor] | None = None
        s = len(worlds)
        self.observation_spec = Composite(
            observation=Bounded(0.0, 1.0, (s, width), dtype=torch.float32),
            steps=Unbounded((s,), dtype=torch.int64),
            carrying=Unbounded((s,), dtype=torch.int64),
            shape=(s,),
        )
        modes = {spec.collect for spec in self.worlds}
        if len(modes) != 1:
            raise ValueError("a batch of simulations shares one collect mode")
        self.action_spec = Categorical(n_actions(modes.pop()), shape=(s,), dtype=torch.int64)
        self.reward_spec = Unbounded((s, 1), dtype=torch.float32)
        self.done_spec = Composite(
            done=Categorical(2, (s, 1), dtype=torch.bool),
            terminated=Categorical(2, (s, 1), dtype=torch.bool),
            truncated=Categorical(2, (s, 1), dtype=torch.bool),
            shape=(s,),
        )

    def _observe(self, done: torch.Tensor | None = None) -> TensorDict:
        s = len(self.worlds)
        zeros = torch.zeros(s, 1, dtype=torch.bool)
        return TensorDict(
            {
                "observation": self._obs[self._state],
                "steps": self._steps.clone(),
                "carrying": self._carrying[self._state],
                "done": zeros if done is None else done,
                "terminated": zeros.clone(),
                "truncated": zeros.clone(),
            },
            batch_size=self.batch_size,
        )

    def snapshot(self) -> dict[str, torch.Tensor]:
        """Every world's state index and step count, for a checkpoint."""
        return {"state": self._state.clone(), "steps": self._steps.clone()}

    def restore_on_next_reset(self, snapshot: dict[str, torch.Tensor]) -> None:
        """Make full resets continue ``snapshot`` until the next step (collectors reset
        without arguments, possibly more than once, before stepping)."""
        self._pending = (snapshot["state"].clone(), snapshot["steps"].clone())

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None and self._pending is not None:
            self._state, self._steps = self._pending[0].clone(), self._pending[1].clone()
        elif mask is None:
            self._state = self._start.clone()
            self._steps.zero_()
        else:
            mask = mask.reshape(-1)
            self._state = torch.where(mask, self._start, self._state)
            self._steps = torch.where(mask, 0, self._steps)
        return self._observe()

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._pending = None
        action = tensordict.get("action")
        state = self._state
        reward = self._reward[state, action]
        terminated = self._terminated[state, action]
        self._state = self._next[state, action]
        self._steps = self._steps + 1
        truncated = ~terminated & (self._steps >= self.max_steps)
        out = self._observe((terminated | truncated)[:, None])
        out.set("terminated", terminated[:, None])
        out.set("truncated", truncated[:, None])
        out.set("reward", reward[:, None])
        return out

    def _set_seed(self, seed: int | None) -> None:
        """The worlds are deterministic; nothing to seed."""
