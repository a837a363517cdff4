"""Greedy episodes of a trained policy and their Table 3.1 result."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

import warehouse
from warehouse import TaskResult


@dataclass(frozen=True)
class GreedyEpisode:
    """One greedy episode: what it earned, and Table 3.1's verdict."""

    total_return: float
    steps: int
    pieces: int
    reached_goal: bool
    result: TaskResult
    frames: tuple[str, ...] = ()  # ansi frames when rendered

    def as_dict(self) -> dict:
        return {
            "return": self.total_return,
            "steps": self.steps,
            "pieces": self.pieces,
            "reached_goal": self.reached_goal,
            "result": self.result.value,
        }


def run_greedy_episode(
    world: warehouse.WarehouseEnv,
    act: Callable[[warehouse.WarehouseEnv, np.ndarray], np.ndarray],
    render: bool = False,
    rgb: list | None = None,
) -> GreedyEpisode:
    """Run one episode choosing ``act(world, observations [n, D]) -> actions [n]`` for the
    live robots (in ``world.agents`` order).

    ``world`` must have been built with ``render_mode="ansi"`` for ``render``; ``rgb``, when
    given, receives an RGB frame (``H x W x 3`` uint8) of every step.
    """
    from warehouse.render import to_rgb

    observations, infos = world.reset(seed=0)
    names = world.possible_agents
    frames = [world.render()] if render else []
    if rgb is not None:
        rgb.append(to_rgb(world.layout, world.state_arrays))
    pieces = {a: 0 for a in names}
    reached = {a: False for a in names}
    steps = 0
    while world.agents:
        live = list(world.agents)
        obs = np.stack([observations[a] for a in live])
        actions = act(world, obs)
        observations, _, terms, truncs, infos = world.step(
            {a: int(actions[i]) for i, a in enumerate(live)}
        )
        steps += 1
        for a in live:
            pieces[a] = infos[a]["carrying"]
            reached[a] = terms[a]
        if render:
            frames.append(world.render())
        if rgb is not None:
            rgb.append(to_rgb(world.layout, world.state_arrays))
    returns = world.episode_returns
    total = float(sum(returns.values()))
    n_pieces = sum(pieces.values())
    reached_goal = all(reached.values())
    solution = warehouse.solve(world.layout.with_robots(1))
    result = warehouse.classify(
        reached_goal, n_pieces, steps, world.layout.n_pieces, solution.min_steps
    )
    return GreedyEpisode(total, steps, n_pieces, reached_goal, result, tuple(frames))
