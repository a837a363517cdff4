"""Speed-up of a Ray sweep on this machine's cores against the same trials one after another.

    python benchmarks/bench_sweep.py [--grid examples/grids/small.toml] [--episodes 60]

Runs the grid twice into temporary folders, with a local Ray limited to 1 CPU (the trials run
one after another) and with every CPU, and prints both wall times, the speed-up and the machine.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from trainers.runs.provenance import machine

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grid", default=str(ROOT / "examples" / "grids" / "small.toml"))
    parser.add_argument("--episodes", type=int, default=60, help="episodes per trial (60)")
    parser.add_argument("--seeds", type=int, default=2)
    args = parser.parse_args()
    from trainers.experiments.sweep import load_grid, sweep

    grid = load_grid(args.grid)
    grid.fixed["episodes"] = args.episodes
    grid.seeds = args.seeds
    n = len(grid.trials(Path(".")))
    print(f"machine: {machine()}")
    rows = []
    for cpus in (1, os.cpu_count()):
        with tempfile.TemporaryDirectory(dir="/tmp") as out:
            start = time.perf_counter()
            sweep(grid, Path(out) / "s", cpus=cpus, progress=lambda line: None)
            rows.append((cpus, time.perf_counter() - start))
    print(f"{'CPUs':>4} {'trials':>6} {'wall s':>8}")
    for cpus, wall in rows:
        print(f"{cpus:>4} {n:>6} {wall:>8.1f}")
    print(
        f"speed-up: {rows[0][1] / rows[1][1]:.2f}x with {rows[1][0]} CPUs "
        "(wall times include starting Ray, about 3 s)"
    )


if __name__ == "__main__":
    main()
