"""One episode of a policy on a PettingZoo env, graded by Table 3.1: the one episode runner of
the package (``warehouse rollout``, the trainers' greedy episodes and ``warehouse evaluate``).

A policy is ``act(env, observations) -> actions``: the env's observation dict of the robots
on the grid in, a dict of their actions out, as a PettingZoo loop has them. ``on_step(env,
step)`` is called after the reset (step 0) and after every step, for renderings.
:func:`run_episodes` is the same runner over several envs in lockstep (one policy call per
step for all of them: the held-out evaluation of many layouts); :func:`run_episode` is its
case of one env.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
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
    """Per robot of the episode's layout (``agents`` at reset: ``possible_agents`` but for
    absent robots, docs/RULES.md section 10.7), in that order: it reached the goal."""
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
    (episode,) = run_episodes(
        [env], lambda envs, observations: [act(envs[0], observations[0])], [seed], on_step
    )
    return episode


def run_episodes(
    envs: Sequence[Any],
    act: Callable[[list, list[dict]], list[dict]],
    seeds: Sequence[int | None],
    on_step: Callable[[Any, int], None] | None = None,
) -> list[Episode]:
    """:func:`run_episode` on several envs in lockstep, each reset with its own seed: ``act``
    gets the envs that still have robots on the grid and their observation dicts (in the
    same order) and returns one action dict per env, so a policy can answer them all with one
    network call. Each env's episode is exactly the one :func:`run_episode` plays on it."""
    if len(seeds) != len(envs):
        raise ValueError(f"run_episodes: {len(envs)} envs but {len(seeds)} seeds")
    observations = [env.reset(seed=seed)[0] for env, seed in zip(envs, seeds)]
    tallies = [_Tally(env.agents) for env in envs]  # the robots the layout has
    if on_step is not None:
        for env in envs:
            on_step(env, 0)
    live = [i for i, env in enumerate(envs) if env.agents]
    while live:
        asked = [{a: observations[i][a] for a in envs[i].agents} for i in live]
        actions = act([envs[i] for i in live], asked)
        for i, chosen in zip(live, actions, strict=True):
            robots = list(envs[i].agents)
            observations[i], _, terms, _, infos = envs[i].step(chosen)
            tallies[i].count(robots, terms, infos)
            if on_step is not None:
                on_step(envs[i], tallies[i].steps)
        live = [i for i in live if envs[i].agents]
    return [tally.graded(env) for env, tally in zip(envs, tallies)]


class _Tally:
    """What one env's episode has done so far, per robot."""

    def __init__(self, names: Sequence[str]):
        self.names = list(names)
        self.pieces = dict.fromkeys(self.names, 0)
        self.reached = dict.fromkeys(self.names, False)
        self.steps = self.blocks = 0

    def count(self, robots: list[str], terms: dict, infos: dict) -> None:
        self.steps += 1
        for a in robots:
            if a in infos:
                # a capacity's robot hands pieces over at the goal and goes on
                self.pieces[a] = infos[a]["carrying"] + infos[a].get("delivered", 0)
                self.reached[a] = bool(terms[a])
                self.blocks += bool(infos[a]["blocked"] and not infos[a]["bumped"])

    def graded(self, env) -> Episode:
        total = float(sum(env.episode_returns.values()))
        delivered = sum(self.pieces.values())
        flags = [self.reached[a] for a in self.names]
        try:
            result, why = (
                classify_episode(
                    env.layout, flags, delivered, self.steps, team_return=total,
                    rewards=env.rewards, collect=env.collect, capacity=env.world.capacity,
                ),
                "",
            )  # fmt: skip
        except SolverError as error:
            result, why = None, str(error)
        at_goal = sum(self.pieces[a] for a in self.names if self.reached[a])
        return Episode(total, self.steps, delivered, tuple(flags), self.blocks, result, why,
                       at_goal)  # fmt: skip


__all__ = ["Episode", "run_episode", "run_episodes"]
