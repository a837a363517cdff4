"""One learner on many worlds: ``envs`` worlds stepping together, a new layout each episode
(``layouts``) or E copies of one map.

A run with ``TrainConfig.layouts`` (the generalisation agent, docs/GENERALISATION.md) trains
one network from W = ``envs`` worlds (one robot, or the source's fleet: ``:r2``) of
:class:`~trainers.engines.batched_env.BatchedEnv`, each episode a level of the source's
training split
(:mod:`trainers.engines.levels`). It is built from the parts every network engine shares
(:class:`~trainers.engines.network_parts.NetworkParts` with one member over W worlds):
TorchRL's collector steps the W worlds with the one acting policy, every env step stores W
team rows (n = 1) in the one replay memory, ``updates_per_step`` updates run after every
``update_every``-th stored row once the memory is full (or the warm-up is over), and the
exploration schedule decays once per episode of any world.

``metrics.csv`` gets one row per episode in the order they end (world by world within a
step); its ``env_steps`` counts the steps of all W worlds up to the step in which the episode
ended. The run stops at the batch in which its ``episodes``-th episode
ends; the episodes that end after it in that batch are kept in the checkpoint, so a run
extended with ``--resume --episodes`` logs exactly what the longer run would have. A
checkpoint holds the parts, the worlds (their levels and the level stream) and the wall
time, so ``--resume`` continues a killed run exactly. The summary grades the greedy policy
on layouts of the source's validation split (:func:`trainers.heldout.evaluate_layouts`).

Without a layout source (``envs`` above 1 on one map, any Q-learner: dqn, vdn, qmix, a
fleet's team rows included) the W worlds are copies of the run's map in
:class:`~trainers.engines.batched_env.BatchedEnv` (the compiled tables for one robot, the
batched rules for a fleet), and the summary is the one-map engines' (the greedy episode on
the map against its optimum).
"""

from __future__ import annotations

import logging

import numpy as np
import torch

from ..config import TrainConfig
from ..evaluation import make_summary
from ..heldout import evaluate_layouts, heldout_layouts
from ..keys import GROUP
from ..runs.rundir import RunDir
from ..runs.scalars import log_learning
from ..settings import changed_settings, preset_entries
from ..worlds import ManyMapsSpec, WorldSpec
from .batched_env import BatchedEnv
from .curriculum import LEVEL_KEY, TRAINED_KEY
from .episode_log import WorldsLog
from .network_parts import NetworkParts, mixer_state_width, vision_columns
from .selection import RunPolicy
from .worlds_loop import WorldsLearner, run_worlds

KIND = "many-maps"
#: Validation layouts the summary grades the final policy on (the split for tuning: never
#: trained on, and not the test split the suite reports).
SUMMARY_LAYOUTS = 100


def build(config: TrainConfig, world=None) -> tuple[BatchedEnv, NetworkParts]:
    """``(env, parts)``: the W worlds and the learning parts of their one member. With a
    layout source the worlds draw a level each episode; without one (``world``: the run's
    PettingZoo env, for its layout) they are W copies of the one map, a fleet's included."""
    if config.layouts is not None:
        env = BatchedEnv(ManyMapsSpec.of(config))
        state_width = 0
    else:
        layout = world.layout if world is not None else None
        state_width = mixer_state_width(config, layout or WorldSpec.of(config).layout())
        env = BatchedEnv([WorldSpec.of(config, layout)] * config.envs, world_state=state_width > 0)
    parts = NetworkParts.build(
        config,
        [env.obs_widths[0]],
        [config.seed],
        env.robots,
        vision_columns(env.robots, env.config),
        worlds=config.envs,
        state_width=state_width,
        limited=False,  # one world too: its WorldsLog keeps the episodes after the run's last
    )
    return env, parts


def train(config: TrainConfig, run: RunDir, world=None, logger=None, resume=None) -> dict:
    """Train per ``config`` into ``run`` (continuing checkpoint ``resume`` if given); returns
    the summary. ``world``: the run's PettingZoo env of its one map (None with a layout
    source, whose worlds come from ``config.layouts``). The loop is the one of every learner
    over E worlds (:func:`~trainers.engines.worlds_loop.run_worlds`)."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    env, parts = build(config, world)
    episodes, learner = parts.episodes, parts.learner
    learner.track_values = logger is not None
    log = WorldsLog(config.envs, env.robots, config.episodes, episodes)
    if resume is not None:
        parts.load_state_dict(resume["training"])
        env.restore_on_next_reset(resume["worlds"])
    collector = parts.collector(env, config.envs * config.frames_per_batch)
    policy = None  # a layout source is graded on held-out layouts (no greedy selection)
    if config.layouts is None:
        policy = RunPolicy(config, WorldSpec.of(config, kept=world.layout), parts, resume)

    def learn(batch):
        steps = batch.transpose(0, 1)  # [T, W]
        keep = None
        if env.curriculum:  # score the batch's episodes, then learn from the replays only
            keep = steps.get(TRAINED_KEY)
            env.levels.add_value_losses(*value_losses(parts.net, steps, config.gamma))
        arrays = parts.learn(steps, config.truncation_as_terminal, keep)
        log_learning(logger, learner, 0)
        return arrays

    def entries() -> dict:
        entries = parts.checkpoint_entries(KIND, config, env.snapshot())
        if policy is None:
            return entries
        return policy.entries(entries, finished=log.done >= config.episodes)

    after_batch = policy.after_batch if policy is not None else None
    learning = WorldsLearner(
        learn, entries, learner.weights_finite, lambda: learner.updates, after_batch
    )
    wall = run_worlds(config, run, collector, learning, log, logger, resume)
    if policy is not None:  # one map: its greedy episode, as every one-map engine
        greedy, _ = policy.pick()
        return make_summary(
            KIND, config, world.layout, log.env_steps, wall,
            parts.learner.updates, parts.net.layers, greedy, envs=config.envs,
        )  # fmt: skip
    return summary(config, parts, log.env_steps, wall, env)


def value_losses(net, steps, gamma: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A curriculum's scores of one robot's time-major ``steps`` ``[T, W]``: the positive
    one-step TD error ``max(r + gamma max_a Q(s', a) - Q(s, a), 0)`` of the online network
    ``net`` (no bootstrap past the goal) ``[T, W]``, each step's level ``[T, W]`` and whether
    it ended its episode ``[T, W]`` (:meth:`~trainers.engines.curriculum.PrioritisedLevels.
    add_value_losses`)."""
    t, w = steps.shape
    obs = steps.get((GROUP, "observation"))
    width = obs.shape[-1]
    with torch.no_grad():
        q = net(obs.reshape(1, -1, width)).reshape(t, w, -1)
        after = net(steps.get(("next", GROUP, "observation")).reshape(1, -1, width))
    taken = q.gather(-1, steps.get((GROUP, "action")).reshape(t, w, 1)).squeeze(-1)
    going = ~steps.get(("next", GROUP, "terminated")).reshape(t, w)
    reward = steps.get(("next", GROUP, "reward")).reshape(t, w)
    target = reward + gamma * going * after.reshape(t, w, -1).max(-1).values
    done = steps.get(("next", "done")).reshape(t, w)
    return (target - taken).clamp_min(0).numpy(), steps.get(LEVEL_KEY).numpy(), done.numpy()


def summary(config: TrainConfig, parts: NetworkParts, env_steps: int, wall: float, env) -> dict:
    """``summary.json`` of a many-maps run: the training source and the greedy policy graded
    on :data:`SUMMARY_LAYOUTS` layouts of its validation split (or the maps themselves, for a
    list)."""
    net = parts.net
    return layouts_summary(
        KIND, config, net.member(0), net.layers, parts.learner.updates, env_steps, wall,
        env.levels,
    )  # fmt: skip


def layouts_summary(
    engine: str,
    config: TrainConfig,
    policy,
    layers: list[int],
    updates: int,
    env_steps: int,
    wall: float,
    levels,
) -> dict:
    """:func:`summary` of any learner on a layout source, trained by ``engine`` (its kind):
    ``policy`` (observations ``[k, D]`` -> ``[k, A]``, greedy by argmax) graded on the
    validation split; ``layers`` its widths; ``levels`` the run's
    :class:`~trainers.engines.levels.LevelDraws`."""
    source = levels.source
    validation = heldout_layouts(source, "validation", SUMMARY_LAYOUTS)
    graded = evaluate_layouts(policy, config, validation)
    return {
        "layouts": source.spec,
        "training_levels": levels.describe(),
        "agent": config.agent,
        "engine": engine,
        "envs": config.envs,
        "observation": config.observation,
        "episodes": config.episodes,
        "seed": config.seed,
        "env_steps": env_steps,
        "updates": updates,
        "wall_time_s": round(wall, 3),
        "env_steps_per_s": round(env_steps / wall, 1) if wall > 0 else None,
        "network_layers": layers,
        "changed_settings": changed_settings(config),
        **preset_entries(config),
        "validation": {k: v for k, v in graded.items() if k != "layouts"},
    }


__all__ = ["KIND", "build", "layouts_summary", "train", "summary"]
