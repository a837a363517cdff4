"""How a many-maps policy fails: the moves of its greedy episodes that end at the step limit.

    python benchmarks/greedy_loops.py RUN [--split validation] [--count 100] [--last 20]

Plays the run's greedy policy on ``--count`` layouts of its source's ``--split`` (as ``warehouse
evaluate RUN --layouts SOURCE --split SPLIT`` does) and, for every episode cut at the step limit,
counts the distinct moves among its last ``--last`` actions: 2 is a robot walking back and forth
between two cells, 1 a robot walking into a wall. Prints the table and the machine
(docs/GENERALISATION.md, "What holds it back").
"""

from __future__ import annotations

import argparse
from collections import Counter

import numpy as np
import torch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--split", default="validation")
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--last", type=int, default=20)
    args = parser.parse_args()
    import warehouse
    from trainers.heldout import heldout_layouts
    from trainers.kinds import load_agent
    from trainers.runs.provenance import machine

    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores")
    agent = load_agent(args.run)
    config = agent.config
    layouts = heldout_layouts(warehouse.layout_source(config.layouts), args.split, args.count)
    cut, moves = 0, Counter()
    for layout in layouts:
        world = warehouse.parallel_env(
            map=layout, max_steps=config.max_steps, observation=config.observation,
            observation_max=config.observation_max, collect=config.collect,
            trail=config.trail,
        )  # fmt: skip
        obs, _ = world.reset(seed=0)
        actions, truncated = [], False
        while world.agents and not truncated:
            x = torch.as_tensor(np.stack([obs[a] for a in world.agents]))
            with torch.no_grad():
                action = int(agent.network(x)[0].argmax())
            actions.append(action)
            obs, _, _, truncations, _ = world.step({world.agents[0]: action})
            truncated = any(truncations.values())
        if truncated:
            cut += 1
            moves[len(set(actions[-args.last :]))] += 1
    print(f"{args.run}: {len(layouts)} {args.split} layouts, {cut} greedy episodes cut at the "
          f"step limit of {config.max_steps}")  # fmt: skip
    print(f"| distinct moves among the last {args.last} | episodes |")
    print("| --- | --- |")
    for count in sorted(moves):
        print(f"| {count} | {moves[count]} |")


if __name__ == "__main__":
    main()
