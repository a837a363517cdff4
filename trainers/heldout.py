"""Greedy episodes on many layouts, each graded against its own exact optimum.

The held-out evaluation of a many-maps run (``warehouse evaluate RUN --layouts SOURCE --split
test``, and the summary of every such run): the greedy policy plays each layout once (policy
and world are deterministic; with moving pieces, the episode is seeded 0) through the one
episode runner, every layout in lockstep with one network call per step for all of them
(:func:`warehouse.episodes.run_episodes`), and each episode gets Table 3.1's
class against that layout's exact optimum, whether it delivered every piece, and its return as
a fraction of the optimum's. With moving pieces the optimum is the static layout's (the pieces
may move closer or away), so such episodes are best read by pieces delivered and return.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

import warehouse
from warehouse import TaskResult
from warehouse.episodes import run_episodes
from warehouse.layouts import GeneratorSource, LayoutSource

from .config import ConfigError, TrainConfig
from .network import robot_ids, with_robot_ids


def heldout_layouts(source: LayoutSource, split: str, count: int) -> list[warehouse.Layout]:
    """The first ``count`` distinct levels of ``split`` of a generator spec (the test split's
    seeds are never drawn in training), or every map of a list (its own split)."""
    if isinstance(source, GeneratorSource):
        return source.first(count, split)
    return list(source.maps)


def misfits(config: TrainConfig, layouts: Sequence[warehouse.Layout]) -> dict[str, str]:
    """Why the run's observation cannot be fed each layout that it cannot (by name): a
    thesis observation (tied to its map's pieces and size) on any other map, another robot
    count beyond the run's, an agnostic one smaller than the map."""
    limits = warehouse.types.observation_max_of(config.observation_max)
    own = set()
    if config.observation == "thesis":  # the maps it trained on, and only those
        trained = [config.map] if config.layouts is None else config.layouts
        own = {layout.rows for layout in warehouse.layout_source(trained).first(10**6)}
    robots = trained_robots(config)
    found = {}
    for layout in layouts:
        if config.observation == "thesis" and layout.rows not in own:
            found[layout.name] = (
                f"{layout.name} is not the map this run trained on; the thesis observation "
                "(its pieces array and position) is tied to that map, other layouts need a "
                "run with observation = agnostic"
            )
        elif layout.n_robots > robots:
            found[layout.name] = (
                f"{layout.name} has {layout.n_robots} robot(s); the run trained {robots} "
                f"(it grades layouts of at most {robots})"
            )
        elif config.observation == "agnostic" and (
            layout.height > limits[0] or layout.width > limits[1] or (layout.n_pieces > limits[2])
        ):
            found[layout.name] = (
                f"{layout.name} is {layout.height}x{layout.width} with {layout.n_pieces} "
                f"pieces, beyond the run's agnostic observation (observation_max "
                f"{config.observation_max})"
            )
    return found


def trained_robots(config: TrainConfig) -> int:
    """The robots of the worlds the run trained on: its layout source's, or its map's (or
    ``n_robots``)."""
    if config.n_robots is not None:
        return int(config.n_robots)
    if config.layouts is not None:
        return warehouse.layout_source(config.layouts).n_robots
    return warehouse.load_map(config.map).n_robots


def check_fits(config: TrainConfig, layouts: Sequence[warehouse.Layout]) -> None:
    """Refuse, in one line, the first layout the run's observation cannot be fed
    (:func:`misfits`)."""
    for reason in misfits(config, layouts).values():
        raise ConfigError(f"layouts: {reason}")


def grading_env(
    config: TrainConfig, layout: warehouse.Layout, render_mode: str | None = None
) -> warehouse.WarehouseEnv:
    """The PettingZoo env a run's greedy policy is graded in on ``layout`` (and watched in,
    with ``render_mode``): the run's observation, step limit, collect rule, piece motion and
    trail; a layout of fewer robots than the run's plays in a world of the run's robots, the
    others absent (docs/RULES.md section 10.7), which is what its network was fed."""
    robots = trained_robots(config)
    own = layout.n_robots == robots
    return warehouse.parallel_env(
        **({"map": layout} if own else {"layouts": [layout], "n_robots": robots}),
        vision=config.vision,
        max_steps=config.max_steps,
        pieces_array=config.pieces_array,
        position=config.position,
        observation=config.observation,
        observation_max=config.observation_max,
        piece_motion=config.piece_motion,
        collect=config.collect,
        trail=config.trail,
        render_mode=render_mode,
    )


def evaluate_layouts(
    net: torch.nn.Module, config: TrainConfig, layouts: Sequence[warehouse.Layout]
) -> dict:
    """Grade the greedy ``net`` (observations ``[k, D]`` -> values ``[k, A]``) on each of
    ``layouts`` with ``config``'s observation, step limit, collect rule and piece motion.

    Returns ``{"episodes", "optimal_fraction", "delivered_fraction", "return_ratio",
    "results": {class: count}, "layouts": [per layout: name, size, pieces, (a fleet run)
    robots, result, return, optimum, steps, delivered, return_ratio]}``; ``return_ratio`` is
    the mean of each episode's return over its layout's optimum. Layouts of several robot
    counts add ``"by_robots": {count: the same grades of its layouts}``."""
    check_fits(config, layouts)
    robots = trained_robots(config)
    worlds = [grading_env(config, layout) for layout in layouts]
    ids = robot_ids(config.agent_id, robots)
    episodes = run_episodes(worlds, _greedy(net, ids), [0] * len(worlds))
    rows = []
    for layout, world, episode in zip(layouts, worlds, episodes):
        optimum = warehouse.solve(layout, world.rewards, collect=config.collect)
        rows.append(
            {
                "layout": layout.name,
                "size": f"{layout.height}x{layout.width}",
                "pieces": layout.n_pieces,
                **({"robots": layout.n_robots} if robots > 1 else {}),
                "result": episode.result.value if episode.result else episode.why,
                "return": episode.total_return,
                "optimum": optimum.total_return,
                "steps": episode.steps,
                "optimal_steps": optimum.steps,
                "delivered": episode.delivered,
                "return_ratio": episode.total_return / optimum.total_return,
            }
        )
    report = {**_grades(rows), "layouts": rows}
    counts = sorted({row.get("robots", 1) for row in rows})
    if len(counts) > 1:  # layouts of several robot counts: the grades of each
        report["by_robots"] = {
            str(k): _grades([row for row in rows if row["robots"] == k]) for k in counts
        }
    return report


def _grades(rows: list[dict]) -> dict:
    """The episodes, the fractions optimally performed and all delivered, the mean return
    ratio and the count of each result of graded ``rows``."""
    n = len(rows)
    results = {r.value: sum(row["result"] == r.value for row in rows) for r in TaskResult}
    return {
        "episodes": n,
        "optimal_fraction": results[TaskResult.OPTIMALLY.value] / n,
        "delivered_fraction": sum(r["delivered"] == r["pieces"] for r in rows) / n,
        "return_ratio": float(np.mean([r["return_ratio"] for r in rows])),
        "results": {k: v for k, v in results.items() if v},
    }


def _greedy(net: torch.nn.Module, ids: int = 0):
    """Every env's robots in one network call: ``[k, D]`` stacked observations (k robots over
    the envs, in order) to ``[k, A]`` values, each robot's argmax back to its env's dict.
    ``ids``: the robot count of a network trained with ``agent_id`` (each observation gets
    its robot's one-hot index appended), else 0."""

    def act(envs: list, observations: list[dict]) -> list[dict]:
        robots = [(i, a) for i, obs in enumerate(observations) for a in obs]
        x = torch.as_tensor(np.stack([observations[i][a] for i, a in robots]))
        if ids:
            index = torch.tensor([envs[i].possible_agents.index(a) for i, a in robots])
            x = with_robot_ids(x, ids, index)
        with torch.no_grad():
            chosen = net(x).argmax(dim=-1).tolist()
        actions: list[dict] = [{} for _ in observations]
        for (i, a), action in zip(robots, chosen):
            actions[i][a] = action
        return actions

    return act


__all__ = [
    "check_fits",
    "evaluate_layouts",
    "grading_env",
    "heldout_layouts",
    "trained_robots",
]
