"""Why the fleets suite sees 5x5: the 2-robot fleet maps with 3x3 and 5x5 vision, side by side.

    python benchmarks/fleet_vision.py [--seeds 10] [--episodes 500] [--jobs 2] [--visions 3,5]
                                      [--preset thesis]

Trains, for each 2-robot bundled fleet map and each learner named below, ``--seeds``
simulations as one batch (with the agent settings of ``--preset``: the thesis's by default,
which the fleets suite used when this comparison was made; ``--preset fleets`` for the
suite's settings now) once with 3x3 and once with 5x5 vision, and prints the machine
and a table: how many simulations end optimally performed, and how many greedy episodes end
with both robots refusing each other until the step limit (a deadlock: greedy robots that aim
at the same cell, seeing the same thing every step, aim at it again).
"""

from __future__ import annotations

import argparse
import multiprocessing
import time

COMBINATIONS = [("fleet_corridor", "dqn"), ("fleet_corridor", "vdn"), ("fleet_split", "dqn")]


def run(args: tuple[str, str, int, int, int, str]) -> tuple[str, str, int, int, int, int, float]:
    map_name, agent, vision, seeds, episodes, preset = args
    import logging
    import warnings

    warnings.filterwarnings("ignore")
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    from trainers import TrainConfig
    from trainers.engines.batched import SimulationSpec, train_simulations
    from trainers.worlds import WorldSpec

    config = TrainConfig.preset(preset, agent=agent, episodes=episodes, quiet=True)
    specs = [SimulationSpec(WorldSpec(map_name, vision), seed) for seed in range(seeds)]
    start = time.perf_counter()
    results = train_simulations(specs, config)
    optimal = sum(r.greedy["result"] == "optimally performed" for r in results)
    deadlocked = sum(r.greedy["steps"] == config.max_steps for r in results)
    return map_name, agent, vision, len(results), optimal, deadlocked, time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--visions", default="3,5", help="comma-separated window sizes")
    parser.add_argument("--preset", default="thesis", help="agent settings (thesis, fleets)")
    args = parser.parse_args()
    from trainers.runs.provenance import machine

    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores; settings: the {args.preset} preset")
    visions = [int(v) for v in args.visions.split(",")]
    work = [
        (mp, a, v, args.seeds, args.episodes, args.preset)
        for mp, a in COMBINATIONS
        for v in visions
    ]
    with multiprocessing.get_context("spawn").Pool(args.jobs) as pool:
        rows = pool.map(run, work)
    print(f"{'map':16} {'learner':8} {'vision':>6} {'optimal':>9} {'deadlocked':>11} {'s':>7}")
    for map_name, agent, vision, n, optimal, deadlocked, wall in rows:
        print(
            f"{map_name:16} {agent:8} {vision:>4}x{vision} {optimal:>4} of {n:<2} "
            f"{deadlocked:>6} of {n:<2} {wall:>7.0f}"
        )


if __name__ == "__main__":
    main()
