"""Training throughput of the TorchRL pipeline: one 500-episode simulation per map.

    python benchmarks/bench_train.py [--maps simple_3,complex_4] [--episodes 500]

For each map it trains the thesis agent (DQN, thesis hyperparameters, one update per env step)
and prints: the wall time of the simulation beside the thesis's, env steps per second over the
whole simulation, and over the part after the replay memory is full (every env step then
carries one update). Prints the machine it ran on.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_env import machine  # noqa: E402

THESIS_SECONDS = {"simple_1": 388, "simple_3": 538, "complex_2": 751, "complex_4": 917}


def steady_rate(metrics: Path, warmup: int) -> float | None:
    with open(metrics, newline="") as handle:
        rows = list(csv.DictReader(handle))
    after = [r for r in rows if int(r["env_steps"]) >= warmup]
    if len(after) < 2:
        return None
    first, last = after[0], after[-1]
    steps = int(last["env_steps"]) - int(first["env_steps"])
    seconds = float(last["wall_s"]) - float(first["wall_s"])
    return steps / seconds if seconds > 0 else None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", default="simple_3,complex_4")
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    from trainers import TrainConfig, train

    print(f"machine: {machine()}")
    print(
        f"{'map':10} {'episodes':>8} {'env steps':>9} {'wall s':>7} {'thesis s':>8} "
        f"{'steps/s':>8} {'steps/s with updates':>21} {'greedy':>24}"
    )
    for name in args.maps.split(","):
        with tempfile.TemporaryDirectory() as out:
            config = TrainConfig(
                map=name,
                episodes=args.episodes,
                seed=args.seed,
                out=str(Path(out) / "run"),
                quiet=True,
            )
            start = time.perf_counter()
            result = train(config)
            wall = time.perf_counter() - start
            s = result.summary
            steady = steady_rate(result.run_dir / "metrics.csv", config.buffer_size)
        steady_text = f"{steady:,.0f}" if steady else "n/a"
        print(
            f"{name:10} {s['episodes']:>8} {s['env_steps']:>9} {s['wall_time_s']:>7.1f} "
            f"{THESIS_SECONDS.get(name, float('nan')):>8} {s['env_steps_per_s']:>8,.0f} "
            f"{steady_text:>21} {s['greedy']['result']:>24}  (total {wall:.1f} s)"
        )


if __name__ == "__main__":
    main()
