"""The thesis agent on TorchRL: a collector feeds a replay buffer, ``DQNLoss`` trains the MLP.

The loop, after TorchRL's ``sota-implementations/dqn``: collect ``frames_per_batch`` env steps,
store the per-robot transitions, and once the memory is full run ``updates_per_step`` updates
for every env step of the batch (sample, loss, backward, Adam, target update); log each episode
that ended; checkpoint at the end of the batch in which every ``checkpoint_every``-th episode
ended.

A checkpoint holds everything that decides the future (networks, optimiser, target counter,
exploration counters and generator, the replay memory with its cursor and generator, the
episode in progress in the world, the bookkeeping of the running episode, the logged-episode
count), so ``resume`` continues a killed run exactly: the same metrics and the same weights as
an uninterrupted run.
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
    """A loss or a weight that is NaN or infinite."""


def greedy_actor(net: torch.nn.Module):
    """``act(world, observations [n, D] float32) -> actions [n]``: argmax of the Q-values."""

    def act(world, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.as_tensor(obs)).argmax(dim=-1).numpy()

    return act


def train_dqn(config: TrainConfig, run: RunDir, logger=None, resume: dict | None = None) -> dict:
    """Train per ``config`` into ``run`` (continuing checkpoint ``resume`` if given); returns
    the summary dictionary."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)  # it prints INFO lines to stdout
    world = make_world(config)
    env = make_env(config, world)
    net, actor, loss_actor = make_model(config, env)
    exploration = make_exploration(config, env)
    loss, target_updater = make_loss(config, loss_actor)
    optimiser = make_optimizer(config, loss)
    memory = make_replay_buffer(config)
    tracker = EpisodeTracker(len(world.possible_agents))
    updates, wall_before = 0, 0.0
    if resume is not None:
        net.load_state_dict(resume["network"])
        loss.load_state_dict(resume["loss"])
        optimiser.load_state_dict(resume["optimizer"])
        if target_updater is not None and "target_counter" in resume:
            target_updater.counter = int(resume["target_counter"])
        exploration.load_extra_state(resume["exploration"])
        memory.load_state_dict(resume["memory"])
        tracker = EpisodeTracker.from_state(resume["tracker"])
        updates, wall_before = int(resume["updates"]), float(resume["wall_s"])
        world.restore_on_next_reset(resume["world"])  # the collector's first reset continues it
    exploration_state = exploration.extra_state()
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        collector = Collector(
            env,
            TensorDictSequential(actor, exploration),
            frames_per_batch=config.frames_per_batch,
            total_frames=-1,
            auto_register_policy_transforms=False,
        )
    # The collector calls the policy once to discover its output keys; undo what that
    # probe did to the exploration counters and generator.
    exploration.load_extra_state(exploration_state)
    n_inputs = int(env.observation_spec[GROUP, "observation"].shape[-1])
    progress = Progress(config.episodes, enabled=not config.quiet, initial=tracker.episodes)
    start = time.perf_counter()

    def checkpoint() -> None:
        if not all(torch.isfinite(p).all() for p in net.parameters()):
            raise NonFiniteLoss(
                f"non-finite weights after episode {tracker.episodes}; the last good "
                "checkpoint is kept"
            )
        save_checkpoint(
            run.checkpoint_file,
            {
                "agent": "dqn",
                "config": config.to_dict(),
                "n_inputs": n_inputs,
                "network": net.state_dict(),
                "loss": loss.state_dict(),
                "optimizer": optimiser.state_dict(),
                "target_counter": getattr(target_updater, "counter", 0),
                "exploration": exploration.extra_state(),
                "memory": memory.state_dict(),
                "tracker": tracker.state(),
                "world": world.snapshot(),
                "episodes": tracker.episodes,
                "env_steps": tracker.env_steps,
                "updates": updates,
                "wall_s": wall_before + time.perf_counter() - start,
            },
        )

    try:
        if tracker.episodes < config.episodes:
            for batch in collector:
                transitions = flatten_transitions(batch, config.truncation_as_terminal)
                before = len(memory)
                memory.extend(transitions)
                n_updates = _learning_steps(batch, before, config) * config.updates_per_step
                losses = _update(
                    loss, optimiser, target_updater, memory, n_updates, config.batch_size
                )
                if losses and not all(math.isfinite(v) for v in losses):
                    raise NonFiniteLoss(
                        f"non-finite loss in episode {tracker.episodes + 1}, between env steps "
                        f"{tracker.env_steps + 1} and {tracker.env_steps + len(batch)}; the "
                        "last good checkpoint is kept"
                    )
                updates += n_updates
                tracker.add_losses(losses)
                due = False
                for row in tracker.consume(batch):
                    if row["episode"] > config.episodes:
                        continue
                    row["wall_s"] = wall_before + time.perf_counter() - start
                    run.log_episode(row)
                    _log(logger, row)
                    progress.update(row)
                    due |= row["episode"] % config.checkpoint_every == 0
                if tracker.episodes >= config.episodes:
                    break
                if due:
                    checkpoint()
    finally:
        collector.shutdown()
        progress.close()
    wall = wall_before + time.perf_counter() - start
    checkpoint()
    greedy = run_greedy_episode(make_world(config), greedy_actor(net))
    return _summary(
        config, world, tracker.env_steps, wall, updates, [n_inputs, config.hidden, 4], greedy
    )


def _log(logger, row: dict) -> None:
    if logger is None:
        return
    for key in ("return", "steps", "pieces", "epsilon", "mean_loss"):
        if not (isinstance(row[key], float) and math.isnan(row[key])):
            logger.log_scalar(key, float(row[key]), step=row["episode"])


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
