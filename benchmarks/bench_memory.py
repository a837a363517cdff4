"""Memory over a long training run: resident set size against env steps.

    python benchmarks/bench_memory.py [--steps 100000]

Trains the thesis agent (TorchRL pipeline) on ``complex_4`` for about ``--steps`` env steps
after the replay memory is full (one update per step, checkpoints every 50 episodes),
sampling the process's resident memory every half second, and prints RSS at regular env-step
marks. Flat after the warm-up means no leak.
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import threading
import time
from pathlib import Path

from trainers.runs.provenance import machine


def rss_mb() -> float:
    with open("/proc/self/status") as handle:
        for line in handle:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=100_000)
    parser.add_argument("--map", default="complex_4")
    args = parser.parse_args()
    from trainers import TrainConfig, train

    samples: list[tuple[float, float]] = []
    stop = threading.Event()

    def sample() -> None:
        start = time.perf_counter()
        while not stop.is_set():
            samples.append((time.perf_counter() - start, rss_mb()))
            time.sleep(0.5)

    print(f"machine: {machine()}")
    with tempfile.TemporaryDirectory() as out:
        # epsilon fixed at 1: episodes run to the 500-step limit, so the number of env steps
        # is known in advance; storing, sampling and updating work exactly as in a real run
        episodes = (10_000 + args.steps) // 300 + 1  # random episodes average under 500 steps
        config = TrainConfig(
            map=args.map,
            episodes=episodes,
            eps_init=1.0,
            eps_min=1.0,
            out=str(Path(out) / "r"),
            quiet=True,
            checkpoint_every=50,
        )
        thread = threading.Thread(target=sample, daemon=True)
        thread.start()
        train(config)
        stop.set()
        thread.join()
        with open(Path(out) / "r" / "metrics.csv", newline="") as handle:
            rows = [(float(r["wall_s"]), int(r["env_steps"])) for r in csv.DictReader(handle)]
    print(f"{'env steps':>10} {'RSS MB':>8}")
    marks = range(0, rows[-1][1] + 1, max(1, rows[-1][1] // 12))
    for mark in marks:
        wall = next((w for w, s in rows if s >= mark), rows[-1][0])
        rss = min(samples, key=lambda x: abs(x[0] - wall))[1]
        print(f"{mark:>10,} {rss:>8.1f}")
    after = [r for t, r in samples if t >= next(w for w, s in rows if s >= config.buffer_size)]
    print(
        f"after warm-up: min {min(after):.1f} MB, max {max(after):.1f} MB over "
        f"{rows[-1][1] - config.buffer_size:,} env steps"
    )


if __name__ == "__main__":
    main()
