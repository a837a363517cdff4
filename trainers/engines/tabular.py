"""The thesis's preliminary agent: a Q-table over (position, collected set).

Same rewards and episodes as the DQN agent. With ``tabular_init = "zero"`` it also has the
DQN's exploration schedule (:mod:`trainers.schedule`, a batch of one): fully random for the
first ``buffer_size`` env steps (the DQN fills its memory then), then epsilon from
``eps_init`` times ``eps_decay`` per episode down to ``eps_min``; the default optimistic table
uses epsilon 0 from the first step (below). The update is
``Q(s, a) += tabular_lr * (r + gamma * max Q(s') - Q(s, a))``, without the bootstrap at the
goal (and at the step limit with ``truncation_as_terminal``). The table starts optimistic by
default (``tabular_init``): every entry above any return, so an action looks best until it
has been tried; the table then acts greedily (its optimism, not epsilon, explores: R-max's
idea), replays every transition seen after each episode until it settles, and reaches the
discount's ceiling (:func:`warehouse.gamma_ceiling`) where a zero start with the thesis's
epsilon schedule settles on part of the pieces, or never leaves the random phase on maps
whose goal lies next to the start. It steps the
world through the compiled transition table, the same arrays the env's table backend uses,
in the one training loop (:func:`~trainers.engines.worlds_loop.run_worlds`; its episodes
stand in for a collector's batches: :class:`TableEpisodes`). One robot only.
"""

from __future__ import annotations

import numpy as np
import torch

import warehouse
from warehouse.tables import compile_transitions

from ..config import ConfigError, TrainConfig
from ..evaluation import make_summary, run_greedy_episode
from ..runs.checkpoint import run_entries
from ..runs.rundir import RunDir
from ..schedule import ThesisSchedule
from .episode_log import StepArrays, WorldsLog, one_robot_steps
from .worlds_loop import WorldsLearner, run_worlds

KIND = "tabular"


def greedy_table_actor(q: np.ndarray, table):
    """``act(world, obs) -> actions``: argmax of the Q-table at the world's current state."""

    def act(world: warehouse.WarehouseEnv, obs: np.ndarray) -> np.ndarray:
        state = world.state_arrays
        row, col = state.positions[0, 0]
        mask = int(((state.owner[0] != -1) * (1 << np.arange(state.owner.shape[1]))).sum())
        return np.array([int(q[table.state_index(row, col, mask)].argmax())])

    return act


def initial_value(config: TrainConfig, world: warehouse.WarehouseEnv) -> float:
    """The Q-table's first entries: 0, or (``"optimistic"``, after R-max) what a robot would
    earn if every step paid a whole episode's best, ``(piece + delivery) * n_pieces / (1 -
    gamma)``: above any return, and still above one after the discount of a long walk, so
    the table goes to an untried action however far it lies before it settles."""
    if config.tabular_init == "zero":
        return 0.0
    rewards = world.rewards
    best = max(1.0, (rewards.piece + rewards.delivery) * world.layout.n_pieces)
    return best / (1.0 - config.gamma) if config.gamma < 1 else best * config.max_steps


#: Sweeps over the transitions seen, after each episode, at most (they stop once settled).
REPLAY_SWEEPS = 100


def replay(
    q: np.ndarray, tried: np.ndarray, table, config: TrainConfig, untried: float | None = None
) -> None:
    """Replay every transition seen so far until the table settles: the Q-learning update
    applied to all of them at once, up to ``REPLAY_SWEEPS`` times (the world is deterministic,
    so a seen transition is the world's own). Untried actions keep their optimistic value, so
    the greedy policy heads for what it has not tried; tried ones carry exact returns back
    to the start at once instead of one step per visit."""
    going_on = ~table.terminated  # the step limit is no state: only the goal ends a return
    reward = table.reward.astype(np.float64)
    for _ in range(REPLAY_SWEEPS if untried is None else table.n_states + 1):
        best = q.max(axis=1)[table.next_state]
        target = reward + config.gamma * np.where(going_on, best, 0.0)
        if untried is None:
            new = np.where(tried, q + config.tabular_lr * (target - q), q)
        else:  # the seen transitions alone, to the end: exact values of the known world
            new = np.where(tried, target, untried)
        finite = np.isfinite(new) & np.isfinite(q)
        settled = np.array_equal(np.isfinite(new), np.isfinite(q)) and (
            not finite.any() or np.abs(new[finite] - q[finite]).max() <= 1e-9
        )
        q[...] = new
        if settled:
            return


def greedy_values(q: np.ndarray, tried: np.ndarray | None, config: TrainConfig, table):
    """The table the greedy policy reads. Optimistic: the values of the transitions seen,
    settled with the untried actions left out (their optimism is what drives exploration,
    and a greedy episode does not learn, so it must not chase them); zero: ``q`` itself."""
    if config.tabular_init == "zero" or tried is None:
        return q
    known = np.where(tried, q, -np.inf)
    replay(known, tried, table, config, untried=-np.inf)
    return known


class TableEpisodes:
    """The Q-table's episodes over E worlds (``config.envs``) as
    :func:`~trainers.engines.worlds_loop.run_worlds` reads a collector: iterating steps the E
    worlds together through the compiled table, learning as they go (online Q-learning: each
    update is read by the next choice, world by world within a step, so acting and learning
    cannot be split into a batch and its update), and yields a batch as :class:`StepArrays`
    ``[T, E]`` with its summed squared TD error (``errors``, for the episodes' mean loss). A
    batch lasts until E episodes have ended in it (E = 1: one whole episode), and the
    optimistic table replays what it has seen after each batch. One schedule for the E
    worlds: their steps fill its warm-up, each ended episode decays epsilon. Its state is the
    table, ``tried``, the random stream, the schedule and, between batches, each world's
    table state and step count."""

    def __init__(self, config: TrainConfig, world: warehouse.WarehouseEnv) -> None:
        self.config = config
        self.table = table = compile_transitions(world.layout, world.rewards, collect=world.collect)
        self.q = np.full((table.n_states, table.n_actions), initial_value(config, world))
        self.tried = np.zeros((table.n_states, table.n_actions), dtype=bool)  # seen so far
        self.rng = np.random.default_rng(config.seed)
        self.schedule = ThesisSchedule(
            1, config.buffer_size, config.eps_init, config.eps_decay, config.eps_min,
            config.warmup_episodes,
        )  # fmt: skip
        self.errors = 0.0
        #: (E,) int64: each world's table state, and the steps of its episode so far.
        self.states = np.full(config.envs, table.start, dtype=np.int64)
        self.steps = np.zeros(config.envs, dtype=np.int64)

    def load(self, policy: dict, training: dict) -> None:
        self.q = policy["q_table"].numpy().copy()
        if policy.get("tried") is not None:
            self.tried = policy["tried"].numpy().copy()
        self.rng.bit_generator.state = training["rng"]
        self.schedule.load_state_dict(training["schedule"])

    def load_worlds(self, worlds: dict | None) -> None:
        """The worlds' states of a checkpoint (None: one world, between episodes)."""
        if worlds is not None:
            self.states = np.array(worlds["states"], dtype=np.int64)
            self.steps = np.array(worlds["steps"], dtype=np.int64)

    def entries(self) -> tuple[dict, dict, dict | None]:
        """The checkpoint's policy, training and worlds entries (E = 1: no worlds, a
        checkpoint falls between its episodes)."""
        policy = {"q_table": torch.from_numpy(self.q.copy()),
                  "tried": torch.from_numpy(self.tried.copy())}  # fmt: skip
        training = {"rng": self.rng.bit_generator.state, "schedule": self.schedule.state_dict()}
        worlds = None
        if len(self.states) > 1:
            worlds = {"states": self.states.tolist(), "steps": self.steps.tolist()}
        return policy, training, worlds

    def __iter__(self):
        while True:
            yield self.batch()

    def shutdown(self) -> None:
        """Nothing to stop (a collector's method)."""

    def batch(self) -> StepArrays:
        config, table, q, rng, schedule = self.config, self.table, self.q, self.rng, self.schedule
        optimistic = config.tabular_init == "optimistic"
        worlds = len(self.states)
        states, steps = self.states, self.steps
        rows: list[tuple] = []  # per step: reward, done, reached, carrying, epsilon (E,)
        self.errors, ended = 0.0, 0
        while ended < worlds:
            reward = np.zeros(worlds)
            done = np.zeros(worlds, dtype=bool)
            reached = np.zeros(worlds, dtype=bool)
            epsilon = np.zeros(worlds)
            for e in range(worlds):
                s = int(states[e])
                # the optimistic table explores by its optimism (greedy on untried actions);
                # the zero-started one by the thesis's epsilon schedule
                eps = 0.0 if optimistic else float(schedule.epsilon()[0])
                explore = rng.random() < eps
                a = int(rng.integers(table.n_actions)) if explore else int(q[s].argmax())
                schedule.record(1)
                s2, r = int(table.next_state[s, a]), float(table.reward[s, a])
                steps[e] += 1
                goal = bool(table.terminated[s, a])
                last = goal or steps[e] == config.max_steps
                stop = goal or (config.truncation_as_terminal and last)
                target = r if stop else r + config.gamma * q[s2].max()
                error = target - q[s, a]
                q[s, a] += config.tabular_lr * error
                self.tried[s, a] = True
                self.errors += error * error
                reward[e], epsilon[e], states[e] = r, eps, s2
                done[e], reached[e] = last, goal
            rows.append((reward, done, reached, table.carrying[states].copy(), epsilon))
            if done.any():
                ended += int(done.sum())
                schedule.end_episodes(np.array([done.sum()]))
                states[done], steps[done] = table.start, 0
        if optimistic:
            replay(q, self.tried, table, config)
        return one_robot_steps(*(np.stack(column) for column in zip(*rows)))


def train(
    config: TrainConfig,
    run: RunDir,
    world: warehouse.WarehouseEnv,
    logger=None,
    resume: dict | None = None,
) -> dict:
    """Train the Q-table per ``config`` on ``world`` into ``run``, continuing checkpoint
    ``resume`` if given, in the one training loop; returns the summary."""
    if len(world.possible_agents) != 1:
        raise ConfigError("agent = tabular supports one robot; set n_robots = 1")
    episodes = TableEpisodes(config, world)
    log = WorldsLog(config.envs, 1, config.episodes)
    if resume is not None:
        episodes.load(resume, resume["training"])
        episodes.load_worlds(resume.get("worlds"))
        if "episodes" in resume["training"]:  # the worlds' running episodes
            log.log.load_state_dict(resume["training"]["episodes"])
        else:  # one world, between episodes: its one count is the env steps so far
            log.log.env_steps[:] = episodes.schedule.transitions

    def learn(steps: StepArrays) -> StepArrays:
        # learned as it stepped: one update per world and step, T x E in the batch
        log.log.add_loss_sum(episodes.errors, steps.reward.size)
        return steps

    def entries() -> dict:
        policy, training, worlds = episodes.entries()
        if worlds is not None:
            training["episodes"] = log.log.state_dict()
        return run_entries(KIND, config, policy, training, worlds)

    def finite() -> bool:
        return bool(np.isfinite(episodes.q).all())

    def transitions() -> int:
        return int(episodes.schedule.transitions[0])

    learner = WorldsLearner(learn, entries, finite, transitions)
    wall = run_worlds(config, run, episodes, learner, log, logger, resume)
    table, q = episodes.table, episodes.q
    greedy = run_greedy_episode(
        world, greedy_table_actor(greedy_values(q, episodes.tried, config, table), table)
    )
    return make_summary(
        KIND,
        config,
        world.layout,
        transitions(),
        wall,
        transitions(),
        None,
        greedy,
        q_table_shape=[table.n_states, table.n_actions],
    )
