"""How a many-maps policy fails: the moves of its greedy episodes that end at the step limit.

    python benchmarks/greedy_loops.py RUN [--split validation] [--count 100] [--last 20]

Plays the run's greedy policy on ``--count`` layouts of its source's ``--split`` (as ``warehouse
evaluate RUN --layouts SOURCE --split SPLIT`` does) and, for every episode cut at the step limit,
counts the distinct moves among the last ``--last`` actions of each robot the limit cut: 2 is a
robot walking back and forth between two cells, 1 a robot walking into a wall (a fleet's robot
refused by another also repeats its move: the moves refused by robots are counted beside).
Prints the table and the machine
(docs/GENERALISATION.md, "What holds it back").
"""

from __future__ import annotations

import argparse
from collections import Counter


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run")
    parser.add_argument("--split", default="validation")
    parser.add_argument("--count", type=int, default=100)
    parser.add_argument("--last", type=int, default=20)
    args = parser.parse_args()
    from trainers.heldout import grading_env
    from trainers.kinds import run_layouts
    from trainers.runs.provenance import machine

    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores")
    agent, layouts = run_layouts(args.run, args.split, args.count)
    config = agent.config
    cut, moves, refused = 0, Counter(), 0
    for layout in layouts:
        world = grading_env(config, layout)  # as `warehouse evaluate` plays it
        obs, _ = world.reset(seed=0)
        actions: dict[str, list[int]] = {a: [] for a in world.agents}
        truncated: list[str] = []
        blocks = 0
        while world.agents:
            chosen = agent.act(world, obs)
            for robot, action in chosen.items():
                actions[robot].append(int(action))
            obs, _, _, truncations, infos = world.step(chosen)
            truncated += [a for a, t in truncations.items() if t]
            blocks += sum(bool(i["blocked"] and not i["bumped"]) for i in infos.values())
        if truncated:
            cut += 1
            refused += blocks
            for robot in truncated:  # each robot the limit cut (one robot: the robot)
                moves[len(set(actions[robot][-args.last :]))] += 1
    print(f"{args.run}: {len(layouts)} {args.split} layouts, {cut} greedy episodes cut at the "
          f"step limit of {config.max_steps}, {refused} moves refused by another robot in "
          "them")  # fmt: skip
    print(f"| distinct moves among a cut robot's last {args.last} | robots |")
    print("| --- | --- |")
    for count in sorted(moves):
        print(f"| {count} | {moves[count]} |")


if __name__ == "__main__":
    main()
