"""Training speed of the PettingZoo path, a per-step breakdown, and a plain PyTorch loop.

    python benchmarks/bench_train.py [--map complex_4] [--episodes 60] [--repeat 2000]

1. The real pipeline (``warehouse train``: PettingZoo env -> TorchRL's PettingZooWrapper ->
   Collector -> replay buffer -> DQNLoss -> Adam, one update per env step), steady state: env
   steps per second once the replay memory is full, from the run's ``metrics.csv``; also the
   batched engine on the same config.
2. A per-step breakdown of that pipeline, each component timed alone over ``--repeat`` calls:
   env, wrapper (less the env), policy, collector (less wrapper and policy), storing,
   sampling, loss forward, backward, optimiser (and target update).
3. A plain PyTorch loop of the same algorithm on the same env (table lookups, a tensor ring
   buffer, the TD target in five lines, Adam), for comparison.

Prints the machine, torch and TorchRL versions. Thread count 1 (docs/PERFORMANCE.md).
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from trainers.runs.provenance import machine, versions


def steady_rate(metrics: Path, warmup: int) -> float | None:
    """Env steps per second over the episodes that start with the memory full."""
    with open(metrics, newline="") as handle:
        rows = list(csv.DictReader(handle))
    after = [r for r in rows if int(r["env_steps"]) >= warmup]
    if len(after) < 2:
        return None
    first, last = after[0], after[-1]
    steps = int(last["env_steps"]) - int(first["env_steps"])
    seconds = float(last["wall_s"]) - float(first["wall_s"])
    return steps / seconds if seconds > 0 else None


def pipeline(map_name: str, episodes: int, engine: str) -> tuple[float | None, dict]:
    from trainers import TrainConfig, train

    with tempfile.TemporaryDirectory() as out:
        config = TrainConfig(
            map=map_name, episodes=episodes, engine=engine, out=f"{out}/run", quiet=True
        )
        result = train(config)
        return steady_rate(result.run_dir / "metrics.csv", config.buffer_size), result.summary


def _time(fn, repeat: int) -> float:
    """Seconds per call of ``fn`` (best of three rounds)."""
    best = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - start) / repeat)
    return best


def breakdown(map_name: str, repeat: int) -> list[tuple[str, float]]:
    """Microseconds per env step of each component of the PettingZoo path."""
    from trainers import TrainConfig
    from trainers.engines import pettingzoo as pettingzoo_engine
    from trainers.engines.rows import team_rows
    from trainers.worlds import make_world

    config = TrainConfig(map=map_name, buffer_size=2000)
    world = make_world(config)
    env, parts = pettingzoo_engine.build(config, world)
    td = env.reset()
    # the env alone (one robot, table path)
    world.reset()
    actions = np.random.default_rng(0).integers(0, 4, size=repeat * 3 + 10).tolist()
    it = iter(actions)

    def env_step():
        if not world.agents:
            world.reset()
        world.step({"robot_0": next(it)})

    t_env = _time(env_step, repeat)
    state = {"td": env.reset()}

    def wrapper_step():
        td = state["td"]
        td.set(("robot", "action"), torch.randint(4, (1,)))
        out = env.step(td)["next"]
        state["td"] = env.reset() if bool(out["done"]) else out

    t_wrapper = _time(wrapper_step, repeat) - t_env
    action_td = env.reset().set(("robot", "action"), torch.zeros(1, dtype=torch.int64))

    def lean_step():  # our _step alone (the env reset outside it when an episode ends)
        if not world.agents:
            world.reset()
        env._step(action_td)

    t_lean = _time(lean_step, repeat) - t_env
    td = env.reset()
    t_policy = _time(lambda: parts.policy(td.clone()), repeat)
    collector = parts.collector(env, 10)
    batches = iter(collector)
    next(batches)
    t_collect = _time(lambda: next(batches), max(1, repeat // 10)) / 10
    t_collector = t_collect - t_env - t_wrapper - t_policy
    batch = next(batches)
    keys = parts.learner.row_keys

    def rows(batch):  # [T] -> one team row of n = 1 per env step, as the engine stores it
        return team_rows(batch.unsqueeze(1), False, keys)

    stored = rows(batch)
    added = torch.ones(len(batch), dtype=torch.int64)  # one row per env step (one robot)
    for _ in range(config.buffer_size // 10 + 1):
        parts.memory.extend(rows(next(batches)))
    collector.shutdown()
    t_store = _time(lambda: parts.memory.extend(stored.clone()), max(1, repeat // 10)) / 10
    t_due = _time(lambda: parts.learner.updates_due(len(parts.memory), added), repeat) / 10
    learner = parts.learner
    t_sample = _time(lambda: parts.memory.sample(config.batch_size), repeat)
    minibatch = parts.memory.sample(config.batch_size).split(config.batch_size, dim=1)[0]

    def loss_forward():
        return learner.loss(minibatch)["loss"].reshape(1, -1).mean(dim=1)

    t_loss = _time(loss_forward, repeat)

    def backward():
        learner.optimizer.zero_grad(set_to_none=True)
        loss_forward().sum().backward()

    t_backward = _time(backward, repeat) - t_loss

    def optimiser():
        learner.optimizer.step()
        if learner.target_updater is not None:
            learner.target_updater.step()

    backward()
    t_optim = _time(optimiser, repeat)
    rows = [
        ("env (PettingZoo, table path)", t_env),
        ("wrapper: our lean _step (less env)", t_lean),
        ("wrapper: TorchRL's EnvBase.step around it", t_wrapper - t_lean),
        ("policy (Q-network, argmax, epsilon)", t_policy),
        ("collector (less env, wrapper, policy)", t_collector),
        ("storing transitions (per step)", t_store + t_due),
        ("sampling a minibatch of 100", t_sample),
        ("DQNLoss forward", t_loss),
        ("backward", t_backward),
        ("Adam step", t_optim),
    ]
    return [(name, seconds * 1e6) for name, seconds in rows]


def plain_loop(map_name: str, steps: int, warmup: int = 10_000) -> float:
    """Env steps per second of a plain PyTorch DQN (thesis settings) after ``warmup``."""
    import warehouse
    from warehouse.tables import compile_observations, compile_transitions

    world = warehouse.parallel_env(map=map_name)
    table = compile_transitions(world.layout)
    obs_table = torch.from_numpy(compile_observations(world.layout, world.obs_config).copy())
    nxt, rew, term = (torch.from_numpy(a.copy()) for a in (table.next_state, table.reward,
                                                            table.terminated))  # fmt: skip
    width = obs_table.shape[1]
    torch.manual_seed(0)
    net = torch.nn.Sequential(
        torch.nn.Linear(width, 50), torch.nn.Sigmoid(), torch.nn.Linear(50, 4)
    )
    optimiser = torch.optim.Adam(net.parameters(), lr=0.005)
    capacity = 10_000
    s_buf = torch.zeros(capacity, dtype=torch.int64)
    a_buf = torch.zeros(capacity, dtype=torch.int64)
    size = cursor = 0
    s, t, eps = table.start, 0, 1.0
    rng = np.random.default_rng(0)
    start = None
    for step in range(warmup + steps):
        if step == warmup:
            start = time.perf_counter()
        if rng.random() < eps or size < capacity:
            a = int(rng.integers(4))
        else:
            with torch.no_grad():
                a = int(net(obs_table[s]).argmax())
        s_buf[cursor], a_buf[cursor] = s, a
        cursor, size = (cursor + 1) % capacity, min(size + 1, capacity)
        done = bool(term[s, a])
        s, t = int(nxt[s, a]), t + 1
        if done or t >= 500:
            s, t, eps = table.start, 0, max(0.2, eps * 0.995) if size >= capacity else eps
        if size >= capacity:
            idx = torch.randint(size, (100,))
            si, ai = s_buf[idx], a_buf[idx]
            s2, r, d = nxt[si, ai], rew[si, ai], term[si, ai]
            with torch.no_grad():
                y = r + 0.95 * (~d) * net(obs_table[s2]).max(-1).values
            q = net(obs_table[si]).gather(1, ai[:, None]).squeeze(1)
            loss = ((y - q) ** 2).mean()
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()
    return steps / (time.perf_counter() - start)


def start_measuring() -> None:
    """One compute thread (docs/PERFORMANCE.md); print the machine and the versions."""
    torch.set_num_threads(1)
    v = versions()
    print(f"machine: {machine()}")
    print(f"torch {v['torch']}, torchrl {v['torchrl']}, tensordict {v['tensordict']}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="complex_4")
    parser.add_argument("--episodes", type=int, default=60)
    parser.add_argument("--repeat", type=int, default=2000)
    parser.add_argument("--plain-steps", type=int, default=20_000)
    args = parser.parse_args()
    start_measuring()
    print(f"\n1. {args.map}, thesis settings, {args.episodes} episodes, one update per env step")
    print(f"{'engine':12} {'steady env steps/s':>19} {'whole run steps/s':>18} {'env steps':>10}")
    for engine in ("pettingzoo", "batched"):
        steady, summary = pipeline(args.map, args.episodes, engine)
        steady_text = f"{steady:,.0f}" if steady else "n/a"
        print(
            f"{engine:12} {steady_text:>19} {summary['env_steps_per_s']:>18,.0f} "
            f"{summary['env_steps']:>10}"
        )
    print("\n2. per env step, PettingZoo path, each component alone (us)")
    rows = breakdown(args.map, args.repeat)
    for name, us in rows:
        print(f"  {name:40} {us:8.1f}")
    total = sum(us for _, us in rows)
    torchrl = sum(us for name, us in rows if "TorchRL" in name or name.split()[0] in (
        "collector", "DQNLoss", "sampling"))  # fmt: skip
    ours = sum(us for name, us in rows if name.startswith(("wrapper: our", "policy", "storing")))
    print(f"  {'sum':40} {total:8.1f}  (= {1e6 / total:,.0f} env steps/s)")
    print(f"  {'of which TorchRL (EnvBase, collector, sampling, DQNLoss)':40} {torchrl:8.1f}")
    print(f"  {'of which ours (lean step, policy, storing)':40} {ours:8.1f}")
    plain = plain_loop(args.map, args.plain_steps)
    print(f"\n3. plain PyTorch loop, same algorithm and env: {plain:,.0f} env steps/s")


if __name__ == "__main__":
    main()
