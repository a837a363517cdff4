"""The thesis agent on TorchRL: a collector feeds a replay buffer, ``DQNLoss`` trains the MLP.

The loop, after TorchRL's ``sota-implementations/dqn``: collect ``frames_per_batch`` env steps,
store the per-robot transitions, and once the memory is full run ``updates_per_step`` updates
for every env step of the batch (sample, loss, backward, Adam, target update); log each episode
that ended; checkpoint every ``checkpoint_every`` episodes.
"""

from __future__ import annotations

import logging
import math
import time
import warnings

import numpy as np
import torch
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector

from .checkpoint import save_checkpoint
from .config import TrainConfig
from .episodes import EpisodeTracker
from .evaluation import GreedyEpisode, run_greedy_episode
from .exploration import GROUP
from .factories import (
    flatten_transitions,
    make_env,
    make_exploration,
    make_loss,
    make_model,
    make_optimizer,
    make_replay_buffer,
    make_world,
)
from .progress import Progress
from .runs import RunDir


class NonFiniteLoss(ArithmeticError):
    """A loss or Q-value that is NaN or infinite."""


def greedy_actor(net: torch.nn.Module):
    """``act(world, observations [n, D] float32) -> actions [n]``: argmax of the Q-values."""

    def act(world, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.as_tensor(obs)).argmax(dim=-1).numpy()

    return act


def train_dqn(config: TrainConfig, run: RunDir, logger=None) -> dict:
    """Train per ``config`` into ``run``; returns the summary dictionary."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # it prints INFO lines to stdout
    world = make_world(config)
    env = make_env(config, world)
    net, actor, loss_actor = make_model(config, env)
    exploration = make_exploration(config, env)
    policy = TensorDictSequential(actor, exploration)
    loss, target_updater = make_loss(config, loss_actor)
    optimiser = make_optimizer(config, loss)
    memory = make_replay_buffer(config)
    n_robots = len(world.possible_agents)
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        collector = Collector(
            env,
            policy,
            frames_per_batch=config.frames_per_batch,
            total_frames=-1,
            auto_register_policy_transforms=False,
        )
    tracker = EpisodeTracker(n_robots)
    progress = Progress(config.episodes, enabled=not config.quiet)
    start = time.perf_counter()
    updates = 0

    def checkpoint() -> None:
        save_checkpoint(
            run.checkpoint_file,
            {
                "agent": "dqn",
                "config": config.to_dict(),
                "network": net.state_dict(),
                "loss": loss.state_dict(),
                "optimizer": optimiser.state_dict(),
                "exploration": exploration.extra_state(),
                "episodes": tracker.episodes,
                "env_steps": tracker.env_steps,
                "updates": updates,
                "n_inputs": int(env.observation_spec[GROUP, "observation"].shape[-1]),
            },
        )

    try:
        for batch in collector:
            transitions = flatten_transitions(batch, config.truncation_as_terminal)
            before = len(memory)
            memory.extend(transitions)
            n_updates = _learning_steps(batch, before, config) * config.updates_per_step
            losses = _update(loss, optimiser, target_updater, memory, n_updates, config.batch_size)
            if losses and not all(math.isfinite(v) for v in losses):
                raise NonFiniteLoss(
                    f"non-finite loss in episode {tracker.episodes + 1}, between env steps "
                    f"{tracker.env_steps + 1} and {tracker.env_steps + len(batch)}; the last "
                    f"good checkpoint is kept"
                )
            updates += n_updates
            tracker.add_losses(losses)
            for row in tracker.consume(batch):
                row["wall_s"] = time.perf_counter() - start
                run.log_episode(row)
                if logger is not None:
                    for key in ("return", "steps", "pieces", "epsilon", "mean_loss"):
                        if not (isinstance(row[key], float) and math.isnan(row[key])):
                            logger.log_scalar(key, float(row[key]), step=row["episode"])
                progress.update(row)
                if row["episode"] % config.checkpoint_every == 0:
                    checkpoint()
                if row["episode"] >= config.episodes:
                    break
            if tracker.episodes >= config.episodes:
                break
    finally:
        collector.shutdown()
        progress.close()
    wall = time.perf_counter() - start
    checkpoint()
    greedy = run_greedy_episode(make_world(config), greedy_actor(net))
    return _summary(
        config,
        world,
        tracker.env_steps,
        wall,
        updates,
        [int(env.observation_spec[GROUP, "observation"].shape[-1]), config.hidden, 4],
        greedy,
    )


def _update(
    loss, optimiser, target_updater, memory, n_updates: int, batch_size: int
) -> list[float]:
    """``n_updates`` DQN updates on minibatches drawn together (one sampling call for all:
    independent uniform draws, exactly as if drawn one by one, since nothing is stored
    in between). Returns the loss of each update."""
    if n_updates == 0:
        return []
    batches = memory.sample(batch_size * n_updates).split(batch_size)
    losses = []
    for minibatch in batches:
        value = loss(minibatch)["loss"]
        optimiser.zero_grad(set_to_none=True)
        value.backward()
        optimiser.step()
        if target_updater is not None:
            target_updater.step()
        losses.append(value.detach())
    return torch.stack(losses).tolist()


def _learning_steps(batch, before: int, config: TrainConfig) -> int:
    """Env steps of the batch after which the memory was full (no learning before that)."""
    if (GROUP, "mask") in batch.keys(include_nested=True):
        alive = batch.get((GROUP, "mask")).reshape(len(batch), -1).sum(-1)
    else:
        alive = torch.full((len(batch),), batch.get((GROUP, "action")).shape[-1])
    stored = before + torch.cumsum(alive, 0)
    return int((stored >= config.buffer_size).sum())


def _summary(config, world, env_steps, wall, updates, layers, greedy: GreedyEpisode) -> dict:
    import warehouse

    optimum = warehouse.solve(world.layout.with_robots(1))
    return {
        "map": config.map,
        "agent": config.agent,
        "vision": config.vision,
        "episodes": config.episodes,
        "seed": config.seed,
        "env_steps": env_steps,
        "updates": updates,
        "wall_time_s": round(wall, 3),
        "env_steps_per_s": round(env_steps / wall, 1) if wall > 0 else None,
        "network_layers": layers,
        "greedy": greedy.as_dict(),
        "optimal": {
            "return": optimum.total_return,
            "steps": optimum.steps,
            "min_steps_all_pieces": optimum.min_steps,
        },
    }
