"""The PettingZoo env as a TorchRL env: ``PettingZooWrapper`` with a lean step, and the
conversions of its grouped batches into stored transitions and episode arrays.

Key layout (one robot or several; the group ``"robot"`` is the agent dimension n):
``("robot", "observation")`` float32 ``[n, D]``, ``("robot", "action")`` int64 ``[n]``,
``("robot", "reward" | "done" | "terminated" | "truncated")`` ``[n, 1]``,
``("robot", "info", "carrying" | "steps" | ...)``, ``("robot", "mask")`` bool ``[n]`` for
fleets (robots finish at different times), root ``done`` / ``terminated`` / ``truncated``
``[1]``.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import warehouse

from ..keys import CARRYING_KEY, EPSILON_KEY, GROUP, MASK_KEY, OBS_KEY
from .episodes import StepArrays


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
        names = self.group_map[GROUP]
        if list(self.group_map) != [GROUP] or any(self.has_action_mask.values()):
            raise ValueError("WarehouseWrapper expects the one group 'robot' and no masks")
        self._names = list(names)
        self._info_keys = list(self.observation_spec[GROUP, "info"].keys())

    def _update_action_mask(self, td, observation_dict, info_dict):
        return observation_dict, info_dict  # the warehouse has no action masks

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get((GROUP, "action")).tolist()
        live = self._env.agents
        step = dict(zip(live, (actions[i] for i in self._live_index(live))))
        obs, rewards, terms, truncs, infos = self._env.step(step)
        names, n = self._names, len(self._names)
        if len(obs) == n:  # every robot acted: the common case
            observation = np.stack([obs[a] for a in names])
            reward = [rewards[a] for a in names]
            term = [terms[a] for a in names]
            trunc = [truncs[a] for a in names]
            info = [infos[a] for a in names]
        else:
            zero = np.zeros(self.observation_spec[OBS_KEY].shape[-1], dtype=np.float32)
            observation = np.stack([obs.get(a, zero) for a in names])
            reward = [rewards.get(a, 0.0) for a in names]
            # robots that finished earlier: done, as TorchRL's wrapper reports them
            term = [terms.get(a, True) for a in names]
            trunc = [truncs.get(a, True) for a in names]
            info = [infos.get(a) for a in names]
        term_t = torch.tensor(term, dtype=torch.bool).unsqueeze(-1)
        trunc_t = torch.tensor(trunc, dtype=torch.bool).unsqueeze(-1)
        done_t = term_t | trunc_t
        group = {
            "observation": torch.from_numpy(observation),
            "reward": torch.tensor(reward, dtype=torch.float32).unsqueeze(-1),
            "done": done_t,
            "terminated": term_t,
            "truncated": trunc_t,
            "info": self._infos(info),
        }
        if self.use_mask:
            group["mask"] = torch.tensor([a in self._env.agents for a in names])
        if self.done_on_any:
            ends = (done_t.any(), term_t.any(), trunc_t.any())
        else:
            ends = (done_t.all(), term_t.all(), trunc_t.all())
        out = TensorDict(
            {
                GROUP: TensorDict(group, batch_size=[n]),
                "done": ends[0].reshape(1),
                "terminated": ends[1].reshape(1),
                "truncated": ends[2].reshape(1),
            },
            batch_size=[],
        )
        return out

    def _live_index(self, live: list[str]) -> list[int]:
        if len(live) == len(self._names):
            return range(len(live))
        index = {a: i for i, a in enumerate(self._names)}
        return [index[a] for a in live]

    def _infos(self, info: list) -> TensorDict:
        spec = self.observation_spec[GROUP, "info"]
        columns = {}
        for key in self._info_keys:
            values = [row[key] if row is not None else None for row in info]
            if any(v is None for v in values):
                zero = spec[key].zero()[0]
                columns[key] = torch.stack(
                    [zero if v is None else torch.as_tensor(v, dtype=zero.dtype) for v in values]
                )
            else:
                columns[key] = torch.as_tensor(np.array(values), dtype=spec[key].dtype)
        return TensorDict(columns, batch_size=[len(info)])


def make_env(world: warehouse.WarehouseEnv, seed: int) -> WarehouseWrapper:
    """``world`` wrapped for TorchRL. Fleets use masks and end the episode when every robot is
    done (``use_mask=True, done_on_any=False``), so robots can finish at different times."""
    fleet = len(world.possible_agents) > 1
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="PettingZoo in TorchRL is tested")
        return WarehouseWrapper(
            world,
            categorical_actions=True,
            use_mask=fleet,
            done_on_any=False if fleet else None,
            seed=seed,
        )


def flatten_transitions(batch: TensorDictBase, truncation_as_terminal: bool) -> TensorDict:
    """Per-robot transitions ``[k, 1]`` (one simulation) from a collected batch ``[T]``.

    Robots that had finished before a step (``("robot", "mask")`` False) are dropped. With
    ``truncation_as_terminal`` the step limit stops bootstrapping, as in the thesis.
    """
    n_obs = batch.get(OBS_KEY).shape[-1]
    group, nxt = batch.get(GROUP), batch.get(("next", GROUP))
    terminated = nxt.get("done") if truncation_as_terminal else nxt.get("terminated")
    flat = TensorDict(
        {
            "observation": group.get("observation").reshape(-1, n_obs),
            "action": group.get("action").reshape(-1),
            "next": {
                "observation": nxt.get("observation").reshape(-1, n_obs),
                "reward": nxt.get("reward").reshape(-1, 1),
                "done": nxt.get("done").reshape(-1, 1),
                "terminated": terminated.reshape(-1, 1),
            },
        },
        batch_size=[group.get("action").numel()],
    )
    if "mask" in group:
        flat = flat[group.get("mask").reshape(-1)]
    return flat.unsqueeze(-1)


def live_robots(batch: TensorDictBase) -> torch.Tensor:
    """``[T]`` int64: robots that acted at each step of a batch ``[T]``."""
    if MASK_KEY in batch.keys(include_nested=True):
        return batch.get(MASK_KEY).reshape(len(batch), -1).sum(-1)
    return torch.full((len(batch),), batch.get((GROUP, "action")).shape[-1])


def step_arrays(batch: TensorDictBase) -> StepArrays:
    """A batch ``[T]`` of one simulation as ``StepArrays`` (S = 1)."""
    t = len(batch)
    nxt = batch.get("next")
    robot_done = nxt.get((GROUP, "done")).reshape(t, -1)
    if MASK_KEY in batch.keys(include_nested=True):
        alive = batch.get(MASK_KEY).reshape(t, -1)
    else:
        alive = torch.ones_like(robot_done)
    return StepArrays(
        reward=nxt.get((GROUP, "reward")).reshape(t, -1).sum(-1, keepdim=True).numpy(),
        done=nxt.get("done").reshape(t, 1).numpy(),
        finishing=(robot_done & alive).reshape(t, 1, -1).numpy(),
        terminated=nxt.get((GROUP, "terminated")).reshape(t, 1, -1).numpy(),
        carrying=nxt.get(CARRYING_KEY).reshape(t, 1, -1).numpy(),
        epsilon=batch.get(EPSILON_KEY).reshape(t, 1).numpy(),
    )
