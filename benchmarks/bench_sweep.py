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
    startup = ray_startup_seconds()
    print(
        f"speed-up: {rows[0][1] / rows[1][1]:.2f}x with {rows[1][0]} CPUs "
        f"(wall times include starting Ray in a fresh interpreter: {startup:.1f} s measured "
        "here, import and ray.init to shutdown)"
    )


def ray_startup_seconds() -> float:
    """Seconds a fresh interpreter takes to import Ray, start a local cluster and stop it."""
    import subprocess
    import sys

    code = (
        "import time; t = time.perf_counter(); import ray; "
        "ray.init(num_cpus=1, include_dashboard=False, _node_ip_address='127.0.0.1', "
        "log_to_driver=False, configure_logging=False); ray.shutdown(); "
        "print(time.perf_counter() - t)"
    )
    env = {**os.environ, "RAY_AUTH_MODE": os.environ.get("RAY_AUTH_MODE", "disabled")}
    with tempfile.TemporaryDirectory(dir="/tmp") as temp:
        done = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, cwd=temp, env=env
        )
    return float(done.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
