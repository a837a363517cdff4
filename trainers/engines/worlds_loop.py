"""The one training loop: :func:`drive_batches`, the collector's lifetime and the checkpoint
schedule of every engine, and :func:`run_worlds`, one simulation over E worlds (E = 1
included) on it: the PettingZoo engine's Q-learner, the many-maps engine's (a layout source,
or E copies of one map), the actor-critics (the PettingZoo env, or E batched worlds) and the
Q-table. The batched engine of S simulations (:mod:`trainers.engines.batched`) drives its
batch with :func:`drive_batches` too, its members leaving the batch through ``after``.

An engine supplies the TorchRL collector over its env (the PettingZoo wrapper, or a
:class:`~trainers.engines.batched_env.BatchedEnv`; the Q-table's episodes,
:class:`~trainers.engines.tabular.TableEpisodes`, stand in for one) and a
:class:`WorldsLearner`: how it
learns from a collector batch ``[E, T]`` (or ``[T]``), returning the batch's steps as
:class:`~trainers.engines.episode_log.StepArrays`, time-major ``[T, E]``; its checkpoint
entries (the worlds' state among them); whether its weights are finite. The loop does the
rest, once for all: progress, numbering the episodes of all worlds in the order they end
(:class:`~trainers.engines.episode_log.WorldsLog`), the checkpoint every
``checkpoint_every``-th episode and at the end (the episode count, the episodes that ended
after the run's last one, the wall time), the collector's lifetime, and a run extended with
``--resume --episodes`` logging first what ended after its old last episode.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

from tensordict import TensorDictBase

from ..config import TrainConfig
from ..q_learner import NonFiniteLoss
from ..runs.checkpoint import save_checkpoint
from ..runs.progress import Progress
from ..runs.rundir import RunDir
from .episode_log import EpisodeRow, StepArrays, WorldsLog


def drive_batches(
    collector,
    learn: Callable[[TensorDictBase], bool],
    due: Callable[[], bool],
    save: Callable[[], None],
    rebuild: Callable[[], Callable[[], object] | None] = lambda: None,
):
    """Feed the collector's batches to ``learn`` until it returns True (the run is done);
    after each other batch, whether a checkpoint is ``due`` is decided, ``rebuild`` may give
    a builder of the next collector (a batch whose members left: the old collector is shut
    down first, then the builder called), and then the checkpoint is saved (``save``) if it
    was due. The collector in use at the end is shut down whatever happens, and returned."""
    try:
        batches = iter(collector)
        while True:
            if learn(next(batches)):
                break
            checkpoint = due()
            builder = rebuild()
            if builder is not None:
                collector.shutdown()
                collector = builder()
                batches = iter(collector)
            if checkpoint:
                save()
    finally:
        collector.shutdown()
    return collector


@dataclass(frozen=True)
class WorldsLearner:
    """What a learner over E worlds gives :func:`run_worlds`."""

    learn: Callable[[TensorDictBase], StepArrays]
    """Learn from a collector batch ``[E, T]``; its steps as StepArrays ``[T, E]``."""
    entries: Callable[[], dict]
    """The checkpoint's entries of the engine and learner (kind, agent, config, policy,
    learner state, the worlds' state)."""
    finite: Callable[[], bool]
    """Whether every weight is finite (a checkpoint is refused otherwise)."""
    updates: Callable[[], int]
    """The learning updates so far (TensorBoard's step)."""
    after_batch: Callable[[int, int], None] | None = None
    """Called after each batch's episodes are logged, with the count of episodes ended before
    and after the batch, those after the run's last included (a greedy selection's turn:
    :mod:`~trainers.engines.selection`)."""


def run_worlds(
    config: TrainConfig,
    run: RunDir,
    collector,
    learner: WorldsLearner,
    log: WorldsLog,
    logger=None,
    resume: dict | None = None,
    epsilon: bool = True,
) -> float:
    """Train until ``config.episodes`` episodes are logged; returns the run's wall time
    (seconds, the resumed run's included). ``resume``: the checkpoint continued (its
    ``episodes``, ``unlogged`` and ``wall_s``; the engine restored the rest); ``epsilon``:
    whether the progress lines show it."""
    wall_before = 0.0
    if resume is not None:
        log.done, wall_before = int(resume["episodes"]), float(resume["wall_s"])
        log.unlogged = [EpisodeRow(*row) for row in resume.get("unlogged", [])]
    progress = Progress(config.episodes, enabled=not config.quiet, initial=log.done,
                        epsilon=epsilon)  # fmt: skip
    start = time.perf_counter()

    def wall() -> float:
        return wall_before + time.perf_counter() - start

    def checkpoint() -> None:
        if not learner.finite():
            raise NonFiniteLoss(
                f"non-finite weights after episode {log.done}; the last good checkpoint is kept"
            )
        save_checkpoint(
            run.checkpoint_file,
            {
                **learner.entries(),
                "episodes": log.done,
                "unlogged": [list(dataclasses.astuple(row)) for row in log.unlogged],
                "wall_s": wall(),
            },
        )

    before = log.done

    def learn(batch) -> bool:
        nonlocal before
        before = log.done
        ended_before = log.done + len(log.unlogged)  # those after the run's last included
        ended = log.consume(learner.learn(batch))
        log.write(ended, run, logger, progress, learner.updates(), wall)
        if learner.after_batch is not None:
            learner.after_batch(ended_before, log.done + len(log.unlogged))
        return log.done >= config.episodes

    def due() -> bool:
        return log.done // config.checkpoint_every > before // config.checkpoint_every

    try:
        log.write(log.take_waiting(), run, logger, progress, learner.updates(), wall)
        if log.done < config.episodes:
            collector = drive_batches(collector, learn, due, checkpoint)
    finally:
        collector.shutdown()  # once more is nothing (drive_batches shut it down)
        progress.close()
    total = wall()
    checkpoint()
    return total


__all__ = ["WorldsLearner", "drive_batches", "run_worlds"]
