"""One simulation through the PettingZoo env: TorchRL's collector feeds the learner.

The loop, after TorchRL's ``sota-implementations/dqn``: collect ``frames_per_batch`` env
steps through :class:`~trainers.engines.wrapper.WarehouseWrapper`, store one team row per env
step (:mod:`trainers.engines.rows`; n = 1 for one robot), run the updates due (none until the
memory is full), log each episode that ended, checkpoint at the end of the batch in which every
``checkpoint_every``-th episode ended. Any number of robots, one loop: a fleet's robots share
one network.

The run is a batch of one of the parts every engine shares
(:mod:`trainers.engines.network_parts`), so it computes exactly what the batched engine
computes for the same seed. A checkpoint holds those parts, the episode in progress in the
world and the wall time, so ``resume`` continues a killed run exactly.
"""

from __future__ import annotations

import logging

import warehouse

from ..config import TrainConfig
from ..evaluation import make_summary
from ..keys import OBS_KEY
from ..q_learner import NonFiniteLoss
from ..runs.rundir import RunDir
from ..runs.scalars import log_learning
from ..worlds import WorldSpec
from .episode_log import WorldsLog
from .network_parts import NetworkParts, mixer_state_width, vision_columns
from .selection import RunPolicy
from .worlds_loop import WorldsLearner, run_worlds
from .wrapper import make_env

KIND = "pettingzoo"


def build(config: TrainConfig, world: warehouse.WarehouseEnv):
    """``(env, parts)``: the wrapped env and the learning parts of one simulation."""
    state_width = mixer_state_width(config, world.layout)
    env = make_env(world, config.seed, return_state=state_width > 0)
    robots = len(world.possible_agents)
    width = int(env.observation_spec[OBS_KEY].shape[-1])
    parts = NetworkParts.build(
        config,
        [width],
        [config.seed],
        robots,
        vision_columns(robots, world.obs_config),
        mask=env.use_mask,
        state_width=state_width,
        limited=False,  # an episode after the last of the run is kept, for a run extended
    )
    return env, parts


def train(
    config: TrainConfig,
    run: RunDir,
    world: warehouse.WarehouseEnv,
    logger=None,
    resume: dict | None = None,
) -> dict:
    """Train per ``config`` on ``world`` into ``run`` (continuing checkpoint ``resume`` if
    given); returns the summary dictionary. The loop is the one of every simulation over its
    worlds (:func:`~trainers.engines.worlds_loop.run_worlds`), with one world."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # it prints INFO lines to stdout
    env, parts = build(config, world)
    episodes, learner = parts.episodes, parts.learner
    learner.track_values = logger is not None
    log = WorldsLog(1, len(world.possible_agents), config.episodes, episodes)
    if resume is not None:
        parts.load_state_dict(resume["training"])
        world.restore_on_next_reset(resume["worlds"])  # the collector's first reset continues it
    collector = parts.collector(env, config.frames_per_batch)
    policy = RunPolicy(config, WorldSpec.of(config, kept=world.layout), parts, resume)

    def learn(batch):
        try:  # [T] -> [T, 1]: a batch of one simulation
            arrays = parts.learn(batch.unsqueeze(1), config.truncation_as_terminal)
        except NonFiniteLoss:
            raise NonFiniteLoss(
                f"non-finite loss in episode {int(episodes.count[0]) + 1}, between env "
                f"steps {int(episodes.env_steps[0]) + 1} and "
                f"{int(episodes.env_steps[0]) + len(batch)}; the last good checkpoint "
                "is kept"
            ) from None
        log_learning(logger, learner, 0)
        return arrays

    def entries() -> dict:
        entries = parts.checkpoint_entries(KIND, config, world.snapshot())
        return policy.entries(entries, finished=log.done >= config.episodes)

    learning = WorldsLearner(
        learn, entries, learner.weights_finite, lambda: learner.updates, policy.after_batch
    )
    wall = run_worlds(config, run, collector, learning, log, logger, resume)
    greedy, _ = policy.pick()  # the final weights' greedy episode, or a better one kept
    return make_summary(
        KIND,
        config,
        world.layout,
        log.logged_env_steps,  # the env steps of the run's episodes
        wall,
        learner.updates,
        parts.net.layers,
        greedy,
    )
