"""One IPPO or MAPPO simulation: TorchRL's collector feeds the actor-critic learner
(:mod:`trainers.actor_critic`) in the one loop of a simulation over its worlds
(:func:`~trainers.engines.worlds_loop.run_worlds`), on-policy.

Through the PettingZoo env (the default): collect ``frames_per_batch`` env steps through
:class:`~trainers.engines.wrapper.WarehouseWrapper` with the shared policy sampling its
moves, learn from them (GAE, ``ppo_epochs`` passes of minibatches), log each episode that
ended (its epsilon column is 0: the policy's randomness is its own), checkpoint at the end of
the batch in which every ``checkpoint_every``-th episode ended. A checkpoint holds the learner
(actor, critic, Adam, both generators), the episode log, the episode in progress in the world
(``world``) and the wall time, so ``resume`` continues a killed run exactly; its ``network``
is the actor, the run's policy.

With ``envs = E`` above 1 (or ``engine = "batched"``, or a layout source) the simulation
steps E copies of its world as one :class:`~trainers.engines.batched_env.BatchedEnv` (the
compiled tables for one robot, the batched rules for a fleet; with ``layouts`` a level each
episode), the batched engines' TorchRL env (its state is the checkpoint's ``env``): a
collector batch is E worlds x ``ceil(frames_per_batch / E)`` steps (time the last dimension,
as GAE reads it), and the episodes of all worlds are numbered in the order they end (world
by world within a step; :class:`~trainers.engines.episode_log.WorldsLog`), each row's
``env_steps`` the steps of all E worlds so far. With E = 1 it is the PettingZoo run, number
for number (``tests/trainers/test_ppo.py``).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import warnings

import numpy as np
import torch
from torchrl.collectors import Collector

import warehouse

from ..actor_critic import PPOLearner
from ..config import TrainConfig
from ..evaluation import greedy_actor, make_summary, run_greedy_episode
from ..keys import EPSILON_KEY, OBS_KEY
from ..network import policy_entries, robot_ids
from ..q_learner import NonFiniteLoss
from ..runs.checkpoint import run_entries
from ..runs.rundir import RunDir
from ..worlds import ManyMapsSpec, WorldSpec
from .actor_critic_parts import critic_state_width
from .batched_env import BatchedEnv
from .curriculum import LEVEL_KEY, TRAINED_KEY
from .episode_log import WorldsLog
from .many_maps import layouts_summary
from .network_parts import vision_columns
from .rows import step_arrays
from .worlds_loop import WorldsLearner, run_worlds
from .wrapper import make_env

KIND = "ppo"


def build(config: TrainConfig, world: warehouse.WarehouseEnv):
    """``(env, learner)``: the wrapped env and the actor-critic of one simulation."""
    layout = world.layout
    state_width = critic_state_width(config, layout)
    env = make_env(world, config.seed, return_state=state_width > 0)
    robots = len(world.possible_agents)
    learner = PPOLearner(
        config,
        robots,
        int(env.observation_spec[OBS_KEY].shape[-1]),
        vision_columns(robots, world.obs_config),
        state_width,
        masked=env.use_mask,
    )
    return env, learner


def batched(config: TrainConfig) -> bool:
    """Whether the run steps the batched env (``envs`` above 1, ``engine = "batched"``, or a
    layout source)."""
    return config.envs > 1 or config.engine == "batched" or config.layouts is not None


def build_batched(config: TrainConfig, world: warehouse.WarehouseEnv | None):
    """``(env, learner)``: ``config.envs`` copies of the world as one BatchedEnv (or, with
    ``layouts``, the envs worlds of the many-maps engine, a level each episode), and the
    actor-critic (the same as :func:`build`'s, for the same widths)."""
    if config.layouts is not None:
        steps = math.ceil(config.frames_per_batch / config.envs)
        spec = dataclasses.replace(
            ManyMapsSpec.of(config),
            episodes_started=config.episodes + config.envs * (steps + 1),
        )
        env = BatchedEnv(spec)
        learner = PPOLearner(
            config, env.robots, env.width, vision_columns(env.robots, env.config),
            masked=env.robots > 1,
        )  # fmt: skip
        return env, learner
    layout = world.layout
    state_width = critic_state_width(config, layout)
    env = BatchedEnv([WorldSpec.of(config, layout)] * config.envs, world_state=state_width > 0)
    learner = PPOLearner(
        config,
        env.robots,
        env.width,
        vision_columns(env.robots, world.obs_config),
        state_width,
        masked=len(world.possible_agents) > 1,  # as make_env's use_mask
    )
    return env, learner


def train(
    config: TrainConfig,
    run: RunDir,
    world: warehouse.WarehouseEnv | None,
    logger=None,
    resume: dict | None = None,
) -> dict:
    """Train per ``config`` on ``world`` into ``run`` (continuing checkpoint ``resume`` if
    given); returns the summary dictionary. One loop for both envs, the one of every learner
    (:func:`~trainers.engines.worlds_loop.run_worlds`): the PettingZoo env (a batch ``[T]``)
    or E batched worlds (``[E, T]``, time last, as GAE reads it)."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # it prints INFO lines to stdout
    many = batched(config)
    env, learner = build_batched(config, world) if many else build(config, world)
    worlds = config.envs if many else 1
    log = WorldsLog(worlds, env.robots if many else len(world.possible_agents), config.episodes)
    if resume is not None:  # before the collector is built: its first reset continues it
        if many:
            env.restore_on_next_reset(resume["worlds"])
        else:
            world.restore_on_next_reset(resume["worlds"])
    sampling = learner.sampling_state()  # the collector's probe of the policy draws
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        collector = Collector(
            env,
            learner.policy,
            frames_per_batch=worlds * math.ceil(config.frames_per_batch / worlds),
            total_frames=-1,
            auto_register_policy_transforms=False,
            track_traj_ids=False,
        )
    learner.load_sampling_state(sampling)  # the run's draws start here
    if resume is not None:
        learner.load_state_dict(resume["training"]["learner"])
        log.log.load_state_dict(resume["training"]["episodes"])

    curriculum = many and env.curriculum

    def learn(batch):
        batch.set(EPSILON_KEY, torch.zeros(*batch.shape, 1))
        keep = batch.get(TRAINED_KEY) if curriculum else None  # [E, T]: replays only
        losses = learner.update(batch, keep)
        if curriculum:  # the positive GAE advantages score the batch's episodes
            positive = batch.get(learner.loss.tensor_keys.advantage).clamp_min(0)
            values = positive.reshape(*batch.shape, -1).mean(-1)
            done = batch.get(("next", "done")).reshape(batch.shape)
            env.levels.add_value_losses(
                values.T.numpy(), batch.get(LEVEL_KEY).T.numpy(), done.T.numpy()
            )
        if not np.isfinite(losses).all():
            raise NonFiniteLoss(
                f"non-finite loss in episode {log.done + 1}; the last good checkpoint is kept"
            )
        log.add_losses(losses[:, 0])
        # time-major [T, E]; the PettingZoo env's [T] is one world
        return step_arrays(batch.transpose(0, 1) if many else batch.unsqueeze(1))

    def entries() -> dict:
        net = learner.actor_net
        return run_entries(
            KIND, config, policy_entries(net.member_state(0), net.widths[0]),
            {"learner": learner.state_dict(), "episodes": log.log.state_dict()},
            env.snapshot() if many else world.snapshot(),
        )  # fmt: skip

    parts = WorldsLearner(learn, entries, learner.weights_finite, lambda: learner.updates)
    total = run_worlds(config, run, collector, parts, log, logger, resume, epsilon=False)
    if config.layouts is not None:
        net = learner.actor_net
        return layouts_summary(
            KIND, config, net.member(0), net.layers, learner.updates, log.env_steps, total,
            env.levels,
        )  # fmt: skip
    return _summary(config, world, learner, log.logged_env_steps, total)


def _summary(config: TrainConfig, world, learner: PPOLearner, env_steps: int, wall: float):
    """``summary.json``: the greedy episode of the shared policy on a fresh episode."""
    world.restore_on_next_reset(None)  # the greedy episode starts afresh
    robots = len(world.possible_agents)
    greedy = run_greedy_episode(
        world, greedy_actor(learner.actor_net.member(0), robot_ids(config.agent_id, robots))
    )
    layers = learner.actor_net.layers
    return make_summary(
        KIND, config, world.layout, env_steps, wall, learner.updates, layers, greedy
    )


__all__ = ["KIND", "batched", "build", "build_batched", "train"]
