"""Random-action steps per second of the PettingZoo env, beside MiniGrid in the same run.

    python benchmarks/bench_env.py [--steps N]

Prints a table and the machine. The target (issue 2): at least 20 times MiniGrid's
``MiniGrid-Empty-5x5-v0`` rate for one robot on ``complex_4`` with vision.
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

import warehouse


def machine() -> str:
    """CPU, cores and versions, as one line."""
    from trainers.runs import machine as machine_facts  # stdlib only, no torch

    facts = machine_facts()
    return (
        f"{facts['cpu']}, {facts['cores']} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, warehouse {warehouse.__version__}"
    )


def warehouse_rate(map_name: str, n_robots: int, steps: int) -> float:
    env = warehouse.parallel_env(map=map_name, n_robots=n_robots, vision=3)
    names = env.possible_agents
    actions = np.random.default_rng(0).integers(0, 4, size=(steps, n_robots)).tolist()
    env.reset(seed=0)
    start = time.perf_counter()
    if n_robots == 1:
        for (a,) in actions:
            env.step({"robot_0": a})
            if not env.agents:
                env.reset()
    else:
        for row in actions:
            live = env.agents
            env.step({name: row[i] for i, name in enumerate(names) if name in live})
            if not env.agents:
                env.reset()
    return steps / (time.perf_counter() - start)


def minigrid_rate(steps: int) -> float | None:
    try:
        import gymnasium
        import minigrid  # noqa: F401  (registers the envs)
    except ImportError:
        return None
    env = gymnasium.make("MiniGrid-Empty-5x5-v0")
    actions = np.random.default_rng(0).integers(0, 3, size=steps).tolist()
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000, help="steps per single-robot row")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    mini = minigrid_rate(max(args.steps // 10, 1000))
    rows = []
    for map_name, size in (("simple_3", "5x5"), ("complex_4", "7x7")):
        for n in (1, 2, 4):
            steps = args.steps if n == 1 else max(args.steps // 10, 1000)
            rows.append((f"warehouse {map_name} ({size})", n, warehouse_rate(map_name, n, steps)))
    if mini is not None:
        rows.append(("MiniGrid-Empty-5x5-v0", 1, mini))
    print(f"{'env':34} {'robots':>6} {'steps/s':>12} {'x MiniGrid':>11}")
    for name, n, rate in rows:
        ratio = f"{rate / mini:10.1f}x" if mini else "       n/a"
        print(f"{name:34} {n:>6} {rate:>12,.0f} {ratio}")


if __name__ == "__main__":
    main()
