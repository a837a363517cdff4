"""S simulations trained together as one batched computation.

TorchRL's ``Collector`` steps one env of batch ``[S]`` with the acting policy of all members:
:class:`~trainers.engines.batched_env.BatchedEnv` (the compiled tables for one robot per world,
the batched rules for S copies of one fleet world), in the grouped robot layout for every robot
count. Each env step stores one team row ``[S]`` (:mod:`trainers.engines.rows`; n = 1 for one
robot), one loop for one robot and fleets; each update samples a minibatch per
simulation and runs one loss call over all of them (the one
:class:`~trainers.q_learner.Learner`). Every simulation draws only from its own generators
(weights, exploration, minibatches), so a batch of one computes exactly what the PettingZoo
engine computes, and a batch of k gives the episodes of k separate runs up to float
rounding: the batched matmuls of a larger or padded batch may round the last bit
differently, and over hundreds of episodes such a bit can flip an argmax
(docs/REPRODUCTION.md measures how often that changes a result).

With ``envs`` = E > 1 every member steps E copies of its world (S x E worlds, member-major),
as the many-maps engine steps one simulation's E worlds: each env step stores E team rows per
member in its memory column, the updates follow the rows stored (``update_every``), epsilon
decays once per episode of any of the member's worlds, and its episodes are numbered in the
order they end (:class:`~trainers.engines.episode_log.MemberWorldsLog`); a batch of one is
``warehouse train --envs E`` bit for bit. (A warm-up, ``warmup_episodes``, starts a member's
updates before the memory is full; in a batch of several, a member not yet started still
draws its minibatches and counts Adam's shared step while masked out, so its run then parts
from its own run after some episodes, at E = 1 as at E > 1.)

A simulation that reaches its episode count is finished at once: its weights are copied, its
greedy episode is run and its result is handed to ``on_finish``; after that collector batch it
leaves the batch (its network slice, optimiser moments, memory column, exploration and world:
:mod:`trainers.engines.members`), so a straggler no longer carries the finished members.
Checkpoints name the members still in the batch, and a resume rebuilds exactly that batch.

The same loop trains the actor-critics (``ippo``, ``mappo``: S seeds of one world,
:class:`~trainers.engines.actor_critic_parts.ActorCriticParts`, on-policy: each member learns
from the batch it just collected, with no memory or epsilon), and members on a layout source
(``SimulationSpec.world`` a :class:`~trainers.worlds.ManyMapsSpec`: each member's E worlds
draw a level every episode from its own stream, :class:`~trainers.engines.levels.MemberLevels`,
and a finished member is graded on the source's validation layouts, as ``warehouse train
--layouts`` grades a run).
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

import warehouse

from ..config import PPO_AGENTS, TrainConfig
from ..evaluation import make_summary
from ..heldout import evaluate_layouts, heldout_layouts
from ..network import policy_entries
from ..q_learner import NonFiniteLoss
from ..runs.checkpoint import (
    CheckpointError,
    load_latest,
    previous_path,
    run_entries,
    save_checkpoint,
)
from ..runs.rundir import RunDir
from ..runs.scalars import log_learning, log_scalars
from ..worlds import ManyMapsSpec, WorldSpec
from .actor_critic_parts import ActorCriticParts, critic_state_width
from .batched_env import BatchedEnv, level_draws
from .episode_log import EpisodeLog, EpisodeRow, MemberWorldsLog
from .levels import MemberLevels
from .many_maps import SUMMARY_LAYOUTS
from .members import kept_snapshot
from .network_parts import NetworkParts, checkpoint_due, mixer_state_width, vision_columns
from .selection import GreedySelection
from .worlds_loop import drive_batches

KIND = "batched"
#: The fields of a ``ManyMapsSpec`` that are its run's, not its world's (the rest are
#: ``TrainConfig`` fields of the same names: ``ManyMapsSpec.of``).
RUN_FIELDS_OF_A_SOURCE = ("envs", "episodes_started", "seed", "curriculum")


@dataclass(frozen=True)
class SimulationSpec:
    """One simulation: its world (one map, or a layout source: a
    :class:`~trainers.worlds.ManyMapsSpec` whose ``seed`` is the level stream's, the
    simulation's own in every engine), its seed (network ``seed``, exploration ``seed + 1``,
    replay ``seed + 2``, as in every engine) and a free label (the experiment id)."""

    world: WorldSpec | ManyMapsSpec
    seed: int = 0
    tag: str = ""

    def as_dict(self) -> dict:
        world = self.world
        settings = world.as_dict() if isinstance(world, WorldSpec) else dataclasses.asdict(world)
        return {"world": settings, "seed": self.seed, "tag": self.tag}


@dataclass
class SimulationResult:
    """A finished simulation: its episodes, its greedy episode and its policy's weights (the final
    ones, or with ``greedy_every`` the better kept ones: :mod:`.selection`)."""

    spec: SimulationSpec
    rows: list[EpisodeRow]
    env_steps: int
    wall_s: float
    greedy: dict
    network: dict[str, torch.Tensor]  # a one-member network state dict (``member_state``)
    updates: int
    layers: list[int]  # the member's network layers, its input width first

    def as_dict(self) -> dict:
        """Plain data (no weights) for the reproduction's simulation files."""
        return {
            "spec": self.spec.as_dict(),
            "returns": [r.total_return for r in self.rows],
            "steps": [r.steps for r in self.rows],
            "pieces": [r.pieces for r in self.rows],
            "reached_goal": [r.reached_goal for r in self.rows],
            "epsilon": [r.epsilon for r in self.rows],
            "robot_blocks": [r.robot_blocks for r in self.rows],
            # episodes in which it made a learning update (0: the memory never filled)
            "learning_episodes": sum(r.mean_loss == r.mean_loss for r in self.rows),
            "env_steps": self.env_steps,
            "wall_s": self.wall_s,
            "greedy": self.greedy,
        }


def train_simulations(
    specs: list[SimulationSpec],
    config: TrainConfig,
    on_finish: Callable[[SimulationResult], None] | None = None,
    checkpoint: Path | None = None,
    on_episode: Callable[[int, EpisodeRow, int], None] | None = None,
    keep_checkpoint: bool = False,
    tensorboard: Callable[[int], object] | None = None,
    resume: dict | None = None,
    leave_finished: bool = True,
) -> list[SimulationResult]:
    """Train every simulation of ``specs`` with the agent settings of ``config`` (its world
    fields and seed are not used: each spec has its own), each over ``config.envs`` copies of
    its world.

    With ``checkpoint``, the whole batch is saved there every ``config.checkpoint_every``
    episodes of its slowest learning simulation, and a call that finds the file continues from
    it exactly (simulations already finished are not reported again); ``resume``, a checkpoint
    already loaded, is continued instead of reading the file. The file is removed when
    every simulation is done, unless ``keep_checkpoint`` (then the last state is saved there).
    ``on_episode(i, row, updates)`` receives each episode simulation ``i`` finishes.
    ``tensorboard(i)``, when given, returns simulation ``i``'s TorchRL logger: its learning
    scalars go there (episode scalars are ``on_episode``'s to log).
    With ``leave_finished`` (the default), the members finished in a collector batch leave
    the batch after it (:func:`_without_finished`); without it they keep stepping with the
    others, masked out of the updates (the batch before members left; for measurements).
    Returns the results of the simulations finished in this call."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.set_num_threads(1)
    results: list[SimulationResult | None] = [None] * len(specs)
    wall_before = 0.0
    wanted = [s.as_dict() for s in specs]
    state = resume
    if state is None and checkpoint is not None and Path(checkpoint).exists():
        state = load_latest(Path(checkpoint))
    #: the batch's members: the index in ``specs`` of each simulation still in the batch
    members = list(range(len(specs)))
    if state is not None:
        if state.get("specs") != wanted:
            raise CheckpointError(f"{checkpoint}: holds other simulations than this batch")
        members = [int(i) for i in state.get("members", members)]
    env, parts = build(specs, config, state and state.get("width"), members)
    log = member_log(parts, config)
    selection = GreedySelection(config.greedy_every, len(specs), lambda i: specs[i].world.build(),
                                config.agent_id)  # fmt: skip
    parts.learner.track_values = tensorboard is not None
    if state is not None:
        parts.load_state_dict(state["training"])
        if isinstance(log, MemberWorldsLog):
            log.load_state_dict(state["member_episodes"])
        env.restore_on_next_reset(state["worlds"])
        wall_before = float(state["wall_s"])
        selection.load_state_dict(state.get("selection"))
        for k, i in enumerate(members):  # a run extended: the episodes after its old last
            for row in log.take_late(k):
                if on_episode is not None:
                    on_episode(i, row, parts.learner.updates)
    frames = parts.member_frames()  # a member's frames per collector batch
    collector = parts.collector(env, len(members) * frames)
    start = time.perf_counter()

    def save() -> None:
        policy = {}
        if len(specs) == 1:  # a run of one: its policy, the picked one once it has finished
            done = results[0]
            policy = (
                parts.policy_entries()
                if done is None
                else policy_entries(done.network, parts.net.widths[0])
            )
        payload = {
            **run_entries(KIND, config, policy, parts.state_dict(), env.snapshot()),
            "specs": wanted,
            "members": members,
            "width": env.width,
            "wall_s": wall_before + time.perf_counter() - start,
            "episodes": int(log.count.min()),
            "unlogged": [],  # each member's episodes are logged as they end
        }
        if isinstance(log, MemberWorldsLog):
            payload["member_episodes"] = log.state_dict()
        if selection.every:
            payload["selection"] = selection.state_dict()
        if not parts.learner.weights_finite():
            raise NonFiniteLoss("non-finite weights; the last good checkpoint is kept")
        save_checkpoint(Path(checkpoint), payload)

    before = log.count.copy()

    def learn(batch) -> bool:
        nonlocal before
        steps = batch.transpose(0, 1)  # [T, S * W]: time-major, as stored
        before = log.count.copy()
        ended_before = [log.ended(k) for k in range(len(members))]
        # the members that finished learn no more (counted across each member's worlds)
        arrays = parts.learn(steps, config.truncation_as_terminal, learning=log.learning)
        if tensorboard is not None:
            for k in np.flatnonzero(log.learning):
                log_learning(tensorboard(members[k]), parts.learner, int(k))
        finished = []
        # a member finished before this batch (kept in it: leave_finished off) keeps only
        # the late episodes of its last batch, those a run extended would log
        waiting = {int(k): len(log.late[k]) for k in np.flatnonzero(before >= log.limit)}
        for k, row in log.consume(arrays):
            if on_episode is not None:
                on_episode(members[k], row, parts.learner.updates)
            if row.episode == log.limit:
                finished.append(k)
        for k, count in waiting.items():
            log.late[k] = log.late[k][:count]
        for k in range(len(members)):  # the greedy episodes due after this batch
            # (every episode that ended in it counts, one after the limit too, as a run
            # extended counts it: the members that started the batch learning)
            episode = selection.due(ended_before[k], log.ended(k)) if before[k] < log.limit else 0
            if episode:
                selection.consider_member(members[k], episode, parts.net, k)
        for k in finished:
            i = members[k]
            wall = wall_before + time.perf_counter() - start
            results[i] = _finish(specs[i], i, k, parts, log.rows[k], wall, selection, config)
            if on_finish is not None:
                on_finish(results[i])
        return not log.learning.any()

    def due() -> bool:
        return checkpoint is not None and checkpoint_due(before, log, config.checkpoint_every)

    def rebuild():
        """The members still learning as a batch of their own (those finished leave)."""
        if not leave_finished or log.learning.all():
            return None

        def build_kept():
            nonlocal env, parts, members, log
            keep = np.flatnonzero(log.learning).tolist()
            members = [members[k] for k in keep]
            env, parts, log = _without_finished(env, parts, log, keep, specs, members, config)
            return parts.collector(env, len(members) * frames)

        return build_kept

    if log.learning.any():
        collector = drive_batches(collector, learn, due, save, rebuild)
    else:
        collector.shutdown()
    if keep_checkpoint:  # a finished run's result, even when its checkpoint was complete
        for k, i in enumerate(members):
            if results[i] is None and not log.learning[k]:
                wall = wall_before + time.perf_counter() - start
                results[i] = _finish(specs[i], i, k, parts, log.rows[k], wall, selection, config)
    if checkpoint is not None:
        if keep_checkpoint:
            save()
        else:
            for path in (Path(checkpoint), previous_path(Path(checkpoint))):
                path.unlink(missing_ok=True)
    return [r for r in results if r is not None]


def build(
    specs: list[SimulationSpec],
    config: TrainConfig,
    width: int | None = None,
    members: list[int] | None = None,
    levels: MemberLevels | None = None,
):
    """``(env, parts)`` of a batch: one robot per world over the compiled tables (each world
    its own map and observation settings), or S copies of one fleet world over the rules;
    each member steps ``config.envs`` = W copies of its world (member-major: world
    ``k * W + w`` is member ``k``'s); observations and network inputs padded to ``width`` if
    it is wider than the widest world's (a batch that its widest members left keeps its
    width, so the matmuls of the members that stay see the same shapes). ``members``: the
    indices in ``specs`` of the simulations in the batch (None: all; those finished left). On
    layout sources (``ManyMapsSpec`` worlds) each member's E worlds draw a level each episode
    from the member's own stream, over one pool of every spec's levels (kept as members
    leave; ``levels``: the batch's level streams before members left, whose pool is kept). The
    actor-critics (:class:`~trainers.engines.actor_critic_parts.ActorCriticParts`) train S
    simulations of one world. Every world's collect rule is the config's (the networks'
    outputs follow it)."""
    pool = specs
    specs = pool if members is None else [pool[i] for i in members]
    if any(s.world.collect != config.collect for s in specs):
        raise ValueError(f"every simulation's world collects as the config does ({config.collect})")
    on_policy = config.agent in PPO_AGENTS
    worlds = config.envs
    if isinstance(specs[0].world, ManyMapsSpec):  # a layout source: a level each episode
        if config.greedy_every:
            raise ValueError("greedy_every picks on one map; a layout source is graded on "
                             "validation layouts")  # fmt: skip
        sources = [_member_source(s, worlds) for s in pool]
        if sources[0].curriculum:  # its scores come from the many-maps engine's learn step
            raise ValueError("a curriculum trains one simulation: warehouse train --layouts")
        if levels is not None and members is not None:
            levels = levels.for_members(members)
        else:
            levels = level_draws(sources, members)
        active = range(len(pool)) if members is None else members
        env = BatchedEnv([sources[i] for i in active], width=width, levels=levels)
        state_width = 0
    else:
        if on_policy and len({s.world for s in specs}) > 1:
            raise ValueError("a batch of actor-critic simulations trains one world")
        layout = specs[0].world.layout()
        state_width = (critic_state_width if on_policy else mixer_state_width)(config, layout)
        env = BatchedEnv(
            [s.world for s in specs for _ in range(worlds)],
            world_state=state_width > 0,
            width=width,
        )
    if on_policy:
        parts = ActorCriticParts.build(
            config, env.width, [s.seed for s in specs], env.robots,
            vision_columns(env.robots, env.config), state_width, worlds,
        )  # fmt: skip
        return env, parts
    parts = NetworkParts.build(
        config,
        env.obs_widths[::worlds],
        [s.seed for s in specs],
        env.robots,
        vision_columns(env.robots, env.config),
        state_width=state_width,
        width=env.width,
        worlds=worlds,
    )
    return env, parts


def _member_source(spec: SimulationSpec, worlds: int) -> ManyMapsSpec:
    """The layout source of member ``spec`` over its ``worlds`` worlds, its levels drawn from
    its own seed (``seed + LAYOUT_SEED``, as its run alone draws them)."""
    if not isinstance(spec.world, ManyMapsSpec):
        raise ValueError("a batch's members are all on layout sources or all on maps")
    return dataclasses.replace(spec.world, envs=worlds, seed=spec.seed)


def member_log(parts: NetworkParts, config: TrainConfig) -> EpisodeLog | MemberWorldsLog:
    """What counts each member's episodes: the parts' own log (one world a member), or a
    :class:`~trainers.engines.episode_log.MemberWorldsLog` over its slot per world."""
    if parts.worlds == 1:
        return parts.episodes
    return MemberWorldsLog(parts.episodes, parts.worlds, config.episodes)


def _without_finished(
    env: BatchedEnv,
    parts: NetworkParts,
    log: EpisodeLog | MemberWorldsLog,
    keep: list[int],
    specs: list[SimulationSpec],
    members: list[int],
    config: TrainConfig,
) -> tuple[BatchedEnv, NetworkParts, EpisodeLog | MemberWorldsLog]:
    """The batch rebuilt for its members ``keep`` (the simulations ``members`` of
    ``specs``), each with its state in the old batch (:mod:`trainers.engines.members`), and
    its episode count; the old batch is left as it was."""
    levels = env.levels if isinstance(env.levels, MemberLevels) else None
    new_env, new_parts = build(specs, config, env.width, members, levels)
    new_parts.learner.track_values = parts.learner.track_values
    new_parts.load_state_dict(new_parts.kept_state(parts.state_dict(), keep))
    snapshot = kept_snapshot(env.snapshot(), new_env.snapshot(), keep, parts.worlds)
    new_env.restore_on_next_reset(snapshot)
    if isinstance(log, MemberWorldsLog):
        return new_env, new_parts, log.kept(new_parts.episodes, keep)
    return new_env, new_parts, new_parts.episodes


def _finish(
    spec: SimulationSpec,
    i: int,
    k: int,
    parts: NetworkParts,
    rows: list[EpisodeRow],
    wall: float,
    selection: GreedySelection,
    config: TrainConfig,
) -> SimulationResult:
    """The result of simulation ``i`` (``spec``), member ``k`` of the batch, finished: its
    final weights' greedy episode, or the better one ``selection`` kept, and those weights;
    on a layout source, its final weights graded on the source's validation layouts (the
    grade of a many-maps run's summary, :func:`~trainers.heldout.evaluate_layouts`)."""
    if isinstance(spec.world, ManyMapsSpec):
        world = spec.world  # graded with the settings its worlds trained with
        grading = config.replace(
            **{f.name: getattr(world, f.name) for f in dataclasses.fields(world)
               if f.name not in RUN_FIELDS_OF_A_SOURCE}
        )  # fmt: skip
        validation = heldout_layouts(world.source(), "validation", SUMMARY_LAYOUTS)
        graded = evaluate_layouts(parts.net.member(k), grading, validation)
        greedy = {key: value for key, value in graded.items() if key != "layouts"}
        network = parts.net.member_state(k)
    else:
        greedy, network = selection.choose_member(i, parts.net, k)
    return SimulationResult(
        spec=spec,
        rows=list(rows),
        env_steps=rows[-1].env_steps,  # up to the end of its last episode
        wall_s=wall,
        greedy=greedy,
        network=network,
        updates=parts.learner.updates,
        layers=[parts.net.widths[k]] + parts.net.layers[1:],
    )


def train(
    config: TrainConfig,
    run: RunDir,
    world: warehouse.WarehouseEnv,
    logger=None,
    resume: dict | None = None,
) -> dict:
    """``warehouse train --engine batched``: one simulation as a batch of one, into ``run``
    (the same files, metrics and weights as the PettingZoo engine), on ``world``'s layout (the
    run's kept copy on a resume), continuing the checkpoint ``resume`` if given."""
    from ..runs.progress import Progress

    spec = SimulationSpec(WorldSpec.of(config, kept=world.layout), config.seed)
    done = int(resume["episodes"]) if resume is not None else 0
    progress = Progress(config.episodes, enabled=not config.quiet, initial=done)
    start = time.perf_counter()
    wall_before = float(resume["wall_s"]) if resume is not None else 0.0

    def on_episode(i: int, row: EpisodeRow, updates: int) -> None:
        metrics = row.as_metrics()
        metrics["wall_s"] = wall_before + time.perf_counter() - start
        run.log_episode(metrics)
        log_scalars(logger, metrics, updates)
        progress.update(metrics)

    try:
        results = train_simulations(
            [spec],
            config,
            checkpoint=run.checkpoint_file,
            on_episode=on_episode,
            keep_checkpoint=True,
            tensorboard=(lambda i: logger) if logger is not None else None,
            resume=resume,
        )
    finally:
        progress.close()
    result = results[0]
    return make_summary(
        KIND,
        config,
        world.layout,
        result.env_steps,
        result.wall_s,
        result.updates,
        result.layers,
        result.greedy,
    )
