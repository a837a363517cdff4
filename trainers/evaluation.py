"""Greedy episodes of a trained policy, their Table 3.1 result, and a run's summary."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

import warehouse
from warehouse import TaskResult

from .network import with_robot_ids
from .settings import changed_settings, preset_entries


@dataclass(frozen=True)
class GreedyEpisode:
    """One greedy episode: what it earned, and Table 3.1's verdict."""

    total_return: float
    steps: int
    pieces: int
    reached_goal: bool
    result: TaskResult
    frames: tuple[str, ...] = ()  # ansi frames when rendered
    robot_blocks: int = 0  # moves refused because of another robot, over all robots
    robots_at_goal: int | None = None  # robots that reached the goal (None: not recorded)

    def as_dict(self) -> dict:
        data = {
            "return": self.total_return,
            "steps": self.steps,
            "pieces": self.pieces,
            "reached_goal": self.reached_goal,
            "result": self.result.value,
            "robot_blocks": self.robot_blocks,
        }
        if self.robots_at_goal is not None:
            data["robots_at_goal"] = self.robots_at_goal
        return data


def run_greedy_episode(
    world: warehouse.WarehouseEnv,
    act: Callable[[warehouse.WarehouseEnv, np.ndarray], np.ndarray],
    render: bool = False,
    rgb: list | None = None,
) -> GreedyEpisode:
    """Run one episode choosing ``act(world, observations [n, D]) -> actions [n]`` for the
    live robots (in ``world.agents`` order).

    ``world`` must have been built with ``render_mode="ansi"`` for ``render``; ``rgb``, when
    given, receives ``(frame, caption)`` for the start and every step: an RGB frame
    (``H x W x 3`` uint8) and a line with the step, the return so far and the pieces.
    """
    from warehouse.render import to_rgb

    observations, infos = world.reset(seed=0)
    names = world.possible_agents
    frames = [world.render()] if render else []
    n_pieces_map = world.layout.n_pieces

    def caption(step: int) -> str:
        total = sum(world.episode_returns.values())
        carried = int((world.state_arrays.owner[0] != -1).sum())
        return f"step {step}  return {total:g}  pieces {carried}/{n_pieces_map}"

    if rgb is not None:
        rgb.append((to_rgb(world.layout, world.state_arrays), caption(0)))
    pieces = {a: 0 for a in names}
    reached = {a: False for a in names}
    steps = blocks = 0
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
            blocks += bool(infos[a]["blocked"] and not infos[a]["bumped"])
        if render:
            frames.append(world.render())
        if rgb is not None:
            rgb.append((to_rgb(world.layout, world.state_arrays), caption(steps)))
    returns = world.episode_returns
    total = float(sum(returns.values()))
    n_pieces = sum(pieces.values())
    reached_goal = all(reached.values())
    result = grade(world, [reached[a] for a in names], n_pieces, steps, total)
    return GreedyEpisode(
        total, steps, n_pieces, reached_goal, result, tuple(frames), blocks,
        sum(reached.values()),
    )  # fmt: skip


def greedy_actor(net: torch.nn.Module, robot_ids: int = 0):
    """``act(world, observations [n, D] float32) -> actions [n]``: argmax of the Q-values.
    With ``robot_ids`` = N, each live robot's observation gets its one-hot index among the N
    robots appended first (networks trained with ``agent_id``)."""

    def act(world, obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(obs)
        if robot_ids:
            names = world.possible_agents
            index = torch.tensor([names.index(a) for a in world.agents])
            x = with_robot_ids(x, robot_ids, index)
        with torch.no_grad():
            return net(x).argmax(dim=-1).numpy()

    return act


def make_summary(
    config,
    layout: warehouse.Layout,
    env_steps: int,
    wall: float,
    updates: int,
    layers: list[int] | None,
    greedy: GreedyEpisode | dict,
    **extra,
) -> dict:
    """The content of ``summary.json`` (every agent kind writes the same fields)."""
    greedy = greedy if isinstance(greedy, dict) else greedy.as_dict()
    return {
        "map": config.map,
        "agent": config.agent,
        "engine": config.engine,
        "vision": config.vision,
        "episodes": config.episodes,
        "seed": config.seed,
        "env_steps": env_steps,
        "updates": updates,
        "wall_time_s": round(wall, 3),
        "env_steps_per_s": round(env_steps / wall, 1) if wall > 0 else None,
        "network_layers": layers,
        "changed_settings": changed_settings(config),
        **preset_entries(config),
        **extra,
        "greedy": greedy,
        "ceiling": _ceiling(layout, config.gamma, config.collect),
        "optimal": optimal_entry(layout, config.collect),
    }


def optimal_entry(layout: warehouse.Layout, collect: str = "step") -> dict:
    """``summary.json``'s ``optimal``: the exact optimum, or ``{"unknown": why}`` on a map
    beyond the exact solver (docs/RULES.md section 5: its limit)."""
    try:
        optimum = warehouse.solve(layout, collect=collect)
    except warehouse.SolverError as error:
        return {"unknown": str(error)}
    if layout.n_robots > 1:
        return {
            "return": optimum.total_return,
            "steps": optimum.makespan,
            "makespan": optimum.makespan,
            "sum_of_steps": optimum.sum_of_steps,
            "robots": layout.n_robots,
            "exact": optimum.exact,
        }
    return {
        "return": optimum.total_return,
        "steps": optimum.steps,
        "min_steps_all_pieces": optimum.min_steps,
    }


def _ceiling(layout: warehouse.Layout, gamma: float, collect: str = "step") -> dict | None:
    """What the gamma-discounted optimal policy earns (one robot); None for a fleet or a map
    beyond the solver."""
    if layout.n_robots > 1:
        return None
    try:
        return warehouse.gamma_ceiling(layout, gamma, collect=collect).as_dict()
    except warehouse.SolverError:
        return None


def grade(world, reached: list[bool], pieces: int, steps: int, team_return: float):
    """Table 3.1 for an episode of ``world``: against the single-robot minimum, or for a
    fleet against the team optimum (docs/RULES.md sections 5 and 6.4)."""
    return warehouse.classify_episode(
        world.layout, reached, pieces, steps, team_return=team_return,
        rewards=world.rewards, collect=world.collect,
    )  # fmt: skip


def epsilon_actor(act, epsilon: float, seed: int = 0):
    """``act`` with a random action instead, with probability ``epsilon`` per robot and step
    (stochastic evaluation; seeded, so the same seed gives the same episodes)."""
    if epsilon <= 0:
        return act
    rng = np.random.default_rng(seed)

    def noisy(world, obs: np.ndarray) -> np.ndarray:
        chosen = np.asarray(act(world, obs))
        explore = rng.random(chosen.shape) < epsilon
        random = rng.integers(0, warehouse.n_actions(world.collect), chosen.shape)
        return np.where(explore, random, chosen)

    return noisy
