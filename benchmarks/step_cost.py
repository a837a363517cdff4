"""Microseconds per PettingZoo step of one robot or a fleet, random actions, resets included.

    python benchmarks/step_cost.py [--map complex_4] [--steps 200000] [--repeat 5]
    python benchmarks/step_cost.py --against OTHER_CHECKOUT [--rounds 10] [--steps 20000]

Uses the public API only (``warehouse.parallel_env``, ``reset``, ``step``), so the same file
measures any checkout: ``PYTHONPATH=OTHER_CHECKOUT python benchmarks/step_cost.py``. Prints
the machine and the best of ``--repeat`` timed runs. Run two checkouts in turn, several times,
to compare them on a machine whose speed drifts; ``--against`` does it in one process: it
imports OTHER_CHECKOUT's package beside this one (as ``warehouse_other``) and times the two in
turn, ``--rounds`` rounds of best-of-``--repeat`` runs of ``--steps`` steps each, so a drift of
the machine's speed (up to 2x within minutes here) hits both alike; it prints the best and
median times and the median of the per-round ratios.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import statistics
import sys
import time

import numpy as np
from bench_env import machine

import warehouse


def step_cost(map_name: str, steps: int, package=warehouse) -> float:
    """Microseconds per ``env.step`` on ``map_name`` (every robot a random action; a robot
    that has left gets none), resets included; ``package``: which checkout's warehouse."""
    env = package.parallel_env(map=map_name, max_steps=10**9)
    robots = env.possible_agents
    draws = np.random.default_rng(0).integers(0, 4, (steps, len(robots))).tolist()
    actions = [dict(zip(robots, row)) for row in draws]
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        if len(env.agents) < len(robots):
            a = {robot: a[robot] for robot in env.agents}
        env.step(a)
        if not env.agents:
            env.reset()
    return (time.perf_counter() - start) / steps * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="complex_4")
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--against", help="another checkout to time in turn with this one")
    parser.add_argument("--rounds", type=int, default=10)
    args = parser.parse_args()
    if args.against:
        compare(args)
        return
    step_cost(args.map, 1000)  # warm the compiled tables
    best = min(step_cost(args.map, args.steps) for _ in range(args.repeat))
    print(f"machine: {machine()}; warehouse from {os.path.dirname(warehouse.__file__)}")
    print(f"{args.map}, {robots(args.map)}: {best:.2f} us per step (best of {args.repeat})")


def robots(map_name: str) -> str:
    n = warehouse.load_map(map_name).n_robots
    return "one robot" if n == 1 else f"{n} robots"


def load_other(checkout: str):
    """The ``warehouse`` package of another checkout, imported beside this one under the name
    ``warehouse_other`` (its imports inside the package are relative)."""
    path = os.path.join(os.path.abspath(checkout), "warehouse", "__init__.py")
    spec = importlib.util.spec_from_file_location(
        "warehouse_other", path, submodule_search_locations=[os.path.dirname(path)]
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["warehouse_other"] = module
    spec.loader.exec_module(module)
    return module


def compare(args: argparse.Namespace) -> None:
    """This checkout and ``args.against`` in one process, in turn, chunk by chunk: each round
    times ``args.steps`` steps of each (best of ``args.repeat``), ``args.rounds`` rounds."""
    packages = {"this checkout": warehouse, args.against: load_other(args.against)}
    times: dict[str, list[float]] = {name: [] for name in packages}
    for package in packages.values():
        step_cost(args.map, 1000, package)  # warm the compiled tables
    for _ in range(args.rounds):
        for name, package in packages.items():
            best = min(step_cost(args.map, args.steps, package) for _ in range(args.repeat))
            times[name].append(best)
    names = list(packages)
    ratios = [a / b for a, b in zip(*times.values())]
    print(f"machine: {machine()}")
    rounds = f"{args.rounds} rounds in turn of best-of-{args.repeat} x {args.steps} steps"
    print(f"{args.map}, {robots(args.map)}, us per step; {rounds}")
    print("| checkout | best | median |")
    print("| --- | --- | --- |")
    for name, values in times.items():
        print(f"| {name} | {min(values):.2f} | {statistics.median(values):.2f} |")
    best = min(times[names[0]]) / min(times[names[1]])
    median = statistics.median(ratios)
    print(f"this checkout / {args.against}: best {best:.3f}, median of the rounds {median:.3f}")


if __name__ == "__main__":
    main()
