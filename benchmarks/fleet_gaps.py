"""How far a fleet reproduction's greedy teams fall short of the discounted objective.

    python benchmarks/fleet_gaps.py DIR --experiment 6 [--seeds 10]

For each simulation of experiment ``--experiment`` of the fleets-suite reproduction in ``DIR``,
plays its saved policy's greedy episode (``DIR/simulations/exp<E>-seed<S>.pt``, as ``warehouse
evaluate`` does) and sums the team's rewards discounted at the simulation's own gamma, beside
the gamma ceiling's discounted team return (``warehouse solve MAP --gamma G``, the most a team
of that discount can have). Prints per seed the team return, makespan, discounted return and
its shortfall as a share of the ceiling's, and the machine (docs/FLEETS.md, "fleet_4: the
search").
"""

from __future__ import annotations

import argparse
from pathlib import Path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dir")
    parser.add_argument("--experiment", type=int, required=True)
    parser.add_argument("--seeds", type=int, default=10)
    args = parser.parse_args()
    import warehouse
    from trainers.kinds import load_agent
    from trainers.runs.provenance import machine

    m = machine()
    print(f"machine: {m['cpu']}, {m['cores']} cores")
    rows = []
    for seed in range(args.seeds):
        path = Path(args.dir) / "simulations" / f"exp{args.experiment}-seed{seed}.pt"
        agent = load_agent(path)
        gamma = agent.config.gamma
        world = agent.world()
        observations, _ = world.reset(seed=0)
        team, discounted, steps = 0.0, 0.0, 0
        while world.agents:
            observations, rewards, _, _, _ = world.step(agent.act(world, observations))
            reward = float(sum(rewards.values()))
            team += reward
            discounted += gamma**steps * reward
            steps += 1
        rows.append((seed, team, steps, discounted))
    ceiling = warehouse.gamma_ceiling(agent.config.map, gamma)
    best = ceiling.discounted_return
    print(
        f"{agent.config.map}, gamma {gamma:g}: ceiling team return {ceiling.total_return:g} "
        f"in {ceiling.makespan} steps, discounted {best:.2f}"
    )
    print("| seed | team return | makespan | discounted | short of the ceiling |")
    print("| --- | --- | --- | --- | --- |")
    for seed, team, steps, discounted in rows:
        print(
            f"| {seed} | {team:g} | {steps} | {discounted:.2f} | {(best - discounted) / best:.2%} |"
        )


if __name__ == "__main__":
    main()
