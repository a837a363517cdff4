"""The PettingZoo env as a TorchRL env: ``PettingZooWrapper`` with a lean step.

Its grouped batches are the batched env's layout with S = 1 (:mod:`trainers.engines.rows`
turns both into stored rows and episode arrays).

Key layout (one robot or several; the group ``"robot"`` is the agent dimension n):
``("robot", "observation")`` float32 ``[n, D]``, ``("robot", "action")`` int64 ``[n]``,
``("robot", "reward" | "done" | "terminated" | "truncated")`` ``[n, 1]``,
``("robot", "info", "carrying" | "steps" | ...)``, ``("robot", "mask")`` bool ``[n]`` for
fleets (robots finish at different times), root ``done`` / ``terminated`` / ``truncated``
``[1]``; with ``return_state`` the world's state ``"state"`` float32 ``[D_state]``.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import warehouse

from ..keys import ACTION_KEY, GROUP, OBS_KEY, WORLD_STATE_KEY


class WarehouseWrapper(PettingZooWrapper):
    """``PettingZooWrapper`` specialised to one group and no action masks.

    The base class's ``_step`` loops over groups, deep-copies every observation and info to
    strip action masks and encodes each robot's entries one tensor at a time; this one stacks
    the robots' arrays once. Its output is the same tensordict (``check_env_specs`` passes),
    and ``agents`` is a plain property instead of a trip through ``EnvBase.__getattr__``.
    """

    @property
    def agents(self) -> list[str]:
        return self._env.agents

    def _init_env(self):
        super()._init_env()
        if list(self.group_map) != [GROUP] or any(self.has_action_mask.values()):
            raise ValueError("WarehouseWrapper expects the one group 'robot' and no masks")
        self._names = list(self.group_map[GROUP])
        self._index = {a: i for i, a in enumerate(self._names)}
        self._width = int(self.observation_spec[OBS_KEY].shape[-1])
        info = self.observation_spec[GROUP, "info"]
        #: (key, first column, per-robot shape) of each info entry in one float row
        self._info_layout, column = [], 0
        for key in list(info.keys()):
            shape = tuple(info[key].shape[1:])
            size = int(np.prod(shape)) if shape else 1
            self._info_layout.append((key, column, shape, size))
            column += size
        self._info_width = column
        self._info_dtype = next(iter(info.values())).dtype if column else torch.float32

    def _reset_parallel(self, **kwargs):
        """The env's reset; an episode it continues (a checkpoint's, in which robots have
        left) gives those robots what a step gives them: a zero observation and zero infos
        (their mask is False, from ``agents``)."""
        observations, infos = super()._reset_parallel(**kwargs)
        names = self._env.possible_agents
        if len(observations) < len(names):
            zero = np.zeros_like(next(iter(observations.values())))
            blank = {k: np.zeros_like(v) for k, v in next(iter(infos.values())).items()}
            observations = {a: observations.get(a, zero) for a in names}
            infos = {a: infos.get(a, blank) for a in names}
        return observations, infos

    def _update_action_mask(self, td, observation_dict, info_dict):
        return observation_dict, info_dict  # the warehouse has no action masks

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get(ACTION_KEY).tolist()
        names, n = self._names, len(self._names)
        live = self._env.agents
        if len(live) == n:
            step = dict(zip(names, actions))
        else:
            step = {a: actions[self._index[a]] for a in live}
        obs, rewards, terms, truncs, infos = self._env.step(step)
        if len(obs) == n:  # every robot acted: the common case
            observation = np.stack([obs[a] for a in names])
            reward = [rewards[a] for a in names]
            flags = [[terms[a] for a in names], [truncs[a] for a in names]]
            info = [infos[a] for a in names]
        else:  # robots that finished earlier: zeros, and done, as TorchRL's wrapper does
            zero = np.zeros(self._width, dtype=np.float32)
            observation = np.stack([obs.get(a, zero) for a in names])
            reward = [rewards.get(a, 0.0) for a in names]
            flags = [[terms.get(a, True) for a in names], [truncs.get(a, True) for a in names]]
            info = [infos.get(a) for a in names]
        flags = torch.tensor(flags, dtype=torch.bool).unsqueeze(-1)  # [2, n, 1]
        terminated, truncated = flags[0], flags[1]
        done = terminated | truncated
        group = {
            "observation": torch.from_numpy(observation),
            "reward": torch.tensor(reward, dtype=torch.float32).unsqueeze(-1),
            "done": done,
            "terminated": terminated,
            "truncated": truncated,
            "info": self._infos(info),
        }
        if self.use_mask:
            alive = self._env.agents
            group["mask"] = torch.tensor([a in alive for a in names])
        if self.done_on_any:
            ends = (done.any(), terminated.any(), truncated.any())
        else:
            ends = (done.all(), terminated.all(), truncated.all())
        size = torch.Size([n])
        source = {
            GROUP: TensorDict._new_unsafe(source=group, batch_size=size, nested=False),
            "done": ends[0].reshape(1),
            "terminated": ends[1].reshape(1),
            "truncated": ends[2].reshape(1),
        }
        if self.return_state:  # the world's state, as the base class's reset writes it
            source[WORLD_STATE_KEY] = torch.from_numpy(self._env.state())
        return TensorDict._new_unsafe(source=source, batch_size=torch.Size([]), nested=False)

    def _infos(self, info: list) -> TensorDict:
        """The robots' info dicts as one ``[n, columns]`` tensor, one view per key."""
        rows = np.zeros((len(info), self._info_width), dtype=np.float64)
        for r, entries in enumerate(info):
            if entries is None:
                continue  # a robot that finished earlier: zeros
            for key, column, _, size in self._info_layout:
                value = entries[key]
                if size == 1:
                    rows[r, column] = value
                else:
                    rows[r, column : column + size] = np.ravel(value)
        table = torch.from_numpy(rows).to(self._info_dtype)
        columns = {
            key: table[:, column : column + size].reshape(len(info), *shape)
            for key, column, shape, size in self._info_layout
        }
        return TensorDict._new_unsafe(
            source=columns, batch_size=torch.Size([len(info)]), nested=False
        )


def make_env(
    world: warehouse.WarehouseEnv, seed: int, return_state: bool = False
) -> WarehouseWrapper:
    """``world`` wrapped for TorchRL. Fleets use masks and end the episode when every robot is
    done (``use_mask=True, done_on_any=False``), so robots can finish at different times.
    ``return_state``: also write the world's state (``world.state()``, in ``"state"``)."""
    fleet = len(world.possible_agents) > 1
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        return WarehouseWrapper(
            world,
            categorical_actions=True,
            use_mask=fleet,
            done_on_any=False if fleet else None,
            return_state=return_state,
            seed=seed,
        )
