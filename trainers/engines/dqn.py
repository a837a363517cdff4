"""What every DQN engine is made of, built and checkpointed in one place.

An engine (one run through PettingZoo, or S simulations over the compiled tables) differs only
in its env and in how it turns a collected batch into stored transitions and ``StepArrays``.
Everything else is here: the members' network, the one :class:`~trainers.learner.Learner`, the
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

from ..config import TrainConfig
from ..exploration import ThesisPolicy
from ..keys import EXPLORATION_SEED, NETWORK_SEED, REPLAY_SEED
from ..learner import Learner
from ..memory import make_memory
from ..network import QNetwork, RobotQ
from ..schedule import ThesisSchedule
from .episodes import EpisodeLog


@dataclass
class DQNParts:
    """The learning side of S simulations (seeds ``seeds``) of ``robots`` robots each; with
    ``config.agent_id`` in a fleet, the network's inputs are the widths plus n.
    ``vision_columns``: the observation's leading columns that hold the vision windows
    (:func:`vision_columns`)."""

    net: QNetwork
    learner: Learner
    policy: ThesisPolicy
    memory: ReplayBuffer
    episodes: EpisodeLog

    @classmethod
    def build(
        cls,
        config: TrainConfig,
        widths: list[int],
        seeds: list[int],
        robots: int = 1,
        vision_columns: int = 0,
        **policy_keys,
    ) -> DQNParts:
        if config.agent_id and robots > 1:
            widths = [w + robots for w in widths]  # the one-hot robot index
        actions = n_actions(config.collect)
        net = QNetwork(widths, [s + NETWORK_SEED for s in seeds], config.hidden, actions)
        schedule = ThesisSchedule(
            len(seeds),
            memory_rows(config, robots),
            config.eps_init,
            config.eps_decay,
            config.eps_min,
            config.warmup_episodes,
        )
        robot_q = RobotQ(net, robots, config.agent_id and robots > 1)
        policy = ThesisPolicy(
            robot_q, schedule, [s + EXPLORATION_SEED for s in seeds], robots, **policy_keys
        )
        return cls(
            net=net,
            learner=Learner(config, net, robots, seeds, vision_columns),
            policy=policy,
            memory=make_memory(memory_rows(config, robots), [s + REPLAY_SEED for s in seeds]),
            episodes=EpisodeLog(len(seeds), robots, config.episodes),
        )

    def learn(self, stored: TensorDictBase, added: torch.Tensor) -> None:
        """The learning step after a collector batch, for every engine: store ``stored``
        (``[rows, S]`` transitions; ``added`` ``[T]`` rows per env step), then run the updates
        now due on the members still learning, and count their losses in the running
        episodes."""
        due = self.learner.updates_due(len(self.memory), added)
        self.memory.extend(stored)
        learning = torch.from_numpy(self.episodes.learning)
        schedule = self.policy.schedule
        if schedule.warmup_episodes is not None and not schedule.memory_full.all():
            # members past their warm-up learn before the memory is full: the updates of
            # every step of the batch, masked to them (docs/SCIENCE.md, "warm-up")
            started = torch.from_numpy(schedule.started)
            if bool(started.any()):
                due = max(due, self.learner.config.updates_per_step * len(added))
            learning = learning & started
        losses = self.learner.update(self.memory, due, None if learning.all() else learning)
        self.episodes.add_losses(losses.numpy())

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


def vision_columns(layout: Layout, observation: ObservationConfig) -> int:
    """The leading columns of each robot's observation that hold its vision windows (layers x
    k x k; docs/RULES.md section 3): the rest is its pieces array and position."""
    return observation.layers(layout.n_robots) * observation.vision**2


def memory_rows(config: TrainConfig, robots: int) -> int:
    """The memory's capacity in rows: ``buffer_size`` counts robot transitions, as in the
    thesis; a fleet's team row holds ``robots`` of them (ceil(buffer_size / robots) rows)."""
    return -(-config.buffer_size // robots)


def checkpoint_due(counts_before: np.ndarray, episodes: EpisodeLog, every: int) -> bool:
    """A checkpoint is due at the end of a batch in which the slowest simulation that was
    learning finished a multiple of ``every`` episodes (one run: every ``every``-th episode)."""
    was_learning = counts_before < episodes.limit
    if not was_learning.any():
        return False
    before = int(counts_before[was_learning].min())
    after = int(episodes.count[was_learning].min())
    return after // every > before // every and after < episodes.limit
