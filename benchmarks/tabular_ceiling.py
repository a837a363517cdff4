"""The tabular baseline against the discount's ceiling on generated maps nobody tuned for.

    python benchmarks/tabular_ceiling.py [--maps 100] [--seed 0] [--gamma 0.95] [--suite]

Draws ``--maps`` maps with ``warehouse.generate_map`` (sizes 5x5 to 10x10, 1 to 5 pieces, wall
fraction 0.2; map k from seed ``--seed * 100000 + k``; with ``--suite``, the first ``--maps``
maps of ``warehouse reproduce --suite generated`` instead), trains the tabular baseline on each
with both ``tabular_init`` settings (500 episodes, the thesis's settings otherwise) and prints
the machine and a table: how many greedy episodes reach the gamma ceiling
(``warehouse.gamma_ceiling``) and the mean greedy return as a fraction of the ceiling.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--maps", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--gamma", type=float, default=0.95)
    parser.add_argument(
        "--suite", action="store_true", help="the generated suite's maps (seeds 1000, ...)"
    )
    args = parser.parse_args()
    import warehouse
    from trainers import TrainConfig, train
    from trainers.experiments.thesis import generated_maps
    from trainers.runs.provenance import machine

    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores")
    what = "the generated suite's first" if args.suite else f"seed {args.seed}:"
    print(f"{what} {args.maps} maps, gamma {args.gamma}")
    rng = np.random.default_rng(args.seed)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        maps = []
        for k in range(0 if args.suite else args.maps):
            r, c = (int(x) for x in rng.integers(5, 11, size=2))
            layout = warehouse.generate_map(
                r, c, int(rng.integers(1, 6)), walls=0.2, seed=args.seed * 100_000 + k
            )
            path = Path(folder) / f"map{k}.txt"
            path.write_text(warehouse.format_layout(layout))
            maps.append(path)
        if args.suite:
            maps = generated_maps(args.maps)
        ceilings = [warehouse.gamma_ceiling(str(p), args.gamma).total_return for p in maps]
        for init in ("optimistic", "zero"):
            start, reached, fractions = time.perf_counter(), 0, []
            for k, (path, ceiling) in enumerate(zip(maps, ceilings)):
                config = TrainConfig(
                    agent="tabular", map=str(path), gamma=args.gamma, tabular_init=init,
                    quiet=True, out=str(Path(folder) / f"run-{init}-{k}"),
                )  # fmt: skip
                greedy = train(config).summary["greedy"]["return"]
                reached += greedy >= ceiling - 1e-9
                fractions.append(greedy / ceiling if ceiling > 0 else float(greedy >= ceiling))
            rows.append((init, reached, float(np.mean(fractions)), time.perf_counter() - start))
    print(f"{'tabular_init':12} {'at the ceiling':>16} {'mean return / ceiling':>22} {'s':>6}")
    for init, reached, fraction, wall in rows:
        print(f"{init:12} {reached:>8} of {args.maps:<5} {fraction:>22.3f} {wall:>6.0f}")


if __name__ == "__main__":
    main()
