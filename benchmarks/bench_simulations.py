"""S simulations x E worlds: one batched computation against the S runs one after the other.

    python benchmarks/bench_simulations.py                # about 90 seconds on a 2-core CPU
    python benchmarks/bench_simulations.py --seeds 4 --envs 16 --scale 0.5

Each row trains S seeds of one Q-learner on one map, every simulation over E copies of its
world (``envs = E``), two ways in the same run: **apart**, S runs of ``warehouse train``
one after the other (the many-maps engine over E worlds: what ``warehouse reproduce`` with
``envs = E`` did before it batched them), and **together**, one batch of the batched
engine (``trainers.engines.batched.train_simulations``: S members of E worlds each, what
``warehouse reproduce`` does now; before, the runs went side by side in its ``--jobs``
pool, so this is the gain per core). A batch of one learns exactly the episodes of its run
(tested); in a larger batch the float rounding of the batched matmuls may flip an action after
many episodes, so the two ways' env steps can differ a little. The table gives the env steps
of all S simulations (each up to the end of its last episode) of each way, over its wall
time, and the ratio of the rates. One compute thread; the settings: the DQN recipe of
``bench_learners.py`` (the 2-layer MLP of 128, memory 2,000, a hard target every 25
updates, one update of 128 transitions per E stored), episodes of at most 100 steps.
Worlds: ``simple_3`` (one robot, vision 3: the compiled tables) and ``fleet_3`` (QMIX: the
batched rules). The actor-critics' rows (``ippo`` on ``simple_3``, ``mappo`` on ``fleet_3``)
take ``bench_learners.py``'s PPO recipe (32 steps a world per batch, 4 epochs of 4
minibatches, the same MLP); apart, each run is ``warehouse train --engine batched --envs E``
(what ``warehouse reproduce`` ran for them before their seeds were batched).
"""

from __future__ import annotations

import argparse
import csv
import tempfile
import time
import warnings

import torch
from bench_env import machine
from bench_learners import ppo_config

from trainers import TrainConfig, train
from trainers.engines.batched import SimulationSpec, train_simulations
from trainers.worlds import WorldSpec

MLP = dict(hidden=128, hidden_layers=2, activation="relu", max_steps=100, quiet=True, plot=False)
#: (learner, map, episodes per simulation at scale 1)
ROWS = [("dqn", "simple_3", 180), ("qmix", "fleet_3", 72), ("ippo", "simple_3", 48),
        ("mappo", "fleet_3", 24)]  # fmt: skip


def config(agent: str, world: str, envs: int, episodes: int) -> TrainConfig:
    if agent in ("ippo", "mappo"):
        return ppo_config(agent, world, envs, episodes)
    return TrainConfig(
        map=world, agent=agent, envs=envs, update_every=envs, episodes=episodes,
        buffer_size=2000, batch_size=128, lr=1e-3, target="hard", target_interval=25,
        frames_per_batch=8, **MLP,
    )  # fmt: skip


def apart(base: TrainConfig, seeds: int) -> tuple[float, int]:
    """(wall seconds, env steps up to each run's last episode) of S runs one after the
    other."""
    wall, steps = 0.0, 0
    with tempfile.TemporaryDirectory() as out:
        for seed in range(seeds):
            result = train(base.replace(seed=seed, out=f"{out}/{seed}"))
            wall += result.summary["wall_time_s"]
            with open(result.run_dir / "metrics.csv", newline="") as handle:
                steps += int(list(csv.DictReader(handle))[-1]["env_steps"])
    return wall, steps


def together(base: TrainConfig, seeds: int) -> tuple[float, int]:
    """(wall seconds, env steps up to each member's last episode) of one batch of S
    members."""
    specs = [SimulationSpec(WorldSpec.of(base), seed) for seed in range(seeds)]
    start = time.perf_counter()
    results = train_simulations(specs, base)
    return time.perf_counter() - start, sum(r.env_steps for r in results)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=4, help="S, simulations")
    parser.add_argument("--envs", default="16,64", help="comma-separated E values")
    parser.add_argument("--rows", default="", help="comma-separated learners (default: all)")
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every budget")
    args = parser.parse_args()
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    print(f"machine: {machine()}, torch {torch.__version__}, one thread")
    print(f"S = {args.seeds} simulations")
    print()
    print("| learner | map | E | env steps (apart / together) | apart (s) | together (s) "
          "| apart steps/s | together steps/s | speed-up |")  # fmt: skip
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    wanted = set(args.rows.split(",")) if args.rows else {row[0] for row in ROWS}
    for agent, world, episodes in (row for row in ROWS if row[0] in wanted):
        for envs in [int(e) for e in args.envs.split(",")]:
            base = config(agent, world, envs, max(2, round(episodes * envs / 16 * args.scale)))
            wall_apart, steps = apart(base, args.seeds)
            wall_together, steps_together = together(base, args.seeds)
            rate_apart, rate_together = steps / wall_apart, steps_together / wall_together
            print(
                f"| {agent} | {world} | {envs} | {steps:,} / {steps_together:,} | "
                f"{wall_apart:.1f} | {wall_together:.1f} | {rate_apart:,.0f} | "
                f"{rate_together:,.0f} | {rate_together / rate_apart:.2f}x |",
                flush=True,
            )


if __name__ == "__main__":
    main()
