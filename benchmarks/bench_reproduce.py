"""Wall time of the full reproduction (Table 4.2: 8 experiments x 10 simulations x 500 episodes).

    python benchmarks/bench_reproduce.py [--experiments 1,...,8] [--seeds 10] [--episodes 500]
                                         [--preset thesis|strong] [--from DIR]

Runs ``warehouse reproduce`` (with ``--preset``'s settings) into a temporary folder, or reads
the finished reproduction in ``--from DIR`` (its machine and wall time as recorded), and
prints, per experiment, when its last simulation finished (elapsed since the start of its
batch), the amortised time per simulation, env steps, and the thesis's time per simulation;
then the total wall time and the machine.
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
    parser.add_argument("--preset", default="thesis", choices=("thesis", "strong"))
    parser.add_argument("--from", dest="source", help="a finished reproduction folder to read")
    args = parser.parse_args()
    if args.source:
        return report(Path(args.source))
    from trainers import TrainConfig
    from trainers.experiments.reproduce import reproduce
    from trainers.experiments.thesis import ReproduceOptions

    experiments = [int(x) for x in args.experiments.split(",")]
    print(f"machine: {machine()}")
    with tempfile.TemporaryDirectory() as out:
        options = ReproduceOptions(
            experiments,
            seeds=args.seeds,
            episodes=args.episodes,
            out=Path(out),
            jobs=args.jobs,
            agent=TrainConfig.preset(args.preset),
        )
        start = time.perf_counter()
        results = reproduce(options, progress=lambda line: None)
        total = time.perf_counter() - start
        table(results, Path(out))
    n = len(experiments) * args.seeds
    print(
        f"total: {total:.1f} s for {n} simulations of {args.episodes} episodes "
        f"({args.jobs} processes, {args.preset} preset)"
    )


def report(folder: Path) -> None:
    """The table of a finished reproduction, from its files."""
    results = json.loads((folder / "results.json").read_text())
    m = results["machine"]
    print(f"machine (recorded): {m['cpu']}, {m['cores']} cores; folder {folder}")
    table(results, folder)
    wall = results.get("wall_time_s")
    n = sum(x["simulations"] for x in results["experiments"])
    shown = "not recorded" if wall is None else f"{wall:.1f} s"
    print(f"total: {shown} for {n} simulations (recorded wall time)")


def table(results: dict, folder: Path) -> None:
    sims = {
        x["id"]: [
            json.loads(p.read_text()) for p in folder.glob(f"simulations/exp{x['id']}-*.json")
        ]
        for x in results["experiments"]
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


if __name__ == "__main__":
    main()
