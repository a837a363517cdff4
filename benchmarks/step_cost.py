"""Microseconds per PettingZoo step of one robot, random actions, resets included.

    python benchmarks/step_cost.py [--map complex_4] [--steps 200000] [--repeat 5]

Uses the public API only (``warehouse.parallel_env``, ``reset``, ``step``), so the same file
measures any checkout: ``PYTHONPATH=OTHER_CHECKOUT python benchmarks/step_cost.py``. Prints
the machine and the best of ``--repeat`` timed runs. Run two checkouts in turn, several times,
to compare them on a machine whose speed drifts.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from bench_env import machine

import warehouse


def step_cost(map_name: str, steps: int) -> float:
    env = warehouse.parallel_env(map=map_name, max_steps=10**9)
    actions = [{"robot_0": a} for a in np.random.default_rng(0).integers(0, 4, steps).tolist()]
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        env.step(a)
        if not env.agents:
            env.reset()
    return (time.perf_counter() - start) / steps * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="complex_4")
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    step_cost(args.map, 1000)  # warm the compiled tables
    best = min(step_cost(args.map, args.steps) for _ in range(args.repeat))
    print(f"machine: {machine()}; warehouse from {os.path.dirname(warehouse.__file__)}")
    print(f"{args.map}, one robot: {best:.2f} us per step (best of {args.repeat})")


if __name__ == "__main__":
    main()
