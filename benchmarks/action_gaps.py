"""How hard each discount makes the greedy choice: the smallest action gap on optimal routes.

    python benchmarks/action_gaps.py [--maps simple_1,simple_3,complex_2,complex_4]
                                     [--gammas 0.95,0.97,0.98,0.99]
    python benchmarks/action_gaps.py --layouts generated:5-7x5-7:p1-4:w0.2 [--count 100]
                                     [--split validation] [--max-steps 80] [--gammas ...]

For each map and gamma, value iteration over the compiled table (``warehouse.ceiling``) gives
the optimal discounted action values Q. Over every state on some gamma-optimal route from the
start (every tied best action followed), the gap is the best value minus the best value of an
action that is not optimal there. The table prints the smallest gap, absolute and as a
percentage of the start state's value: a network must resolve differences that small to act
optimally, and they shrink as gamma grows (docs/SCIENCE.md, "The discount").

With ``--layouts`` (a generator spec or map names, as ``warehouse train --layouts``) the table
has one row per gamma over ``--count`` layouts of the source's ``--split`` instead: the share
of layouts whose gamma-optimal policy is itself optimally performed (``warehouse.ceiling``:
the most a learner of that discount can reach) and the median and 10th percentile of the
smallest gap as a percentage of the start value (docs/GENERALISATION.md).
"""

from __future__ import annotations

import argparse

import numpy as np

TIE = 1e-6


def smallest_gap(table, q: np.ndarray) -> float:
    """The smallest (best - best non-optimal) over the states on gamma-optimal routes."""
    front, seen, gaps = [table.start], {table.start}, []
    while front:
        state = front.pop()
        best = q[state].max()
        tied = np.flatnonzero(q[state] >= best - TIE)
        rest = q[state][q[state] < best - TIE]
        if rest.size:
            gaps.append(best - rest.max())
        for action in tied:
            if not table.terminated[state, action]:
                nxt = int(table.next_state[state, action])
                if nxt not in seen:
                    seen.add(nxt)
                    front.append(nxt)
    return float(min(gaps)) if gaps else float("inf")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", default="simple_1,simple_3,complex_2,complex_4")
    parser.add_argument("--gammas", default="0.95,0.97,0.98,0.99")
    parser.add_argument("--layouts", default=None, help="a layout source: one row per gamma")
    parser.add_argument("--split", default="validation")
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--max-steps", type=int, default=80)
    args = parser.parse_args()
    if args.layouts is not None:
        return over_layouts(args)
    import warehouse
    from trainers.runs.provenance import machine
    from warehouse.ceiling import optimal_action_values
    from warehouse.tables import compile_transitions

    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores")
    gammas = [float(g) for g in args.gammas.split(",")]
    print("| map | " + " | ".join(f"gamma {g:g}" for g in gammas) + " |")
    print("|" + " --- |" * (len(gammas) + 1))
    for name in args.maps.split(","):
        table = compile_transitions(warehouse.load_map(name))
        cells = []
        for gamma in gammas:
            q = optimal_action_values(table, gamma)
            gap = smallest_gap(table, q)
            cells.append(f"{gap:.2f} ({100 * gap / q[table.start].max():.1f}%)")
        print(f"| {name} | " + " | ".join(cells) + " |")


def over_layouts(args) -> None:
    """One row per gamma over ``args.count`` layouts of ``args.layouts``' ``args.split``."""
    import warehouse
    from trainers.heldout import heldout_layouts
    from trainers.runs.provenance import machine
    from warehouse.ceiling import gamma_ceiling, optimal_action_values
    from warehouse.tables import compile_transitions

    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores")
    source = warehouse.layout_source(args.layouts)
    layouts = heldout_layouts(source, args.split, args.count)
    tables = [compile_transitions(layout) for layout in layouts]
    print(f"{len(layouts)} {args.split} layouts of {source.spec}, step limit {args.max_steps}")
    pieces = np.mean([layout.n_pieces for layout in layouts])
    fewest = np.mean([warehouse.solve(layout).steps for layout in layouts])
    print(f"on average {pieces:.2f} pieces and an optimum of {fewest:.1f} steps")
    print("| gamma | ceiling optimally performed | smallest gap, median | 10th percentile |")
    print("| --- | --- | --- | --- |")
    for gamma in (float(g) for g in args.gammas.split(",")):
        optimal, gaps = 0, []
        for layout, table in zip(layouts, tables):
            ceiling = gamma_ceiling(layout, gamma, max_steps=args.max_steps)
            optimal += ceiling.result == warehouse.TaskResult.OPTIMALLY
            q = optimal_action_values(table, gamma)
            gaps.append(100 * smallest_gap(table, q) / q[table.start].max())
        median, low = np.percentile(gaps, 50), np.percentile(gaps, 10)
        print(f"| {gamma:g} | {100 * optimal / len(layouts):.0f}% | {median:.1f}% | {low:.1f}% |")


if __name__ == "__main__":
    main()
