"""``warehouse evaluate``: reload a run's checkpoint and run greedy episodes."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

import warehouse

from .checkpoint import CheckpointError, load_checkpoint
from .config import ConfigError, TrainConfig
from .dqn import greedy_actor
from .evaluation import run_greedy_episode
from .factories import make_network
from .tabular import greedy_table_actor


def load_agent(path: str | Path):
    """``(config, act)`` from a checkpoint: the run's config and its greedy actor."""
    data = load_checkpoint(path)
    try:
        config = TrainConfig(**data["config"]).validate()
    except (KeyError, TypeError, ConfigError) as error:
        raise CheckpointError(f"{path}: checkpoint has no usable config ({error})") from None
    if data.get("agent") == "tabular":
        world = warehouse.parallel_env(map=config.map, max_steps=config.max_steps, n_robots=1)
        table = warehouse.compile_transitions(world.layout, world.rewards)
        q = data["q_table"].numpy()
        if q.shape != (table.n_states, 4):
            raise CheckpointError(f"{path}: Q-table shape {tuple(q.shape)} does not fit the map")
        return config, greedy_table_actor(q, table)
    net = make_network(config, int(data["n_inputs"]))
    try:
        net.load_state_dict(data["network"])
    except (RuntimeError, KeyError) as error:
        raise CheckpointError(f"{path}: network weights do not fit ({error})") from None
    return config, greedy_actor(net)


def evaluate_run(
    path: str | Path, episodes: int = 1, render: bool = False, gif: str | None = None
) -> Iterator[str]:
    config, act = load_agent(path)
    mode = "ansi" if render else None
    world = config.world(render_mode=mode)
    optimum = warehouse.solve(world.layout.with_robots(1))
    frames: list | None = [] if gif else None
    for i in range(episodes):
        episode = run_greedy_episode(world, act, render=render, rgb=frames if i == 0 else None)
        if render:
            yield from episode.frames
        gap = optimum.total_return - episode.total_return
        yield (
            f"episode {i + 1}: {episode.result}, return {episode.total_return:g} in "
            f"{episode.steps} steps, {episode.pieces} of {world.layout.n_pieces} pieces; "
            f"optimum {optimum.total_return:g} in {optimum.steps} steps (gap {gap:g})"
        )
    if gif:
        write_gif(frames, gif)
        yield f"animation written to {gif}"


def write_gif(frames: list[np.ndarray], path: str, duration_ms: int = 250) -> None:
    from PIL import Image

    images = [Image.fromarray(np.asarray(f)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=duration_ms, loop=0)


__all__ = ["evaluate_run", "load_agent", "write_gif"]
