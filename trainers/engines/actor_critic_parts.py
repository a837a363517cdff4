"""What the batched engine is made of for the actor-critics (``ippo``, ``mappo``): S
simulations' :class:`~trainers.actor_critic.PPOLearner` and episode log, with the face of
:class:`~trainers.engines.network_parts.NetworkParts` that
:func:`~trainers.engines.batched.train_simulations` reads (``learn``, ``collector``,
``state_dict``, ``kept_state``, ``net``, ``episodes``, ``worlds``).

A member is one IPPO or MAPPO simulation over E worlds of its one map (member-major in the
batched env: world ``k * E + e`` is member ``k``'s). Each collector batch is E worlds x
``ceil(frames_per_batch / E)`` steps a member, as the run alone collects
(:mod:`trainers.engines.ppo`); each member learns from its own steps only (its own
minibatches, order, gradient clip and loss mean, in one loss call over all members), and
samples its actions from its own generator, so a member of a batch computes what its run alone
computes, up to the float rounding of batched matmuls. On-policy: no memory.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector

from warehouse import Layout
from warehouse.world_state import world_state_size

from ..actor_critic import PPOLearner
from ..config import TrainConfig
from ..keys import EPSILON_KEY
from ..network import policy_entries
from ..q_learner import NonFiniteLoss
from .episode_log import NO_LIMIT, EpisodeLog, StepArrays
from .members import fit, kept_optimizer, kept_worlds
from .rows import step_arrays


def critic_state_width(config: TrainConfig, layout: Layout) -> int:
    """The world state's length when MAPPO's critic reads it (``mixing_state = "world"``),
    else 0 (the env then writes none)."""
    if config.agent != "mappo" or config.mixing_state != "world":
        return 0
    return world_state_size(layout.height, layout.width, layout.n_robots, layout.n_pieces)


@dataclass
class ActorCriticParts:
    """The learning side of S actor-critic simulations of ``robots`` robots each."""

    learner: PPOLearner
    episodes: EpisodeLog
    worlds: int = 1
    """E, the worlds each member steps (the episode log then has a slot per world)."""

    @classmethod
    def build(
        cls,
        config: TrainConfig,
        width: int,
        seeds: list[int],
        robots: int,
        vision_columns: int,
        state_width: int = 0,
        worlds: int = 1,
    ) -> ActorCriticParts:
        """The parts of S simulations (``seeds``) reading ``width``-wide observations of one
        world; ``state_width``: the world state's length (:func:`critic_state_width`)."""
        learner = PPOLearner(
            config, robots, width, vision_columns, state_width, masked=robots > 1, seeds=seeds
        )
        if worlds == 1:
            log = EpisodeLog(len(seeds), robots, config.episodes)
        else:  # a slot per world, no limit: the engine counts each member's episodes
            log = EpisodeLog(len(seeds) * worlds, robots, NO_LIMIT)
        return cls(learner, log, worlds)

    @property
    def net(self):
        """The members' actor: their policies, in the Q-network's format."""
        return self.learner.actor_net

    def member_frames(self) -> int:
        """A member's env steps per collector batch: E worlds x ``ceil(frames_per_batch /
        E)`` steps, as its run alone collects."""
        config = self.learner.config
        return self.worlds * math.ceil(config.frames_per_batch / self.worlds)

    def policy_entries(self, i: int = 0) -> dict:
        """Member ``i``'s trained policy as checkpoint entries (:func:`policy_entries`)."""
        return policy_entries(self.net.member_state(i), self.net.widths[i])

    def collector(self, env, frames_per_batch: int) -> Collector:
        """TorchRL's collector over ``env`` with the members' sampling policy; what its probe
        of the policy drew is undone."""
        sampling = self.learner.sampling_state()
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", category=DeprecationWarning)
            collector = Collector(
                env,
                self.learner.policy,
                frames_per_batch=frames_per_batch,
                total_frames=-1,
                auto_register_policy_transforms=False,
                track_traj_ids=False,
            )
        self.learner.load_sampling_state(sampling)
        return collector

    def learn(
        self,
        steps: TensorDictBase,
        truncation_as_terminal: bool,
        keep: torch.Tensor | None = None,
        learning: np.ndarray | None = None,
    ) -> StepArrays:
        """Learn from the time-major grouped ``steps`` ``[T, S * E]`` (GAE over each
        world's row, time last): the members ``learning`` (S,) bool (None: every member)
        update, the others' weights are left to the engine (finished). Their losses count in
        the running episodes. ``truncation_as_terminal`` is the Q-learners' (GAE reads the
        env's terminated flag); ``keep`` is refused (a curriculum serves one member)."""
        if keep is not None:
            raise ValueError("a batch of actor-critic simulations has no curriculum")
        batch = steps.transpose(0, 1)  # [S * E, T]: time last, as GAE reads it
        batch.set(EPSILON_KEY, torch.zeros(*batch.shape, 1))
        mask = None
        if learning is not None and not np.asarray(learning).all():
            mask = torch.from_numpy(np.asarray(learning, dtype=bool))
        losses = self.learner.update(batch, learning=mask)
        if not np.isfinite(losses).all():
            raise NonFiniteLoss("non-finite loss; the last good checkpoint is kept")
        if self.worlds > 1 and len(losses):  # each member's losses count in each of its worlds
            losses = np.repeat(losses, self.worlds, axis=1)
        self.episodes.add_losses(losses)
        return step_arrays(batch.transpose(0, 1))

    def state_dict(self) -> dict:
        """The learner (actor, critic, Adam, each member's generators) and the episodes."""
        return {"learner": self.learner.state_dict(), "episodes": self.episodes.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.learner.load_state_dict(state["learner"])
        self.episodes.load_state_dict(state["episodes"])

    def kept_state(self, old: dict, keep: list[int]) -> dict:
        """``old`` (:meth:`state_dict` of a larger batch) for its members ``keep``, shaped
        like these parts (built for those members): every ``[S, ...]`` weight and Adam
        moment cut to them, their generators, their worlds' episode slots."""
        index = torch.tensor(keep, dtype=torch.int64)
        learner, new = dict(old["learner"]), self.learner.state_dict()
        for net in ("actor", "critic"):
            shapes = {name: value.shape for name, value in new[net].items()}
            learner[net] = {name: fit(v, index, shapes[name]) for name, v in learner[net].items()}
        parameters = self.learner.optimiser.param_groups[0]["params"]
        learner["optimiser"] = kept_optimizer(learner["optimiser"], index, parameters)
        for key in ("generators", "samplers"):
            learner[key] = [learner[key][k] for k in keep]
        slots = kept_worlds(keep, self.worlds)
        episodes = {key: [values[i] for i in slots] for key, values in old["episodes"].items()}
        return {"learner": learner, "episodes": episodes}


__all__ = ["ActorCriticParts", "critic_state_width"]
