"""Cost of one learning update and one collected env step of a fleet batch, per learner.

    python benchmarks/bench_fleet_update.py [--map fleet_4] [--members 10] [--updates 300]

Builds the batched engine's parts for ``--members`` simulations of ``--map`` (5x5 vision, the
fleets preset: soft target, robot ids), fills the memory with 2,000 team rows from TorchRL's
collector (the acting policy, epsilon 1), then times ``--updates`` updates of each learner
(dqn, vdn, qmix with the compact mixing state and with whole observations) and 2,000 env
steps through the collector; prints the machine and a table in ms.
"""

from __future__ import annotations

import argparse
import logging
import time
import warnings


def parts_for(map_name: str, members: int, agent: str, **fields):
    from trainers import TrainConfig
    from trainers.engines.batched import SimulationSpec, build
    from trainers.engines.rows import team_rows
    from trainers.worlds import WorldSpec

    config = TrainConfig.preset("fleets", agent=agent, **fields)
    specs = [SimulationSpec(WorldSpec(map_name, 5), seed) for seed in range(members)]
    env, parts = build(specs, config)
    collector = parts.collector(env, members * 100)
    for batch in collector:
        parts.memory.extend(team_rows(batch.transpose(0, 1), False))
        if len(parts.memory) >= 2000:
            break
    collector.shutdown()
    return env, parts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--map", default="fleet_4")
    parser.add_argument("--members", type=int, default=10)
    parser.add_argument("--updates", type=int, default=300)
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    import torch

    from trainers.runs.provenance import machine

    torch.set_num_threads(1)
    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores, one thread; {args.map}, "
          f"{args.members} simulations, 5x5 vision, the fleets preset")  # fmt: skip
    rows = []
    for agent, fields, label in [
        ("dqn", {}, "dqn (independent)"),
        ("vdn", {}, "vdn"),
        ("qmix", {}, "qmix, compact state"),
        ("qmix", {"mixing_state": "observations"}, "qmix, whole observations"),
    ]:
        env, parts = parts_for(args.map, args.members, agent, **fields)
        parts.learner.update(parts.memory, 5)  # warm-up
        start = time.perf_counter()
        parts.learner.update(parts.memory, args.updates)
        rows.append((label, (time.perf_counter() - start) / args.updates * 1e3))
    collector = parts.collector(env, args.members * 10)
    batches = iter(collector)
    for _ in range(20):
        next(batches)
    start = time.perf_counter()
    for _ in range(200):
        next(batches)
    collected = (time.perf_counter() - start) / 2000 * 1e3
    collector.shutdown()
    print("| measure | ms |\n| --- | --- |")
    for label, ms in rows:
        print(f"| one update, {label} | {ms:.2f} |")
    print(f"| one env step of every simulation through the collector | {collected:.2f} |")


if __name__ == "__main__":
    main()
