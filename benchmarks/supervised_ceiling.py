"""The representation ceiling: the general preset's networks trained on exact Q* values.

    python benchmarks/supervised_ceiling.py [--levels 0,10000,1000,100] [--networks mlp,cnn]
        [--losses actions,values] [--episodes 12000] [--update-every 32] [--seed 0]
        [--jobs 2] [--out DIR]

Trains ``warehouse train --preset general --agent supervised`` for every combination of
training levels (the general preset's generator with ``:nK``, K levels drawn uniformly; ``0``
for a new level every episode), network (the preset's CNN, or its MLP alone) and supervised loss,
in that order of priority (loss, levels, network), ``--jobs`` at a time, then grades each
run's greedy policy on the 200 held-out **test** layouts (as ``warehouse
evaluate RUN --layouts SOURCE --split test`` does) and prints one table: test layouts optimally
performed and fully delivered, the run's validation grade (its summary), updates and minutes,
each row as its run ends.
Nothing here is tuned on the test split; ``update_every`` (32 by default: one update per 32
samples stored, a quarter of the preset's) is the one setting changed from the preset, so a
run costs minutes. Prints the machine and the command.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

BASE = "generated:5-7x5-7:p1-4:w0.2"
TEST_LAYOUTS = 200


def one_run(levels: int, network: str, loss: str, args: argparse.Namespace) -> dict:
    """Train one supervised run and grade it on the test layouts; its table row."""
    import torch

    from trainers import TrainConfig, train
    from trainers.heldout import evaluate_layouts, heldout_layouts
    from trainers.kinds import load_agent
    from warehouse.layouts import layout_source

    torch.set_num_threads(1)
    source = BASE if levels == 0 else f"{BASE}:n{levels}"
    out = Path(args.out) / f"{network}-{loss}-k{levels}-seed{args.seed}"
    config = TrainConfig.preset(
        "general", agent="supervised", layouts=source, network=network,
        supervised_loss=loss, episodes=args.episodes, update_every=args.update_every,
        seed=args.seed, out=str(out), quiet=True, plot=False, checkpoint_every=2000,
    )  # fmt: skip
    start = time.perf_counter()
    summary = train(config).summary
    minutes = (time.perf_counter() - start) / 60
    agent = load_agent(out)
    test = heldout_layouts(layout_source(BASE), "test", TEST_LAYOUTS)
    graded = evaluate_layouts(agent.network, agent.config, test)
    return {
        "levels": levels or "new each episode",
        "network": network,
        "loss": loss,
        "test_optimal": graded["optimal_fraction"],
        "test_delivered": graded["delivered_fraction"],
        "validation_optimal": summary["validation"]["optimal_fraction"],
        "updates": summary["updates"],
        "minutes": round(minutes, 2),
        "run": str(out),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", default="0,10000,1000,100")
    parser.add_argument("--networks", default="mlp,cnn")
    parser.add_argument("--losses", default="actions,values")
    parser.add_argument("--episodes", type=int, default=12_000)
    parser.add_argument("--update-every", type=int, default=32)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--out", default="runs/supervised_ceiling")
    parser.add_argument("--json", help="also write the rows to this file")
    args = parser.parse_args()
    from trainers.runs.provenance import machine

    m = machine()
    import torch

    print(f"machine: {m['cpu']}, {m['cores']} cores, {m['platform']}; torch {torch.__version__}")
    print("command: python " + " ".join(sys.argv))
    grid = [
        (int(k), net, loss)
        for loss in args.losses.split(",")
        for k in args.levels.split(",")
        for net in args.networks.split(",")
    ]
    header = (
        "| training levels | network | loss | test optimal | test delivered | validation "
        "optimal | updates | minutes |\n| --- | --- | --- | --- | --- | --- | --- | --- |"
    )
    print(header, flush=True)
    rows = []
    with ProcessPoolExecutor(args.jobs) as pool:
        futures = [pool.submit(one_run, *cell, args) for cell in grid]
        for future in as_completed(futures):  # each row as its run ends
            r = future.result()
            rows.append(r)
            print(
                f"| {r['levels']} | {r['network']} | {r['loss']} | {r['test_optimal']:.1%} | "
                f"{r['test_delivered']:.1%} | {r['validation_optimal']:.1%} | "
                f"{r['updates']:,} | {r['minutes']:.1f} |",
                flush=True,
            )
            if args.json:
                Path(args.json).write_text(json.dumps({"machine": m, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
