"""The held-out evaluation in lockstep against one layout at a time, on a trained run.

    python benchmarks/bench_heldout.py RUN [--split test] [--count 200] [--rounds 3]

Grades the run's greedy policy on ``--count`` layouts of its source's ``--split`` (what
``warehouse evaluate RUN --layouts SOURCE --split SPLIT`` does) twice: every layout in
lockstep, one network call per step for all of them (``trainers.heldout.evaluate_layouts``),
and each layout on its own (the same function on one layout at a time, as the evaluation ran
before). Prints the best of ``--rounds`` wall times of each, whether the graded rows are
identical, and the machine (docs/PERFORMANCE.md, "The held-out evaluation in lockstep").
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--split", default="test")
    parser.add_argument("--count", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    import torch

    from trainers.heldout import evaluate_layouts
    from trainers.kinds import run_layouts
    from trainers.runs.provenance import machine

    torch.set_num_threads(1)
    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores, torch {torch.__version__}, one thread")
    agent, layouts = run_layouts(args.run, args.split, args.count)
    config, net = agent.config, agent.network
    timings: dict[str, float] = {}
    rows: dict[str, list] = {}
    for name, grade in (
        ("lockstep", lambda: evaluate_layouts(net, config, layouts)["layouts"]),
        (
            "one at a time",
            lambda: [evaluate_layouts(net, config, [x])["layouts"][0] for x in layouts],
        ),
    ):
        best = float("inf")
        for _ in range(args.rounds):
            start = time.perf_counter()
            rows[name] = grade()
            best = min(best, time.perf_counter() - start)
        timings[name] = best
    print(f"{len(layouts)} {args.split} layouts of {config.layouts}")
    print(f"| evaluation | s (best of {args.rounds}) |")
    print("| --- | --- |")
    for name, seconds in timings.items():
        print(f"| {name} | {seconds:.2f} |")
    print("identical rows:", rows["lockstep"] == rows["one at a time"])


if __name__ == "__main__":
    main()
