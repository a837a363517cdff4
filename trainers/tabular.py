"""The thesis's preliminary agent: a Q-table over (position, collected set).

Same rewards, epsilon schedule and episodes as the DQN agent. The exploration phases are the
same too: fully random for the first ``buffer_size`` env steps (the DQN fills its memory then),
then epsilon from ``eps_init`` times ``eps_decay`` per episode down to ``eps_min``. The update is
``Q(s, a) += tabular_lr * (r + gamma * max Q(s') - Q(s, a))``, without the bootstrap at the
goal (and at the step limit with ``truncation_as_terminal``). It steps the world through the
compiled transition table, the same arrays the env's table backend uses. One robot only.
"""

from __future__ import annotations

import time

import numpy as np
import torch

import warehouse
from warehouse.tables import compile_transitions

from .checkpoint import save_checkpoint
from .config import ConfigError, TrainConfig
from .evaluation import run_greedy_episode
from .factories import make_world
from .progress import Progress
from .runs import RunDir


def greedy_table_actor(q: np.ndarray, table):
    """``act(world, obs) -> actions``: argmax of the Q-table at the world's current state."""

    def act(world: warehouse.WarehouseEnv, obs: np.ndarray) -> np.ndarray:
        state = world.state_arrays
        row, col = state.positions[0, 0]
        mask = int(((state.owner[0] != -1) * (1 << np.arange(state.owner.shape[1]))).sum())
        return np.array([int(q[table.state_index(row, col, mask)].argmax())])

    return act


def train_tabular(
    config: TrainConfig, run: RunDir, logger=None, resume: dict | None = None
) -> dict:
    world = make_world(config)
    if len(world.possible_agents) != 1:
        raise ConfigError("agent = tabular supports one robot; set n_robots = 1")
    table = compile_transitions(world.layout, world.rewards)
    q = np.zeros((table.n_states, 4))
    rng = np.random.default_rng(config.seed)
    next_state, reward, terminal = (
        table.next_state,
        table.reward.astype(np.float64),
        table.terminated,
    )
    eps, env_steps, first, wall_before = config.eps_init, 0, 1, 0.0
    if resume is not None:
        q = resume["q_table"].numpy().copy()
        rng.bit_generator.state = resume["rng"]
        eps, env_steps = float(resume["eps"]), int(resume["env_steps"])
        first, wall_before = int(resume["episodes"]) + 1, float(resume["wall_s"])
    progress = Progress(config.episodes, enabled=not config.quiet, initial=first - 1)
    start = time.perf_counter()
    for episode in range(first, config.episodes + 1):
        s, total, sq_err, reached = table.start, 0.0, 0.0, False
        for step in range(1, config.max_steps + 1):
            exploring = env_steps < config.buffer_size
            epsilon = 1.0 if exploring else eps
            a = int(rng.integers(4)) if rng.random() < epsilon else int(q[s].argmax())
            s2, r = int(next_state[s, a]), reward[s, a]
            done = bool(terminal[s, a])
            stop = done or (config.truncation_as_terminal and step == config.max_steps)
            target = r if stop else r + config.gamma * q[s2].max()
            error = target - q[s, a]
            q[s, a] += config.tabular_lr * error
            sq_err += error * error
            total += r
            env_steps += 1
            s = s2
            if done:
                reached = True
                break
        row = {
            "episode": episode,
            "return": total,
            "steps": step,
            "pieces": int(table.carrying[s]),
            "reached_goal": reached,
            "epsilon": epsilon,
            "mean_loss": sq_err / step,
            "env_steps": env_steps,
            "wall_s": wall_before + time.perf_counter() - start,
        }
        run.log_episode(row)
        if logger is not None:
            logger.log_scalar("return", float(total), step=episode)
        progress.update(row)
        if env_steps >= config.buffer_size:
            eps = max(config.eps_min, eps * config.eps_decay)
        if episode % config.checkpoint_every == 0 or episode == config.episodes:
            save_checkpoint(
                run.checkpoint_file,
                {
                    "agent": "tabular",
                    "config": config.to_dict(),
                    "q_table": torch.from_numpy(q.copy()),
                    "rng": rng.bit_generator.state,
                    "eps": eps,
                    "episodes": episode,
                    "env_steps": env_steps,
                    "wall_s": wall_before + time.perf_counter() - start,
                },
            )
    progress.close()
    wall = wall_before + time.perf_counter() - start
    greedy = run_greedy_episode(make_world(config), greedy_table_actor(q, table))
    optimum = warehouse.solve(world.layout)
    return {
        "map": config.map,
        "agent": "tabular",
        "vision": config.vision,
        "episodes": config.episodes,
        "seed": config.seed,
        "env_steps": env_steps,
        "updates": env_steps,
        "wall_time_s": round(wall, 3),
        "env_steps_per_s": round(env_steps / wall, 1) if wall > 0 else None,
        "network_layers": None,
        "q_table_shape": [table.n_states, 4],
        "greedy": greedy.as_dict(),
        "optimal": {
            "return": optimum.total_return,
            "steps": optimum.steps,
            "min_steps_all_pieces": optimum.min_steps,
        },
    }
