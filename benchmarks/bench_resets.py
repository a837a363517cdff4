"""Resets per second of the PettingZoo env: a fixed map, and a new generated layout every
episode (the generator draws each level; nothing is cached across levels).

    python benchmarks/bench_resets.py [--seconds 3]
    python benchmarks/bench_resets.py --against OTHER_CHECKOUT [--rounds 3]

Rows: ``parallel_env(map="simple_3")`` (the compiled tables, built once) and
``parallel_env(layouts="generated:5-7x5-7:p1-3:w0.2", observation="agnostic")`` (every reset
draws a level of the training split, generates it and puts it into the stepper's slot), and
the same source cut to a pool of 100 levels (``:n100``: each level generated once, then
drawn again, as a vector env's pool or a user's fixed training set is). Uses the public
API only, so ``--against`` times another checkout too: it runs this file in a fresh
interpreter per checkout and round, ``PYTHONPATH`` pointing at the checkout, in turn, so a
drift of the machine's speed hits both alike.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

ROWS = {
    "fixed map simple_3": dict(map="simple_3"),
    "generated:5-7x5-7:p1-3:w0.2, agnostic": dict(
        layouts="generated:5-7x5-7:p1-3:w0.2", observation="agnostic"
    ),
    "generated:5-7x5-7:p1-3:w0.2:n100, agnostic": dict(
        layouts="generated:5-7x5-7:p1-3:w0.2:n100", observation="agnostic"
    ),
}


def resets_per_second(kwargs: dict, seconds: float) -> float:
    """Resets of one env per second, for ``seconds`` after a first seeded reset."""
    import warehouse

    env = warehouse.parallel_env(**kwargs)
    env.reset(seed=0)
    count, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        env.reset()
        count += 1
    return count / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0)
    parser.add_argument("--against", help="another checkout to time in turn")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--row", help=argparse.SUPPRESS)  # one row, for --against's runs
    args = parser.parse_args()
    if args.row is not None:
        print(f"{resets_per_second(ROWS[args.row], args.seconds):.1f}")
        return
    from bench_env import machine

    print(machine())
    if not args.against:
        print("| env | resets/s |\n| --- | ---: |")
        for name, kwargs in ROWS.items():
            print(f"| {name} | {resets_per_second(kwargs, args.seconds):,.0f} |")
        return
    here = str(Path(__file__).resolve().parents[1])
    checkouts = {"this checkout": here, "other": str(Path(args.against).resolve())}
    print(f"resets/s, {args.rounds} rounds in turn, a fresh interpreter per run")
    for name in ROWS:
        for round_ in range(1, args.rounds + 1):
            cells = []
            for label, path in checkouts.items():
                out = subprocess.run(
                    [sys.executable, __file__, "--row", name, "--seconds", str(args.seconds)],
                    capture_output=True, text=True, check=True,
                    env={**os.environ, "PYTHONPATH": path},
                )  # fmt: skip
                cells.append(f"{label} {float(out.stdout.split()[-1]):,.0f}")
            print(f"{name}, round {round_}: " + ", ".join(cells), flush=True)


if __name__ == "__main__":
    main()
