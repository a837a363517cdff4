"""Wall time of a full reproduction (Table 4.2: 8 experiments x 10 simulations x 500
episodes; or the fleets suite: 12 experiments).

    python benchmarks/bench_reproduce.py [--suite thesis|fleets] [--experiments 1,...,8]
                                         [--seeds 10] [--episodes 500]
                                         [--preset thesis|strong|fleets] [--from DIR]

Runs ``warehouse reproduce`` (with ``--preset``'s settings; the fleets suite: the fleets
preset unless given) into a temporary folder, or reads the finished reproduction in ``--from
DIR`` (its machine and wall time as recorded), and prints, per experiment, when its last
simulation finished (elapsed since the start of its batch: a batch's time), the amortised
time per simulation, env steps (mean and, for a batch that steps until its slowest member is
done, the largest), and the thesis's time per simulation; then the total wall time and the
machine.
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
    parser.add_argument("--suite", default="thesis", choices=("thesis", "fleets"))
    parser.add_argument("--experiments", help="ids (default: the whole suite)")
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=500)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--preset", choices=("thesis", "strong", "fleets"))
    parser.add_argument("--from", dest="source", help="a finished reproduction folder to read")
    args = parser.parse_args()
    if args.source:
        return report(Path(args.source))
    from trainers import TrainConfig
    from trainers.experiments.reproduce import reproduce
    from trainers.experiments.thesis import ReproduceOptions, suite
    from trainers.presets import SUITE_PRESETS

    preset = args.preset or SUITE_PRESETS.get(args.suite, "thesis")
    if args.experiments:
        experiments = [int(x) for x in args.experiments.split(",")]
    else:
        experiments = list(suite(args.suite))
    print(f"machine: {machine()}")
    with tempfile.TemporaryDirectory() as out:
        options = ReproduceOptions(
            experiments,
            suite=args.suite,
            seeds=args.seeds,
            episodes=args.episodes,
            out=Path(out),
            jobs=args.jobs,
            agent=TrainConfig.preset(preset),
        )
        start = time.perf_counter()
        results = reproduce(options, progress=lambda line: None)
        total = time.perf_counter() - start
        table(results, Path(out))
    n = len(experiments) * args.seeds
    print(
        f"total: {total:.1f} s for {n} simulations of {args.episodes} episodes "
        f"({args.jobs} processes, {preset} preset)"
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
        f"{'exp':>3} {'map':15} {'learner':7} {'vision':>6} {'done at s':>9} {'s / sim':>8} "
        f"{'env steps / sim':>15} {'most env steps':>14} {'thesis s / sim':>14}"
    )
    for x in results["experiments"]:
        done_at = max(s["wall_s"] for s in sims[x["id"]])
        most = max(s["env_steps"] for s in sims[x["id"]])
        thesis = x["thesis"]["time_s"]
        print(
            f"{x['id']:>3} {x['map']:15} {x.get('agent', 'dqn'):7} {x['vision']:>6} "
            f"{done_at:>9.1f} {x['mean_time_per_simulation_s']:>8.2f} "
            f"{x['mean_env_steps']:>15,.0f} {most:>14,} {thesis if thesis else '-':>14}"
        )


if __name__ == "__main__":
    main()
