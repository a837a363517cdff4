"""Where a PPO batch's time goes: collecting it (TorchRL's collector over the batched env)
against learning from it (GAE, then the epochs of minibatches), per batch, for one row of
``benchmarks/bench_learners.py``.

    python benchmarks/ppo_split.py                       # ippo on simple_3 at E = 256
    python benchmarks/ppo_split.py --agent mappo --world fleet_3 --envs 64
    PYTHONPATH=OTHER_CHECKOUT python benchmarks/ppo_split.py   # another checkout's code

The settings are bench_learners's (batches of 32 steps a world, 4 epochs of 4 minibatches,
the 128 x 2 MLP); ``--batches`` batches are collected, timed together, then learned from,
timed together; the table gives the means, best of ``--rounds``.
"""

from __future__ import annotations

import argparse
import time
import warnings

import torch
from bench_env import machine
from bench_learners import ppo_config
from torchrl.collectors import Collector

from trainers.engines import ppo
from trainers.worlds import make_world


def split(agent: str, world: str, envs: int, batches: int) -> tuple[float, float]:
    """(seconds collecting one batch, seconds learning from one batch), means over
    ``batches``."""
    config = ppo_config(agent, world, envs, 10**6).validate()
    env, learner = ppo.build_batched(config, None if config.layouts else make_world(config))
    collector = Collector(
        env, learner.policy, frames_per_batch=config.frames_per_batch, total_frames=-1,
        track_traj_ids=False, auto_register_policy_transforms=False,
    )  # fmt: skip
    batches_in = iter(collector)
    next(batches_in)  # the first batch builds the collector's buffers
    start = time.perf_counter()
    collected = [next(batches_in).clone() for _ in range(batches)]
    collect = (time.perf_counter() - start) / batches
    start = time.perf_counter()
    for batch in collected:
        learner.update(batch)
    return collect, (time.perf_counter() - start) / batches


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--agent", default="ippo", choices=["ippo", "mappo"])
    parser.add_argument("--world", default="simple_3")
    parser.add_argument("--envs", type=int, default=256)
    parser.add_argument("--batches", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    warnings.simplefilter("ignore")
    rounds = [split(args.agent, args.world, args.envs, args.batches) for _ in range(args.rounds)]
    collect, learn = min(r[0] for r in rounds), min(r[1] for r in rounds)
    frames = ppo_config(args.agent, args.world, args.envs, 1).frames_per_batch
    print(machine())
    print(f"torch {torch.__version__}, one compute thread; {args.agent} on {args.world}, "
          f"E = {args.envs}, batches of {frames:,} env steps")  # fmt: skip
    print()
    print("| collect, ms a batch | learn, ms a batch | env steps/s (both) |")
    print("| ---: | ---: | ---: |")
    print(f"| {collect * 1e3:.1f} | {learn * 1e3:.1f} | {frames / (collect + learn):,.0f} |")


if __name__ == "__main__":
    main()
