"""Wall time of the full reproduction (Table 4.2: 8 experiments x 10 simulations x 500 episodes).

    python benchmarks/bench_reproduce.py [--experiments 1,...,8] [--seeds 10] [--episodes 500]

Runs ``warehouse reproduce`` into a temporary folder and prints, per experiment, when its last
simulation finished (elapsed since the start of its batch), the amortised time per simulation,
env steps, and the thesis's time per simulation; then the total wall time and the machine.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from trainers.runs.provenance import machine


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", default="1,2,3,4,5,6,7,8")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    from trainers.experiments.reproduce import reproduce
    from trainers.experiments.thesis import ReproduceOptions

    experiments = [int(x) for x in args.experiments.split(",")]
    print(f"machine: {machine()}")
    with tempfile.TemporaryDirectory() as out:
        options = ReproduceOptions(
            experiments, args.seeds, args.episodes, Path(out), jobs=args.jobs
        )
        start = time.perf_counter()
        results = reproduce(options, progress=lambda line: None)
        total = time.perf_counter() - start
        sims = {
            e: [json.loads(p.read_text()) for p in Path(out, "simulations").glob(f"exp{e}-*.json")]
            for e in experiments
        }
    print(
        f"{'exp':>3} {'map':10} {'vision':>6} {'done at s':>9} {'s / sim':>8} "
        f"{'env steps / sim':>15} {'thesis s / sim':>14}"
    )
    for x in results["experiments"]:
        done_at = max(s["wall_s"] for s in sims[x["id"]])
        thesis = x["thesis"]["time_s"]
        print(
            f"{x['id']:>3} {x['map']:10} {x['vision']:>6} {done_at:>9.1f} "
            f"{x['mean_time_per_simulation_s']:>8.2f} {x['mean_env_steps']:>15,.0f} "
            f"{thesis if thesis else '-':>14}"
        )
    n = len(experiments) * args.seeds
    print(
        f"total: {total:.1f} s for {n} simulations of {args.episodes} episodes "
        f"({args.jobs} processes)"
    )


if __name__ == "__main__":
    main()
