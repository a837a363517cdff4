"""A team learner on held-out fleet layouts: optimal, at the team's gamma ceiling, delivered.

    python benchmarks/fleet_layouts.py RUN [--split test] [--count 20] [--max-moves 4000000]

Grades the run's greedy team on the first ``--count`` layouts of its source's ``--split`` (as
``warehouse evaluate RUN --layouts SOURCE --split SPLIT`` does: each layout against its team
optimum, in a world of the run's robots) and computes each layout's team gamma ceiling at the
run's gamma (``warehouse.gamma_ceiling``, the joint plan best for the discounted team return;
docs/RULES.md section 6.4). A greedy team is *at the ceiling* when its undiscounted team return
is at least the ceiling plan's (the fleets suite's rule), which an optimally performed team
always is; where the ceiling's search is refused (more than ``--max-moves`` joint moves in a
step) a team that is not optimal is counted as unknown. Prints one row per robot count and
the machine (docs/FLEETS.md, "Fleets on generated layouts").
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--split", default="test")
    parser.add_argument("--count", type=int, default=20)
    parser.add_argument("--max-moves", type=int, default=4_000_000)
    args = parser.parse_args()
    import warehouse
    from trainers.heldout import evaluate_layouts
    from trainers.kinds import run_layouts
    from trainers.runs.provenance import machine
    from warehouse.fleet_ceiling import fleet_gamma_ceiling

    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores")
    agent, layouts = run_layouts(args.run, args.split, args.count)
    config = agent.config
    source = warehouse.layout_source(config.layouts)
    started = time.perf_counter()
    report = evaluate_layouts(agent.network, config, layouts)
    rows: dict[int, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for layout, row in zip(layouts, report["layouts"]):
        tally = rows[layout.n_robots]
        tally["layouts"] += 1
        optimal = row["result"] == warehouse.TaskResult.OPTIMALLY.value
        tally["optimal"] += optimal
        tally["delivered"] += row["delivered"] == row["pieces"]
        try:
            ceiling = (
                fleet_gamma_ceiling(
                    layout, config.gamma, collect=config.collect, max_moves=args.max_moves
                ).total_return
                if layout.n_robots > 1
                else warehouse.gamma_ceiling(
                    layout, config.gamma, collect=config.collect
                ).total_return
            )
        except warehouse.SolverError:
            ceiling = None
        if ceiling is None and not optimal:
            tally["unknown"] += 1
        else:
            tally["at_ceiling"] += optimal or row["return"] >= ceiling - 1e-9
    took = time.perf_counter() - started
    print(
        f"{args.run}: {len(layouts)} {args.split} layouts of {source.spec}, gamma "
        f"{config.gamma}, graded in {took:.0f} s"
    )
    print("| robots | layouts | optimally performed | at the gamma ceiling | ceiling unknown "
          "| every piece delivered |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- |")
    total: dict[str, int] = defaultdict(int)
    for robots in sorted(rows):
        tally = rows[robots]
        for key, value in tally.items():
            total[key] += value
        print(_row(str(robots), tally))
    print(_row("all", total))


def _row(name: str, tally: dict[str, int]) -> str:
    n = tally["layouts"]
    return (
        f"| {name} | {n} | {tally['optimal']} ({tally['optimal'] / n:.0%}) | "
        f"{tally['at_ceiling']} ({tally['at_ceiling'] / n:.0%}) | {tally['unknown']} | "
        f"{tally['delivered']} ({tally['delivered'] / n:.0%}) |"
    )


if __name__ == "__main__":
    main()
