"""How hard each discount makes the greedy choice: the smallest action gap on optimal routes.

    python benchmarks/action_gaps.py [--maps simple_1,simple_3,complex_2,complex_4]
                                     [--gammas 0.95,0.97,0.98,0.99]

For each map and gamma, value iteration over the compiled table (``warehouse.ceiling``) gives
the optimal discounted action values Q. Over every state on some gamma-optimal route from the
start (every tied best action followed), the gap is the best value minus the best value of an
action that is not optimal there. The table prints the smallest gap, absolute and as a
percentage of the start state's value: a network must resolve differences that small to act
optimally, and they shrink as gamma grows (docs/SCIENCE.md, "The discount").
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
    args = parser.parse_args()
    import warehouse
    from trainers.runs.provenance import machine
    from warehouse.ceiling import _q_values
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
            q = _q_values(table, gamma)
            gap = smallest_gap(table, q)
            cells.append(f"{gap:.2f} ({100 * gap / q[table.start].max():.1f}%)")
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
