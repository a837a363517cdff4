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
    live robots (in ``world.agents`` order), through the world's one episode runner
    (:func:`warehouse.episodes.run_episode`).

    ``world`` must have been built with ``render_mode="ansi"`` for ``render``; ``rgb``, when
    given, receives ``(frame, caption)`` for the start and every step: an RGB frame
    (``H x W x 3`` uint8) and a line with the step, the return so far and the pieces.
    """
    from warehouse.episodes import run_episode
    from warehouse.render import to_rgb

    frames: list[str] = []
    n_pieces_map = world.layout.n_pieces

    def on_step(env, step: int) -> None:
        if render:
            frames.append(env.render())
        if rgb is not None:
            total = sum(env.episode_returns.values())
            carried = int((env.state_arrays.owner[0] != -1).sum())
            caption = f"step {step}  return {total:g}  pieces {carried}/{n_pieces_map}"
            rgb.append((to_rgb(env.layout, env.state_arrays), caption))

    def by_robot(env, observations: dict) -> dict:
        live = list(observations)
        actions = act(env, np.stack([observations[a] for a in live]))
        return {a: int(actions[i]) for i, a in enumerate(live)}

    episode = run_episode(world, by_robot, seed=0, on_step=on_step)
    if episode.result is None:
        raise warehouse.SolverError(episode.why)
    return GreedyEpisode(
        episode.total_return, episode.steps, episode.pieces, episode.reached_goal,
        episode.result, tuple(frames), episode.robot_blocks, episode.robots_at_goal,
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
    engine: str,
    config,
    layout: warehouse.Layout,
    env_steps: int,
    wall: float,
    updates: int,
    layers: list[int] | None,
    greedy: GreedyEpisode | dict,
    **extra,
) -> dict:
    """The content of ``summary.json`` (every agent kind writes the same fields); ``engine``:
    the kind of the engine that ran (its ``KIND``)."""
    greedy = greedy if isinstance(greedy, dict) else greedy.as_dict()
    return {
        "map": config.map,
        "agent": config.agent,
        "engine": engine,  # the engine that ran (a tabular run: tabular)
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
        "ceiling": _ceiling(layout, config.gamma, config.collect, config.capacity),
        "optimal": optimal_entry(layout, config.collect, config.capacity),
    }


def optimal_entry(
    layout: warehouse.Layout, collect: str = "step", capacity: int | None = None
) -> dict:
    """``summary.json``'s ``optimal``: the exact optimum, or ``{"unknown": why}`` on a map
    beyond the exact solver (docs/RULES.md section 5: its limit)."""
    try:
        optimum = warehouse.solve(layout, collect=collect, capacity=capacity)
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
            "bound": optimum.bound,
        }
    return {
        "return": optimum.total_return,
        "steps": optimum.steps,
        "min_steps_all_pieces": optimum.min_steps,
    }


def _ceiling(
    layout: warehouse.Layout, gamma: float, collect: str = "step", capacity: int | None = None
) -> dict | None:
    """What the gamma-discounted optimal policy earns (a fleet's: the joint plan best for the
    discounted team return); None for a map beyond the solvers."""
    try:
        return warehouse.gamma_ceiling(layout, gamma, collect=collect, capacity=capacity).as_dict()
    except warehouse.SolverError:
        return None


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
