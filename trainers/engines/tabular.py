"""The thesis's preliminary agent: a Q-table over (position, collected set).

Same rewards, episodes and exploration schedule as the DQN agent (:mod:`trainers.schedule`,
a batch of one): fully random for the first ``buffer_size`` env steps (the DQN fills its
memory then), then epsilon from ``eps_init`` times ``eps_decay`` per episode down to
``eps_min``. The update is
``Q(s, a) += tabular_lr * (r + gamma * max Q(s') - Q(s, a))``, without the bootstrap at the
goal (and at the step limit with ``truncation_as_terminal``). It steps the world through the
compiled transition table, the same arrays the env's table backend uses. One robot only.
"""

from __future__ import annotations

import time

import numpy as np
import torch

import warehouse
from warehouse import N_ACTIONS
from warehouse.tables import compile_transitions

from ..config import ConfigError, TrainConfig
from ..evaluation import make_summary, run_greedy_episode
from ..runs.checkpoint import save_checkpoint
from ..runs.progress import Progress
from ..runs.rundir import RunDir
from ..runs.scalars import log_scalars
from ..schedule import ThesisSchedule

KIND = "tabular"


def greedy_table_actor(q: np.ndarray, table):
    """``act(world, obs) -> actions``: argmax of the Q-table at the world's current state."""

    def act(world: warehouse.WarehouseEnv, obs: np.ndarray) -> np.ndarray:
        state = world.state_arrays
        row, col = state.positions[0, 0]
        mask = int(((state.owner[0] != -1) * (1 << np.arange(state.owner.shape[1]))).sum())
        return np.array([int(q[table.state_index(row, col, mask)].argmax())])

    return act


def train(
    config: TrainConfig,
    run: RunDir,
    world: warehouse.WarehouseEnv,
    logger=None,
    resume: dict | None = None,
) -> dict:
    """Train the Q-table per ``config`` on ``world`` into ``run``; returns the summary."""
    if len(world.possible_agents) != 1:
        raise ConfigError("agent = tabular supports one robot; set n_robots = 1")
    table = compile_transitions(world.layout, world.rewards)
    q = np.zeros((table.n_states, N_ACTIONS))
    rng = np.random.default_rng(config.seed)
    schedule = ThesisSchedule(
        1, config.buffer_size, config.eps_init, config.eps_decay, config.eps_min
    )
    next_state, reward, terminal = (
        table.next_state,
        table.reward.astype(np.float64),
        table.terminated,
    )
    first, wall_before = 1, 0.0
    if resume is not None:
        q = resume["q_table"].numpy().copy()
        rng.bit_generator.state = resume["rng"]
        schedule.load_state_dict(resume["schedule"])
        first, wall_before = int(resume["episodes"]) + 1, float(resume["wall_s"])
    progress = Progress(config.episodes, enabled=not config.quiet, initial=first - 1)
    start = time.perf_counter()
    for episode in range(first, config.episodes + 1):
        s, total, sq_err, reached = table.start, 0.0, 0.0, False
        for step in range(1, config.max_steps + 1):
            epsilon = float(schedule.epsilon()[0])
            explore = rng.random() < epsilon
            a = int(rng.integers(N_ACTIONS)) if explore else int(q[s].argmax())
            schedule.record(1)
            s2, r = int(next_state[s, a]), reward[s, a]
            done = bool(terminal[s, a])
            stop = done or (config.truncation_as_terminal and step == config.max_steps)
            target = r if stop else r + config.gamma * q[s2].max()
            error = target - q[s, a]
            q[s, a] += config.tabular_lr * error
            sq_err += error * error
            total += r
            s = s2
            if done:
                reached = True
                break
        schedule.end_episodes(np.ones(1, dtype=bool))
        row = {
            "episode": episode,
            "return": total,
            "steps": step,
            "pieces": int(table.carrying[s]),
            "reached_goal": reached,
            "epsilon": epsilon,
            "mean_loss": sq_err / step,
            "env_steps": int(schedule.transitions[0]),
            "robot_blocks": 0,
            "wall_s": wall_before + time.perf_counter() - start,
        }
        run.log_episode(row)
        log_scalars(logger, row, int(schedule.transitions[0]))
        progress.update(row)
        if episode % config.checkpoint_every == 0 or episode == config.episodes:
            save_checkpoint(
                run.checkpoint_file,
                {
                    "agent": KIND,
                    "config": config.to_dict(),
                    "q_table": torch.from_numpy(q.copy()),
                    "rng": rng.bit_generator.state,
                    "schedule": schedule.state_dict(),
                    "episodes": episode,
                    "wall_s": wall_before + time.perf_counter() - start,
                },
            )
    progress.close()
    wall = wall_before + time.perf_counter() - start
    greedy = run_greedy_episode(world, greedy_table_actor(q, table))
    env_steps = int(schedule.transitions[0])
    return make_summary(
        config,
        world.layout,
        env_steps,
        wall,
        env_steps,
        None,
        greedy,
        q_table_shape=[table.n_states, N_ACTIONS],
    )
