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
import time

import warehouse

from ..config import TrainConfig
from ..evaluation import greedy_actor, make_summary, run_greedy_episode
from ..keys import OBS_KEY
from ..network import robot_ids
from ..q_learner import NonFiniteLoss
from ..runs.checkpoint import save_checkpoint
from ..runs.progress import Progress
from ..runs.rundir import RunDir
from ..runs.scalars import log_learning
from .episode_log import log_ended
from .network_parts import NetworkParts, checkpoint_due, mixer_state_width, vision_columns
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
        vision_columns(world.layout, world.obs_config),
        mask=env.use_mask,
        state_width=state_width,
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
    given); returns the summary dictionary."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # it prints INFO lines to stdout
    env, parts = build(config, world)
    episodes, learner = parts.episodes, parts.learner
    learner.track_values = logger is not None
    wall_before = 0.0
    if resume is not None:
        parts.load_state_dict(resume["parts"])
        wall_before = float(resume["wall_s"])
        world.restore_on_next_reset(resume["world"])  # the collector's first reset continues it
    collector = parts.collector(env, config.frames_per_batch)
    progress = Progress(config.episodes, enabled=not config.quiet, initial=int(episodes.count[0]))
    start = time.perf_counter()

    def checkpoint() -> None:
        if not learner.weights_finite():
            raise NonFiniteLoss(
                f"non-finite weights after episode {int(episodes.count[0])}; the last good "
                "checkpoint is kept"
            )
        save_checkpoint(
            run.checkpoint_file,
            {
                "kind": KIND,
                "agent": config.agent,
                "config": config.to_dict(),
                **parts.policy_entries(),
                "parts": parts.state_dict(),
                "world": world.snapshot(),
                "episodes": int(episodes.count[0]),
                "wall_s": wall_before + time.perf_counter() - start,
            },
        )

    try:
        if episodes.learning[0]:
            for batch in collector:
                before = episodes.count.copy()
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
                log_ended(
                    episodes.consume(arrays), run, logger, progress, learner.updates,
                    lambda: wall_before + time.perf_counter() - start,
                )  # fmt: skip
                if not episodes.learning[0]:
                    break
                if checkpoint_due(before, episodes, config.checkpoint_every):
                    checkpoint()
    finally:
        collector.shutdown()
        progress.close()
    wall = wall_before + time.perf_counter() - start
    checkpoint()
    world.restore_on_next_reset(None)  # the greedy episode starts afresh
    greedy = run_greedy_episode(
        world,
        greedy_actor(parts.net.member(0), robot_ids(config.agent_id, len(world.possible_agents))),
    )
    rows = episodes.rows[0]
    return make_summary(
        KIND,
        config,
        world.layout,
        rows[-1].env_steps if rows else 0,  # the env steps of the run's episodes
        wall,
        learner.updates,
        parts.net.layers,
        greedy,
    )


__all__ = ["KIND", "build", "train"]
