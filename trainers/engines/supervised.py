"""The representation ceiling: a Q-network trained on the exact optimal action values.

``agent = "supervised"`` trains the networks the RL learners train (the MLP, or the CNN of
``network = "cnn"``) on what a perfect learner would have learnt: for each level drawn from the
layout source's training split (the same draws as a many-maps run of the same seed,
:class:`~trainers.engines.levels.LevelDraws`), value iteration at ``gamma`` over the level's
compiled table gives Q* of every state (:func:`warehouse.ceiling.optimal_action_values`, the
values behind :func:`warehouse.gamma_ceiling`), and the observation of every state the robot
can reach joins a replay memory of ``buffer_size`` samples with its Q*. The network regresses
Q* of every action (``supervised_loss = "values"``, over :data:`VALUE_SCALE`) or learns the
optimal action by cross-entropy (``"actions"``; ties to the lowest action, as greedy play
breaks them), one update of ``batch_size`` samples per ``update_every`` samples stored
(``updates_per_step`` each), from the first full minibatch on. What it then achieves on
held-out layouts is the most this network can generalise from these levels, whatever
reinforcement learning does.

An episode of the run is one level: before the level is learnt, the current network plays it
greedily (through the compiled table: the argmax of its values at every reachable state, one
forward pass), and that trial is the episode's row of ``metrics.csv`` (a zero-shot grade on a
level not yet learnt, unless the source repeats its levels); its loss is the mean loss of the
updates after it, its env steps the trial's. It runs in the one
training loop (:func:`~trainers.engines.worlds_loop.run_worlds`) and resumes exactly: the
checkpoint holds the network, Adam, the memory with its generator, the level stream and the
episode log.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from tensordict import TensorDict

import warehouse
from warehouse.ceiling import optimal_action_values
from warehouse.tables import compile_observations, compile_transitions

from ..config import TrainConfig
from ..keys import LAYOUT_SEED, NETWORK_SEED, REPLAY_SEED
from ..memory import make_memory
from ..network import policy_entries
from ..q_networks import make_q_network
from ..runs.checkpoint import run_entries
from ..runs.rundir import RunDir
from ..worlds import ManyMapsSpec
from .episode_log import StepArrays, WorldsLog, one_episode
from .levels import LevelDraws
from .many_maps import layouts_summary
from .worlds_loop import WorldsLearner, run_worlds

KIND = "supervised"
#: The "values" loss regresses Q* / VALUE_SCALE (a piece's reward, 100): values of order 1, as
#: a network's outputs start. The greedy policy (the argmax) and what the network can
#: represent (its linear output layer absorbs a scale) are the same as for Q* itself.
VALUE_SCALE = 100.0


@dataclass(frozen=True)
class LevelTargets:
    """One level's supervised data: its compiled table, the states the robot can reach
    (``states`` (R,) int64), their observations ``observation`` (R, D) float32 and their
    optimal action values ``q_star`` (R, A) float32 at the run's gamma."""

    table: warehouse.tables.Transitions
    states: np.ndarray
    observation: np.ndarray
    q_star: np.ndarray


def level_targets(
    layout: warehouse.Layout, observation: warehouse.ObservationConfig, gamma: float, collect: str
) -> LevelTargets:
    """The supervised data of ``layout`` (observed with ``observation``)."""
    table = compile_transitions(layout, warehouse.Rewards(), collect=collect)
    states = table.reachable()
    q = optimal_action_values(table, gamma)[states]
    obs = compile_observations(layout, observation)[states]
    return LevelTargets(table, states, np.ascontiguousarray(obs), q.astype(np.float32))


def best_actions(q_star: torch.Tensor) -> torch.Tensor:
    """(..., ) int64: the optimal action of each row of ``q_star`` (..., A), ties to the
    lowest (within the solver's tolerance, as :func:`warehouse.gamma_ceiling` plays)."""
    tolerance = warehouse.ceiling.TOLERANCE
    best = q_star >= q_star.max(dim=-1, keepdim=True).values - tolerance
    return best.to(torch.int64).argmax(dim=-1)


def trial(targets: LevelTargets, values: np.ndarray, max_steps: int) -> StepArrays:
    """The greedy episode of a network whose values at the level's reachable states are
    ``values`` (R, A), through the compiled table, as :class:`StepArrays` ``[T, 1]``."""
    table = targets.table
    action = np.zeros(table.n_states, dtype=np.int64)
    action[targets.states] = values.argmax(axis=1)
    state, rewards, carrying, reached = table.start, [], [], False
    for _ in range(max_steps):
        a = action[state]
        rewards.append(float(table.reward[state, a]))
        reached = bool(table.terminated[state, a])
        state = int(table.next_state[state, a])
        carrying.append(int(table.carrying[state]))
        if reached:
            break
    return one_episode(rewards, carrying, reached)


class SupervisedLearner:
    """The network, its Adam, the memory of (observation, Q*) samples and the level stream."""

    def __init__(self, config: TrainConfig) -> None:
        self.config = config
        spec = ManyMapsSpec.of(config)
        self.observation = spec.observation_config()
        source = spec.source()
        self.levels = LevelDraws(source, 1, config.episodes, config.seed + LAYOUT_SEED)
        actions = warehouse.N_ACTIONS + (config.collect == "action")
        self.width = int(self.observation.size(self.levels.layouts[0]))
        self.net = make_q_network(config, [self.width], [config.seed + NETWORK_SEED], actions)
        self.optimiser = torch.optim.Adam(self.net.parameters(), lr=config.lr)
        self.memory = make_memory(config.buffer_size, [config.seed + REPLAY_SEED])
        self.stored = 0  # samples stored so far (the update schedule counts them)
        self.updates = 0

    def next_level(self) -> tuple[StepArrays, LevelTargets]:
        """The next level's targets and the current network's greedy trial of it (``[T, 1]``)."""
        config = self.config
        layout = self.levels.layouts[int(self.levels.next(1)[0])]
        targets = level_targets(layout, self.observation, config.gamma, config.collect)
        with torch.no_grad():
            values = self.net.member(0)(torch.from_numpy(targets.observation))
        return trial(targets, values.numpy(), config.max_steps), targets

    def learn(self, targets: LevelTargets) -> list[float]:
        """Store the level's samples and run the updates now due; their losses."""
        config = self.config
        obs, q_star = torch.from_numpy(targets.observation), torch.from_numpy(targets.q_star)
        samples = TensorDict({"observation": obs, "q_star": q_star}, batch_size=[len(obs)])
        self.memory.extend(samples.unsqueeze(1))  # [N, 1]: the memory of one simulation
        before, self.stored = self.stored, self.stored + len(obs)
        start = max(before, config.batch_size - 1)  # from the first full minibatch on
        rounds = max(self.stored // config.update_every - start // config.update_every, 0)
        losses = [self._update() for _ in range(rounds * config.updates_per_step)]
        return losses

    def _update(self) -> float:
        batch = self.memory.sample(self.config.batch_size)  # [1, B]
        values = self.net(batch["observation"])  # [1, B, A]
        if self.config.supervised_loss == "values":
            loss = F.mse_loss(values, batch["q_star"] / VALUE_SCALE)
        else:
            loss = F.cross_entropy(values[0], best_actions(batch["q_star"][0]))
        self.optimiser.zero_grad()
        loss.backward()
        self.optimiser.step()
        self.updates += 1
        return loss.item()

    def finite(self) -> bool:
        return all(bool(torch.isfinite(p).all()) for p in self.net.parameters())

    def state_dict(self) -> dict:
        return {
            "network": self.net.state_dict(),
            "optimiser": self.optimiser.state_dict(),
            "memory": self.memory.state_dict(),
            "stored": self.stored,
            "updates": self.updates,
        }

    def load_state_dict(self, state: dict) -> None:
        self.net.load_state_dict(state["network"])
        self.optimiser.load_state_dict(state["optimiser"])
        self.memory.load_state_dict(state["memory"])
        self.stored, self.updates = int(state["stored"]), int(state["updates"])


class LevelBatches:
    """The supervised learner's levels as :func:`run_worlds` reads a collector: each batch is
    one level, tried by the current network (the batch) before it is learnt (``pending``,
    for the learner's ``learn``)."""

    def __init__(self, learner: SupervisedLearner) -> None:
        self.learner = learner
        self.pending: LevelTargets | None = None

    def __iter__(self):
        while True:
            steps, self.pending = self.learner.next_level()
            yield steps

    def shutdown(self) -> None:
        """Nothing to stop (a collector's method)."""


def train(
    config: TrainConfig,
    run: RunDir,
    world: warehouse.WarehouseEnv | None,
    logger=None,
    resume: dict | None = None,
) -> dict:
    """Train the supervised learner per ``config`` into ``run`` (continuing checkpoint
    ``resume`` if given); returns the summary, graded on validation layouts as every
    learner on a layout source is."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.set_num_threads(1)
    learner = SupervisedLearner(config)
    log = WorldsLog(1, 1, config.episodes)
    if resume is not None:
        learner.load_state_dict(resume["training"]["learner"])
        log.log.load_state_dict(resume["training"]["episodes"])
        learner.levels.load_state_dict(resume["worlds"]["levels"])
    batches = LevelBatches(learner)

    def learn(steps: StepArrays) -> StepArrays:
        losses = learner.learn(batches.pending)
        log.add_losses(losses)
        return steps

    def entries() -> dict:
        return run_entries(
            KIND, config, policy_entries(learner.net.member_state(0), learner.width),
            {"learner": learner.state_dict(), "episodes": log.log.state_dict()},
            {"levels": learner.levels.state_dict()},
        )  # fmt: skip

    parts = WorldsLearner(learn, entries, learner.finite, lambda: learner.updates)
    wall = run_worlds(config, run, batches, parts, log, logger, resume, epsilon=False)
    net = learner.net
    return layouts_summary(
        KIND, config, net.member(0), net.layers, learner.updates, log.env_steps, wall,
        learner.levels,
    )  # fmt: skip


__all__ = ["KIND", "LevelTargets", "best_actions", "level_targets", "train", "trial"]
