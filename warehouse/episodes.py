"""One episode of a policy on a PettingZoo env, graded by Table 3.1: the one episode runner of
the package (``warehouse rollout``, the trainers' greedy episodes and ``warehouse evaluate``).

A policy is ``act(env, observations) -> actions``: the env's observation dict of the robots
on the grid in, a dict of their actions out, as a PettingZoo loop has them. ``on_step(env,
step)`` is called after the reset (step 0) and after every step, for renderings.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .solver import SolverError, TaskResult, classify_episode


@dataclass(frozen=True)
class Episode:
    """A finished episode: what the team earned and Table 3.1's verdict (``result`` None
    when it cannot be graded: a fleet's return between a plan and a bound, ``why`` says)."""

    total_return: float
    steps: int
    pieces: int
    """Pieces the robots carried at their last step, summed (what Table 3.1 counts)."""
    reached: tuple[bool, ...]
    """Per robot, in ``possible_agents`` order: it reached the goal."""
    robot_blocks: int
    """Moves refused because of another robot, over the robots."""
    result: TaskResult | None
    why: str = ""

    @property
    def reached_goal(self) -> bool:
        return all(self.reached)

    delivered: int = 0
    """Pieces brought to the goal: those of the robots that reached it."""

    @property
    def robots_at_goal(self) -> int:
        return sum(self.reached)


def run_episode(
    env,
    act: Callable[[Any, dict], dict],
    seed: int | None = 0,
    on_step: Callable[[Any, int], None] | None = None,
) -> Episode:
    """Reset ``env`` with ``seed``, play ``act`` until no robot is left on the grid and grade
    the episode with :func:`~warehouse.solver.classify_episode` (see the module doc)."""
    observations, _ = env.reset(seed=seed)
    names = env.possible_agents
    pieces = dict.fromkeys(names, 0)
    reached = dict.fromkeys(names, False)
    steps = blocks = 0
    if on_step is not None:
        on_step(env, 0)
    while env.agents:
        live = list(env.agents)
        actions = act(env, {a: observations[a] for a in live})
        observations, _, terms, _, infos = env.step(actions)
        steps += 1
        for a in live:
            if a in infos:
                pieces[a] = infos[a]["carrying"]
                reached[a] = bool(terms[a])
                blocks += bool(infos[a]["blocked"] and not infos[a]["bumped"])
        if on_step is not None:
            on_step(env, steps)
    total = float(sum(env.episode_returns.values()))
    delivered = sum(pieces.values())
    flags = [reached[a] for a in names]
    try:
        result, why = (
            classify_episode(
                env.layout, flags, delivered, steps, team_return=total, rewards=env.rewards,
                collect=env.collect,
            ),
            "",
        )  # fmt: skip
    except SolverError as error:
        result, why = None, str(error)
    at_goal = sum(pieces[a] for a in names if reached[a])
    return Episode(total, steps, delivered, tuple(flags), blocks, result, why, at_goal)


__all__ = ["Episode", "run_episode"]
