"""What every network engine is made of (any learner on the Q-network: dqn, vdn, qmix),
built and checkpointed in one place.

An engine (one run through PettingZoo, or S simulations of the batched env) differs only in its
env; both emit the grouped robot layout (n = 1 for one robot), so a collected batch becomes
stored team rows and ``StepArrays`` by one conversion (:mod:`trainers.engines.rows`).
Everything else is here: the members' network, the one :class:`~trainers.q_learner.Learner`, the
schedule and acting policy, the per-simulation memory, the episode log, the collector, the
learning step after each batch and the checkpoint rule.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import ReplayBuffer

from warehouse import Layout, ObservationConfig, n_actions
from warehouse.world_state import world_state_size

from ..config import TrainConfig
from ..conv_network import ConvQNetwork
from ..exploration import ThesisPolicy
from ..keys import (
    ACTION_KEY,
    EXPLORATION_SEED,
    MASK_KEY,
    NETWORK_SEED,
    OBS_KEY,
    REPLAY_SEED,
    STEPS_KEY,
)
from ..memory import make_memory
from ..network import QNetwork, RobotQ, policy_entries, robot_ids
from ..q_learner import Learner, memory_rows
from ..q_networks import make_q_network
from ..runs.checkpoint import run_entries
from ..schedule import ThesisSchedule
from .episode_log import NO_LIMIT, EpisodeLog, StepArrays
from .members import kept_state
from .rows import step_arrays, team_rows


@dataclass
class NetworkParts:
    """The learning side of S simulations (seeds ``seeds``) of ``robots`` robots each; with
    ``config.agent_id`` in a fleet, the network's inputs are the widths plus n.
    ``vision_columns``: the observation's leading columns that hold the vision windows
    (:func:`vision_columns`)."""

    net: QNetwork | ConvQNetwork
    learner: Learner
    policy: ThesisPolicy
    memory: ReplayBuffer
    episodes: EpisodeLog
    worlds: int = 1
    """W, the worlds each member steps (a many-maps run, or a batch of S members over W
    worlds each): the episode log then has one slot per world (S * W, member-major)."""

    @classmethod
    def build(
        cls,
        config: TrainConfig,
        widths: list[int],
        seeds: list[int],
        robots: int = 1,
        vision_columns: int = 0,
        mask: bool = True,
        worlds: int = 1,
        state_width: int = 0,
        width: int | None = None,
        limited: bool = True,
    ) -> NetworkParts:
        """The parts of S simulations reading the grouped layout; ``mask``: whether the env
        writes ``("robot", "mask")`` (the PettingZoo wrapper of one robot does not);
        ``worlds``: W worlds per member, whose episodes are logged per world with no episode
        limit (the engine counts them per member and ends each member's run);
        ``state_width``: the world state's length when the env writes it (QMIX's
        ``mixing_state = "world"``, :func:`mixer_state_width`); ``width``: the network's
        padded input width, if wider than the widest member's (the env's ``width``);
        ``limited``: whether one world a member logs at most ``config.episodes`` episodes
        (the batched engine's members; False: an engine that numbers the episodes itself and
        keeps those after the run's last for a run extended, :class:`WorldsLog`)."""
        ids = robot_ids(config.agent_id, robots)
        widths = [w + ids for w in widths]  # the one-hot robot index, if any
        actions = n_actions(config.collect)
        net = make_q_network(
            config,
            widths,
            [s + NETWORK_SEED for s in seeds],
            actions,
            width=None if width is None else width + ids,
            robots=robots,
        )
        schedule = ThesisSchedule(
            len(seeds),
            memory_rows(config, robots),
            config.eps_init,
            config.eps_decay,
            config.eps_min,
            config.warmup_episodes,
        )
        robot_q = RobotQ(net, robots, ids > 0)
        policy = ThesisPolicy(
            robot_q,
            schedule,
            [s + EXPLORATION_SEED for s in seeds],
            robots,
            obs_key=OBS_KEY,
            action_key=ACTION_KEY,
            steps_key=STEPS_KEY,
            mask_key=MASK_KEY if mask else None,
            worlds=worlds,
        )
        if worlds == 1:
            slots, limit = len(seeds), config.episodes if limited else NO_LIMIT
        else:
            slots, limit = len(seeds) * worlds, NO_LIMIT
        return cls(
            net=net,
            learner=Learner(config, net, robots, seeds, vision_columns, state_width),
            policy=policy,
            memory=make_memory(memory_rows(config, robots), [s + REPLAY_SEED for s in seeds]),
            episodes=EpisodeLog(slots, robots, limit),
            worlds=worlds,
        )

    def policy_entries(self, i: int = 0) -> dict:
        """Member ``i``'s trained policy as checkpoint entries (:func:`policy_entries`)."""
        return policy_entries(self.net.member_state(i), self.net.widths[i])

    def checkpoint_entries(self, kind: str, config: TrainConfig, worlds: dict) -> dict:
        """The checkpoint entries of one simulation of engine ``kind``
        (:func:`~trainers.runs.checkpoint.run_entries`): member 0's policy, every part's
        state as its ``training``, and ``worlds`` (the env's snapshot)."""
        return run_entries(kind, config, self.policy_entries(), self.state_dict(), worlds)

    def learn(
        self,
        steps: TensorDictBase,
        truncation_as_terminal: bool,
        keep: torch.Tensor | None = None,
        learning: np.ndarray | None = None,
    ) -> StepArrays:
        """The learning step after a collector batch, for every engine: store the team rows of
        the time-major grouped ``steps`` ``[T, S]`` (one per env step and simulation), run
        the updates now due on the members still learning and count their losses in the
        running episodes. Returns the steps as ``StepArrays`` for the episode log.

        ``keep`` ``[T, W]`` bool (a many-maps run's curriculum, one member): store only those
        steps; the updates due still count every env step, and none run while the memory is
        empty. With W worlds per member, ``steps`` is ``[T, S * W]`` (member-major): each
        member stores its W worlds' rows of a step one after the other, ``[T * W, S]``, and
        ``learning`` (S,) bool names the members whose run goes on (None: those the parts'
        episode log counts as learning with one world a member, all of them with W)."""
        stored = team_rows(steps, truncation_as_terminal, self.learner.row_keys)
        worlds = self.worlds
        if worlds > 1:  # [T, S * W] -> [T * W, S]: each member's rows, time-major
            members = stored.shape[1] // worlds
            stored = stored.reshape(-1, members, worlds).permute(0, 2, 1).reshape(-1, members)
        added = torch.ones(stored.shape[0], dtype=torch.int64)
        schedule = self.policy.schedule
        if learning is None:  # one world a member: its log counts; W worlds: the engine's
            learning = self.episodes.learning if worlds == 1 else np.ones(self.net.members, bool)
        learning = torch.from_numpy(np.asarray(learning, dtype=bool))
        if worlds > 1:  # every member stores W rows a step; the engine ends each run
            warm = schedule.warmup_episodes is not None and bool(schedule.started.any())
            due = self._rounds_due(len(added), warm)
        else:
            due = self.learner.updates_due(len(self.memory), added)
        if keep is not None:
            stored = stored[keep.reshape(-1)]
            if len(self.memory) + stored.shape[0] == 0:
                due = 0
        if stored.shape[0]:
            self.memory.extend(stored)
        if schedule.warmup_episodes is not None and not schedule.memory_full.all():
            # members past their warm-up learn before the memory is full: the updates of
            # every step of the batch, masked to them (docs/SCIENCE.md, "warm-up")
            started = torch.from_numpy(schedule.started)
            if bool(started.any()) and worlds == 1:
                due = max(due, self.learner.config.updates_per_step * len(added))
            learning = learning & started
        losses = self.learner.update(self.memory, due, None if learning.all() else learning)
        losses = losses.numpy()
        if worlds > 1 and len(losses):  # each member's losses count in each of its worlds
            losses = np.repeat(losses, worlds, axis=1)
        self.episodes.add_losses(losses)
        return step_arrays(steps)

    def _rounds_due(self, added: int, started: bool) -> int:
        """A many-maps run's updates after storing ``added`` rows: ``updates_per_step`` for
        each stored row, counted over the whole run, that is a multiple of ``update_every``
        and leaves the memory full (any row once the warm-up has ``started`` learning, as
        the whole batch does for one world). Every member stores as many rows, so the count
        is the same for all; a member not yet started is masked out of them."""
        config = self.learner.config
        after = int(self.policy.schedule.transitions[0])  # rows stored so far, this batch's too
        before = after - added
        start = before if started else max(before, self.learner.capacity_rows - 1)
        rounds = after // config.update_every - start // config.update_every
        return max(rounds, 0) * config.updates_per_step

    def collector(self, env, frames_per_batch: int) -> Collector:
        """TorchRL's collector over ``env`` with the acting policy. The collector calls the
        policy once to discover its output keys; what that probe did to the exploration
        state is undone."""
        state = self.policy.exploration_state()
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=DeprecationWarning)
            collector = Collector(
                env,
                self.policy,
                frames_per_batch=frames_per_batch,
                total_frames=-1,
                auto_register_policy_transforms=False,
                track_traj_ids=False,  # nothing reads them; a tenth of a fleet step's time
            )
        self.policy.load_exploration_state(state)
        return collector

    def member_frames(self) -> int:
        """A member's env steps per collector batch: ``frames_per_batch`` in each of its
        W worlds."""
        return self.worlds * self.learner.config.frames_per_batch

    def kept_state(self, old: dict, keep: list[int]) -> dict:
        """``old`` (:meth:`state_dict` of a larger batch) for its members ``keep``, shaped
        like these parts (built for those members): :func:`.members.kept_state`."""
        parameters = self.learner.optimizer.param_groups[0]["params"]
        return kept_state(old, self.state_dict(), keep, parameters, self.worlds)

    def state_dict(self) -> dict:
        """Learner, exploration, replay memory (with its cursor and generators), episodes."""
        return {
            "learner": self.learner.state_dict(),
            "exploration": self.policy.exploration_state(),
            "memory": self.memory.state_dict(),
            "episodes": self.episodes.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        self.learner.load_state_dict(state["learner"])
        self.policy.load_exploration_state(state["exploration"])
        self.memory.load_state_dict(state["memory"])
        self.episodes.load_state_dict(state["episodes"])


def vision_columns(robots: int, observation: ObservationConfig) -> int:
    """The leading columns of each robot's observation in a world of ``robots`` robots that
    hold its vision windows (layers x k x k; docs/RULES.md section 3): the rest is its pieces
    array and position. The agnostic observation: its whole-map view layers; the rest is the
    pieces carried."""
    if observation.agnostic:
        rows, cols = observation.view
        return observation.layers(robots) * rows * cols
    return observation.layers(robots) * observation.vision**2


def mixer_state_width(config: TrainConfig, layout: Layout) -> int:
    """The length of the world state QMIX's mixer reads (``mixing_state = "world"``,
    docs/RULES.md section 6.5), or 0 when the learner reads none (the envs then write none)."""
    if config.agent != "qmix" or config.mixing_state != "world":
        return 0
    return world_state_size(layout.height, layout.width, layout.n_robots, layout.n_pieces)


def checkpoint_due(counts_before: np.ndarray, episodes: EpisodeLog, every: int) -> bool:
    """A checkpoint is due at the end of a batch in which the slowest simulation that was
    learning finished a multiple of ``every`` episodes (one run: every ``every``-th episode)."""
    was_learning = counts_before < episodes.limit
    if not was_learning.any():
        return False
    before = int(counts_before[was_learning].min())
    after = int(episodes.count[was_learning].min())
    return after // every > before // every and after < episodes.limit
