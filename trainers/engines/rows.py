"""Collected steps as team rows for the memory, and as episode arrays: one conversion for every
engine and robot count.

Both engines (one simulation through the PettingZoo wrapper, S simulations through
:class:`~trainers.engines.batched_env.BatchedEnv`) collect the same grouped layout, for one
robot (n = 1) as for a fleet: robot entries under ``"robot"`` with the agent dimension n last,
``("robot", "mask")`` the robots on the grid (before the step at the root, after it under
``"next"``; the PettingZoo wrapper of one robot has none: its robot acts at every step),
observations zero for a robot that left at an earlier step, episode flags at the root. Here
they become, per env step and simulation, one **team row** of n robot transitions (so a memory
of ``buffer_size`` transitions is ``ceil(buffer_size / n)`` rows, that many env steps of every
simulation, and "memory full" comes at the same step for all of them):

===============================  ===========  ==============================================
key                              shape        meaning
===============================  ===========  ==============================================
``observation``                  [n, D]       every robot's observation before the step
``action``                       [n]          every robot's action (ignored where not acting)
``mask``                         [n] bool     the robots that acted
``("next", "observation")``      [n, D]       after the step
``("next", "mask")``             [n] bool     robots that can still act (acted, not at goal)
``("next", "reward")``           [1]          the team reward: the sum of the robots'
``("next", "done")``             [1]          the episode ended
``("next", "terminated")``       [1]          ...and no robot is left to bootstrap from
``("next", "robot_reward")``     [n, 1]       each robot's reward (0 where it did not act)
``("next", "robot_done")``       [n, 1]       it finished at this step
``("next", "robot_terminated")`` [n, 1]       it reached the goal at this step
``state``, ``("next", "state")`` [D_state]    the world's state before / after the step
                                              (only when the env writes ``"state"``)
===============================  ===========  ==============================================

With ``truncation_as_terminal`` the step limit ends bootstrapping for robots and team alike.
The memory keeps the entries its learner reads (:attr:`trainers.q_learner.Learner.row_keys`).
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase

from ..keys import EPSILON_KEY, GROUP, WORLD_STATE_KEY
from .episode_log import StepArrays


def acting(group: TensorDictBase) -> torch.Tensor:
    """``[..., n]`` bool: the robots that act at each step (all of them without a mask)."""
    mask = group.get("mask", None)
    return torch.ones(group.get("action").shape, dtype=torch.bool) if mask is None else mask


def team_rows(
    steps: TensorDictBase, truncation_as_terminal: bool, keys: tuple | None = None
) -> TensorDict:
    """Team rows ``[T, S]`` (table above, only ``keys`` when given) from time-major grouped
    steps ``[T, S]``."""
    group, nxt = steps.get(GROUP), steps.get(("next", GROUP))
    acted = acting(group)  # [T, S, n]
    robot_done = nxt.get("done") & acted.unsqueeze(-1)
    robot_terminated = robot_done if truncation_as_terminal else nxt.get("terminated")
    robot_terminated = robot_terminated & acted.unsqueeze(-1)
    robot_reward = nxt.get("reward") * acted.unsqueeze(-1)
    alive = acted & ~robot_terminated.squeeze(-1)
    done = steps.get(("next", "done"))
    terminated = done if truncation_as_terminal else done & ~alive.any(-1, keepdim=True)
    rows = TensorDict(
        {
            "observation": group.get("observation"),
            "action": group.get("action"),
            "mask": acted,
            "next": {
                "observation": nxt.get("observation"),
                "mask": alive,
                "reward": robot_reward.sum(dim=-2),
                "done": done,
                "terminated": terminated,
                "robot_reward": robot_reward,
                "robot_done": robot_done,
                "robot_terminated": robot_terminated,
            },
        },
        batch_size=steps.shape,
    )
    state = steps.get(WORLD_STATE_KEY, None)
    if state is not None:  # the world's state, for QMIX's "world" mixer
        rows.set(WORLD_STATE_KEY, state)
        rows.set(("next", WORLD_STATE_KEY), steps.get(("next", WORLD_STATE_KEY)))
    return rows if keys is None else rows.select(*keys)


def _held_or_delivered(info: TensorDictBase) -> torch.Tensor:
    """``[..., n]`` int64: the pieces each robot holds and, in a world with a capacity
    (its info ``delivered``), has handed over at the goal already."""
    pieces = info.get("carrying").to(torch.int64)
    delivered = info.get("delivered", None)
    return pieces if delivered is None else pieces + delivered.to(torch.int64)


def step_arrays(steps: TensorDictBase) -> StepArrays:
    """Time-major grouped steps ``[T, S]`` as ``StepArrays`` (n robots)."""
    group, nxt = steps.get(GROUP), steps.get(("next", GROUP))
    acted = acting(group)
    info = nxt.get("info")
    robot_blocked = (info.get("blocked") > 0) & (info.get("bumped") == 0) & acted
    return StepArrays(
        reward=(nxt.get("reward").squeeze(-1) * acted).sum(-1).numpy(),
        done=steps.get(("next", "done"))[..., 0].numpy(),
        finishing=(nxt.get("done").squeeze(-1) & acted).numpy(),
        terminated=nxt.get("terminated").squeeze(-1).numpy(),
        carrying=_held_or_delivered(info).numpy(),
        epsilon=steps.get(EPSILON_KEY)[..., 0].numpy(),
        robot_blocks=robot_blocked.sum(-1).numpy(),
    )
