"""Learned env steps per second of every learner at E = 1, 16 and 256 worlds, beside a
plain-PyTorch floor of the same computation in the same run.

    python benchmarks/bench_learners.py                 # about 9 minutes on a 2-core CPU
    python benchmarks/bench_learners.py --envs 256 --rounds 5
    python benchmarks/bench_learners.py --envs 1,16 --scale 0.5
    python benchmarks/bench_learners.py --row ippo,simple_3,256 --against OTHER_CHECKOUT

``--row LEARNER,WORLD,E`` times that row's learner only (no floor); with ``--against`` it
times this checkout and OTHER_CHECKOUT in turn, ``--rounds`` times each, every run a fresh
interpreter importing that checkout's packages (``PYTHONPATH``), so a drift of the machine's
speed hits both alike.

Each row trains with ``trainers.train`` (one compute thread, no progress) and reports the
env steps it learned from over its wall time (the collector's and the learner's time). For
PPO that is every step of every batch it learned from (its updates over the epochs x
minibatches of a batch, times the batch): the summary's ``env_steps`` counts only the steps
of the episodes the run logs, so it leaves out the steps of the last batch after the run's
last episode, which that batch still collected and learned from (about 4-9% of these short
runs). The other rows report the summary's ``env_steps`` (a lower bound by at most the
last batch). Worlds, one robot: ``simple_3`` (vision 3, the thesis's observation) and
generated layouts ``generated:5x5:p1-2:w0.15`` (the agnostic observation, a level each
episode); team learners: ``fleet_3``. Settings, one set for every learner but the Q-table:
the 2-layer MLP (128 x 2, ReLU), episodes of at most 100 steps.

- ``ippo`` / ``mappo``: batches of 32 steps per world (``frames_per_batch`` = 32 E),
  4 epochs of 4 minibatches (CleanRL's PPO recipe), ``envs = E`` (``engine = batched``:
  the batched env, also at E = 1); the ``ippo, PettingZoo env`` row is the PettingZoo
  engine's run of the same settings at E = 1.
- ``dqn``: the many-maps engine (``layouts``; ``simple_3`` is a list of one map) over E
  worlds, one update of 128 transitions per E stored (``update_every = E``), a memory of
  2,000, learning from the second episode on (VDN and QMIX: once the memory is full), a hard
  target every 25 updates.
- ``vdn`` / ``qmix`` on ``fleet_3``: the DQN's settings (E = 1: the batched engine's
  batch of one; E > 1: the many-maps engine over E copies of the map). ``tabular`` on
  ``simple_3``: the optimistic Q-table over E worlds stepped together (``envs = E``).

The floors are written here in plain PyTorch and numpy over the same steppers
(``warehouse.stepper``: the compiled tables for one robot, the batched rules for a fleet and
for a layout pool): the same networks, sampling, GAE (PPO) or replay and target (DQN), the
same number of updates of the same sizes, and none of TorchRL's collector, tensordicts or
losses. ``x floor`` is the floor's rate over the learner's (1.0: no overhead). Rows without a
floor of their own say ``-``. This machine's speed drifts by up to 2x within minutes, so each
row runs ``--rounds`` times, the learner's run and then its floor, and the table gives the
median rate of each and the median of the rounds' ratios (each the ratio of a learner's run
and the floor run right after it).
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
import warnings

import numpy as np
import torch
from bench_env import machine
from torch import nn

import warehouse
from trainers import TrainConfig, train
from warehouse.stepper import RulesStepper, TableStepper
from warehouse.types import LayoutSet

GENERATED = "generated:5x5:p1-2:w0.15"
MLP = dict(hidden=128, hidden_layers=2, activation="relu", max_steps=100, quiet=True, plot=False)
STEPS_PER_WORLD = 32  # PPO's batch per world
EPOCHS, MINIBATCHES = 4, 4


def ppo_config(agent: str, world: str, envs: int, episodes: int, pettingzoo: bool = False):
    """The PPO settings of the module doc."""
    robots = warehouse.load_map(world).n_robots if not world.startswith("generated") else 1
    frames = STEPS_PER_WORLD * envs
    where = (
        dict(layouts=world, observation="agnostic", observation_max="5x5:p2")
        if world.startswith("generated")
        else dict(map=world)
    )
    return TrainConfig(
        agent=agent, episodes=episodes, envs=envs,
        engine="pettingzoo" if pettingzoo else "batched", frames_per_batch=frames,
        batch_size=frames // MINIBATCHES * robots, ppo_epochs=EPOCHS, lr=3e-4, gamma=0.99,
        **where, **MLP,
    )  # fmt: skip


def dqn_config(agent: str, world: str, envs: int, episodes: int):
    """The DQN settings of the module doc (a fleet learner: the batched engine, E = 1)."""
    common = dict(
        agent=agent, episodes=episodes, buffer_size=2000, batch_size=128, lr=1e-3,
        target="hard", target_interval=25, warmup_episodes=1, frames_per_batch=8, **MLP,
    )  # fmt: skip
    if agent in ("vdn", "qmix"):  # they start once the memory is full
        common.pop("warmup_episodes")
        if envs == 1:  # the batched engine's batch of one
            return TrainConfig(map=world, engine="batched", **common)
        return TrainConfig(map=world, envs=envs, update_every=envs, **common)
    observation = (
        dict(observation="agnostic", observation_max="5x5:p2")
        if world.startswith("generated")
        else {}
    )
    return TrainConfig(layouts=world, envs=envs, update_every=envs, **observation, **common)


def learned_rate(config: TrainConfig) -> tuple[float, int]:
    """(env steps per second, env steps) of one training run: the steps it learned from
    (the module doc)."""
    with tempfile.TemporaryDirectory() as out, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        summary = train(config.replace(out=f"{out}/run")).summary
    steps = summary["env_steps"]
    if config.agent in ("ippo", "mappo"):  # every batch: EPOCHS x MINIBATCHES updates
        batches, rest = divmod(summary["updates"], EPOCHS * MINIBATCHES)
        assert rest == 0, f"{summary['updates']} updates are not whole batches"
        steps = batches * config.frames_per_batch
    return steps / summary["wall_time_s"], steps


# -- the floors ------------------------------------------------------------------------------


def _mlp(inputs: int, outputs: int, seed: int) -> nn.Sequential:
    torch.manual_seed(seed)
    return nn.Sequential(
        nn.Linear(inputs, 128), nn.ReLU(), nn.Linear(128, 128), nn.ReLU(), nn.Linear(128, outputs)
    )


class FloorWorlds:
    """E worlds of ``world`` on the stepper the trainers use, autoreset by hand; a layout
    source plays a pool of its training levels, a level drawn for each episode."""

    def __init__(self, world: str, envs: int) -> None:
        if world.startswith("generated"):
            w = warehouse.World.of(layouts=world, observation="agnostic", max_steps=100,
                                   observation_max="5x5:p2")  # fmt: skip
            self.pool = LayoutSet(w.pool(1024), w.n_robots)  # a robot range: its most
            self.stepper = RulesStepper(self.pool, envs, w.rewards, w.observation, 100,
                                        "step", 0.0, w.max_pieces)  # fmt: skip
        else:
            w = warehouse.World.of(map=world, vision=3, max_steps=100)
            self.pool = None
            if w.layout.n_robots == 1:
                self.stepper = TableStepper([(w.layout, w.observation)] * envs, w.rewards, 100)
            else:
                self.stepper = RulesStepper(w.layout, envs, w.rewards, w.observation, 100)
        self.rng = np.random.default_rng(0)
        self.envs, self.robots = envs, self.stepper.n_robots
        self.reset(np.ones(envs, dtype=bool))

    def reset(self, worlds: np.ndarray) -> None:
        ids = None
        if self.pool is not None:
            ids = self.rng.integers(len(self.pool), size=self.envs)
        self.stepper.reset(worlds, ids)

    def observe(self) -> torch.Tensor:
        return torch.from_numpy(self.stepper.observe())

    def step(self, actions: torch.Tensor):
        """(reward [E, n], done [E, n] float, next observation [E, n, D]); ended worlds
        reset after the next observation is taken."""
        active = torch.from_numpy(self.stepper.state.active.copy())
        out = self.stepper.step(actions.numpy())
        nxt = self.observe()
        ended = ~self.stepper.state.active.any(-1)
        reward = torch.from_numpy(out.reward.astype(np.float32)) * active
        done = torch.from_numpy(out.terminated | out.truncated).float()
        if ended.any():
            self.reset(ended)
        return reward, done, nxt, active


def ppo_floor(world: str, envs: int, central: bool, seconds: float) -> float:
    """Env steps per second of the plain PPO loop (module doc) for ``seconds``."""
    worlds = FloorWorlds(world, envs)
    obs = worlds.observe()
    n, width = worlds.robots, obs.shape[-1]
    actor = _mlp(width, 4, 0)
    critic = _mlp(n * width if central else width, 1, 1)
    params = list(actor.parameters()) + list(critic.parameters())
    adam = torch.optim.Adam(params, lr=3e-4)

    def values(o: torch.Tensor) -> torch.Tensor:  # [..., n, D] -> [..., n]
        if central:
            return critic(o.flatten(-2)).expand(*o.shape[:-2], n)
        return critic(o)[..., 0]

    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        batch = {k: [] for k in ("obs", "action", "logp", "value", "reward", "done", "next",
                                 "mask")}  # fmt: skip
        with torch.no_grad():
            for _ in range(STEPS_PER_WORLD):
                dist = torch.distributions.Categorical(logits=actor(obs))
                action = dist.sample()
                reward, done, nxt, active = worlds.step(action)
                for key, value in (("obs", obs), ("action", action),
                                   ("logp", dist.log_prob(action)), ("value", values(obs)),
                                   ("reward", reward), ("done", done), ("next", values(nxt)),
                                   ("mask", active.float())):  # fmt: skip
                    batch[key].append(value)
                obs = worlds.observe()
            b = {k: torch.stack(v) for k, v in batch.items()}  # [T, E, n, ...]
            advantage = torch.zeros_like(b["reward"])
            running = torch.zeros_like(b["reward"][0])
            for t in reversed(range(STEPS_PER_WORLD)):
                delta = b["reward"][t] + 0.99 * (1 - b["done"][t]) * b["next"][t] - b["value"][t]
                running = delta + 0.99 * 0.9 * (1 - b["done"][t]) * running
                advantage[t] = running
            target = advantage + b["value"]
        flat = {k: v.reshape(-1, *v.shape[2:]) for k, v in b.items()}
        flat["advantage"], flat["target"] = advantage.reshape(-1, n), target.reshape(-1, n)
        rows = flat["obs"].shape[0]
        for _ in range(EPOCHS):
            for idx in torch.randperm(rows).split(math.ceil(rows / MINIBATCHES)):
                dist = torch.distributions.Categorical(logits=actor(flat["obs"][idx]))
                ratio = (dist.log_prob(flat["action"][idx]) - flat["logp"][idx]).exp()
                adv, mask = flat["advantage"][idx], flat["mask"][idx]
                clipped = torch.min(ratio * adv, ratio.clamp(0.8, 1.2) * adv)
                value_loss = (values(flat["obs"][idx]) - flat["target"][idx]) ** 2
                loss = (-clipped + value_loss - 0.01 * dist.entropy()) * mask
                loss = loss.sum() / mask.sum().clamp_min(1.0)
                adam.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(params, 1.0)
                adam.step()
        steps += STEPS_PER_WORLD * envs
    return steps / (time.perf_counter() - start)


def dqn_floor(world: str, envs: int, seconds: float) -> float:
    """Env steps per second of the plain DQN loop (module doc) for ``seconds``."""
    worlds = FloorWorlds(world, envs)
    obs = worlds.observe()[:, 0]
    width, capacity = obs.shape[-1], 2000
    net, target = _mlp(width, 4, 0), _mlp(width, 4, 0)
    target.load_state_dict(net.state_dict())
    adam = torch.optim.Adam(net.parameters(), lr=1e-3)
    memory = {
        "obs": torch.zeros(capacity, width), "action": torch.zeros(capacity, dtype=torch.int64),
        "reward": torch.zeros(capacity), "done": torch.zeros(capacity),
        "next": torch.zeros(capacity, width),
    }  # fmt: skip
    stored, updates, steps, start = 0, 0, 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        with torch.no_grad():
            greedy = net(obs).argmax(-1)
        explore = torch.rand(envs) < 0.2
        action = torch.where(explore, torch.randint(4, (envs,)), greedy)
        reward, done, nxt, _ = worlds.step(action[:, None])
        slots = torch.arange(stored, stored + envs) % capacity
        for key, value in (("obs", obs), ("action", action), ("reward", reward[:, 0]),
                           ("done", done[:, 0]), ("next", nxt[:, 0])):  # fmt: skip
            memory[key][slots] = value
        stored += envs
        obs = worlds.observe()[:, 0]
        steps += envs
        if stored >= 128:
            idx = torch.randint(min(stored, capacity), (128,))
            with torch.no_grad():
                bootstrap = target(memory["next"][idx]).max(-1).values
                goal = memory["reward"][idx] + 0.95 * (1 - memory["done"][idx]) * bootstrap
            q = net(memory["obs"][idx]).gather(-1, memory["action"][idx, None])[:, 0]
            loss = ((q - goal) ** 2).mean()
            adam.zero_grad()
            loss.backward()
            adam.step()
            updates += 1
            if updates % 25 == 0:
                target.load_state_dict(net.state_dict())
    return steps / (time.perf_counter() - start)


# -- the table -------------------------------------------------------------------------------


def rows(envs: list[int]) -> list[tuple]:
    """(learner, world, E, config builder, floor or None) of every row."""
    out = []
    for e in envs:
        out.append(("ippo", "simple_3", e, lambda n, e=e: ppo_config("ippo", "simple_3", e, n),
                    lambda s, e=e: ppo_floor("simple_3", e, False, s)))  # fmt: skip
        if e == 1:
            zoo = lambda n: ppo_config("ippo", "simple_3", 1, n, pettingzoo=True)  # noqa: E731
            out.append(("ippo, PettingZoo env", "simple_3", 1, zoo, None))
        out.append(("ippo", GENERATED, e, lambda n, e=e: ppo_config("ippo", GENERATED, e, n),
                    lambda s, e=e: ppo_floor(GENERATED, e, False, s)))  # fmt: skip
        out.append(("mappo", "fleet_3", e, lambda n, e=e: ppo_config("mappo", "fleet_3", e, n),
                    lambda s, e=e: ppo_floor("fleet_3", e, True, s)))  # fmt: skip
        out.append(("dqn", "simple_3", e, lambda n, e=e: dqn_config("dqn", "simple_3", e, n),
                    lambda s, e=e: dqn_floor("simple_3", e, s)))  # fmt: skip
        out.append(("dqn", GENERATED, e, lambda n, e=e: dqn_config("dqn", GENERATED, e, n),
                    lambda s, e=e: dqn_floor(GENERATED, e, s)))  # fmt: skip
        for agent in ("vdn", "qmix"):
            out.append((agent, "fleet_3", e, lambda n, a=agent, e=e: dqn_config(a, "fleet_3", e, n),
                        None))  # fmt: skip

        def build(n: int, e: int = e) -> TrainConfig:
            return TrainConfig(agent="tabular", map="simple_3", envs=e, episodes=n, max_steps=100,
                               quiet=True, plot=False)  # fmt: skip

        out.append(("tabular", "simple_3", e, build, None))
    return out


def one_row(row: str, scale: float) -> float:
    """The learned rate of the row ``LEARNER,WORLD,E`` of :func:`rows`."""
    learner, world, e = row.split(",")
    for name, where, envs, build, _ in rows([int(e)]):
        if (name, where, envs) == (learner, world, int(e)) and build is not None:
            return learned_rate(build(max(20, int(scale * 40 * envs ** (2 / 3)))))[0]
    raise SystemExit(f"bench_learners: no row {row!r}")


def against(args) -> None:
    """``--against``: this checkout and another in turn, one fresh process a run."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    here = str(Path(__file__).resolve().parents[1])
    checkouts = {"this checkout": here, "other": str(Path(args.against).resolve())}
    print(machine())
    print(f"row {args.row}, learned env steps/s, {args.rounds} rounds in turn")
    for round_ in range(1, args.rounds + 1):
        cells = []
        for name, path in checkouts.items():
            env = {**os.environ, "PYTHONPATH": path}
            out = subprocess.run(
                [sys.executable, __file__, "--row", args.row, "--scale", str(args.scale)],
                capture_output=True, text=True, env=env, check=True,
            )  # fmt: skip
            cells.append(f"{name} {float(out.stdout.split()[-1]):,.0f}")
        print(f"round {round_}: " + ", ".join(cells), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", default="1,16,256", help="comma-separated E values")
    parser.add_argument("--scale", type=float, default=1.0, help="multiply every budget")
    parser.add_argument("--floor-seconds", type=float, default=4.0)
    parser.add_argument("--row", help="LEARNER,WORLD,E: time that row's learner only")
    parser.add_argument("--against", help="another checkout to time in turn (with --row)")
    parser.add_argument(
        "--rounds",
        type=int,
        default=3,
        help="runs of each row (the table: the medians; --against: each checkout)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.against:
        if not args.row:
            raise SystemExit("bench_learners: --against needs --row")
        against(args)
        return
    if args.row:
        print(f"{one_row(args.row, args.scale):.1f}")
        return
    envs = [int(e) for e in args.envs.split(",")]
    print(machine())
    print(f"torch {torch.__version__}, one compute thread; each cell the median of "
          f"{args.rounds} rounds, the learner's run and its floor in turn")  # fmt: skip
    print()
    print("| learner | world | E | learned env steps/s | floor env steps/s | x floor |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for learner, world, e, build, floor in rows(envs):
        if build is None:
            print(f"| {learner} | {world} | {e} | not built | - | - |")
            continue
        episodes = max(20, int(args.scale * 40 * e ** (2 / 3)))
        rates, floors = [], []
        for _ in range(args.rounds):  # in turn: a drift of the machine hits both alike
            rates.append(learned_rate(build(episodes))[0])
            if floor is not None:
                floors.append(floor(args.floor_seconds))
        rate = float(np.median(rates))
        floor_cell, ratio = "-", "-"
        if floors:  # the median of each round's ratio: each pair ran side by side
            floor_cell = f"{float(np.median(floors)):,.0f}"
            ratio = f"{float(np.median([f / r for f, r in zip(floors, rates)])):.2f}"
        print(f"| {learner} | {world} | {e} | {rate:,.0f} | {floor_cell} | {ratio} |", flush=True)


if __name__ == "__main__":
    main()
