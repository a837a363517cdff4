"""``train_simulations``: S thesis simulations trained together as one batched computation.

The loop is the single-run DQN loop (``trainers.dqn``) with a batch dimension: TorchRL's
``Collector`` steps ``BatchedWarehouseEnv`` with the ensemble policy, the per-simulation
transitions go into one TorchRL replay buffer ``[capacity, S]``, and each update samples a
minibatch per simulation and runs one ``DQNLoss`` call over all of them (``reduction="none"``,
then each simulation's mean, summed: every member gets exactly its own gradient; Adam's
per-parameter update keeps the members independent). A simulation that reaches its episode
count is finished at once: its weights are copied, its greedy episode is run and its result is
handed to ``on_finish``; it keeps stepping with the others but no longer learns.
"""

from __future__ import annotations

import logging
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.modules import QValueModule

import warehouse

from ..checkpoint import CheckpointError, load_latest, previous_path, save_checkpoint
from ..config import TrainConfig
from ..evaluation import run_greedy_episode
from ..factories import make_loss
from .ensemble import EnsembleMLP
from .env import BatchedWarehouseEnv, WorldSpec
from .exploration import EnsembleEpsilonGreedy
from .memory import make_memory

STORED_KEYS = [
    "observation",
    "action",
    ("next", "observation"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
]


@dataclass(frozen=True)
class SimulationSpec:
    """One simulation: a world and a seed (network ``seed``, exploration ``seed + 1``,
    replay sampling ``seed + 2``, as in the single-run trainer)."""

    map: str
    vision: int = 3
    seed: int = 0
    pieces_array: bool = True
    position: bool = True
    tag: str = ""
    """Free label carried into the result (the reproduction puts the experiment id here)."""


@dataclass
class SimulationResult:
    spec: SimulationSpec
    returns: list[float]
    steps: list[int]
    pieces: list[int]
    reached_goal: list[bool]
    epsilon: list[float]
    env_steps: int
    wall_s: float
    greedy: dict
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {
            "spec": self.spec.__dict__,
            "returns": self.returns,
            "steps": self.steps,
            "pieces": self.pieces,
            "reached_goal": self.reached_goal,
            "epsilon": self.epsilon,
            "env_steps": self.env_steps,
            "wall_s": self.wall_s,
            "greedy": self.greedy,
        }


class _Episodes:
    """Per-simulation episode rows from batches ``[T, S]``, up to ``limit`` episodes each."""

    def __init__(self, members: int, limit: int) -> None:
        self.limit = limit
        self.count = np.zeros(members, dtype=np.int64)
        self.env_steps = np.zeros(members, dtype=np.int64)
        self._return = np.zeros(members)
        self._steps = np.zeros(members, dtype=np.int64)
        self.rows: list[list[tuple]] = [[] for _ in range(members)]

    def state(self) -> dict:
        return {
            "count": self.count.tolist(),
            "env_steps": self.env_steps.tolist(),
            "return": self._return.tolist(),
            "steps": self._steps.tolist(),
            "rows": [[list(r) for r in rows] for rows in self.rows],
        }

    def load(self, state: dict) -> None:
        self.count = np.array(state["count"], dtype=np.int64)
        self.env_steps = np.array(state["env_steps"], dtype=np.int64)
        self._return = np.array(state["return"], dtype=float)
        self._steps = np.array(state["steps"], dtype=np.int64)
        self.rows = [[tuple(r) for r in rows] for rows in state["rows"]]

    @property
    def learning(self) -> np.ndarray:
        return self.count < self.limit

    def consume(self, steps) -> list[int]:
        reward = steps.get(("next", "reward"))[..., 0].numpy()
        done = steps.get(("next", "done"))[..., 0].numpy()
        terminated = steps.get(("next", "terminated"))[..., 0].numpy()
        carrying = steps.get(("next", "carrying")).numpy()
        epsilon = steps.get("epsilon")[..., 0].numpy()
        finished = []
        for t in range(reward.shape[0]):
            live = self.count < self.limit
            self.env_steps += live
            self._return += reward[t]
            self._steps += 1
            for i in np.flatnonzero(done[t] & live):
                self.rows[i].append(
                    (
                        float(self._return[i]),
                        int(self._steps[i]),
                        int(carrying[t, i]),
                        bool(terminated[t, i]),
                        float(epsilon[t, i]),
                    )
                )
                self.count[i] += 1
                if self.count[i] == self.limit:
                    finished.append(int(i))
            self._return[done[t]] = 0.0
            self._steps[done[t]] = 0
        return finished


def train_simulations(
    specs: list[SimulationSpec],
    config: TrainConfig,
    on_finish: Callable[[SimulationResult], None] | None = None,
    checkpoint: Path | None = None,
    checkpoint_every: int = 200,
) -> list[SimulationResult]:
    """Train every simulation of ``specs`` with the agent settings of ``config`` (its ``map``,
    ``vision``, ``seed`` and observation switches are ignored: each spec has its own).

    With ``checkpoint``, the whole batch is saved there every ``checkpoint_every`` collector
    batches, and a run that finds the file continues from it exactly (simulations already
    finished are not reported again); the file is removed when every simulation is done.
    Returns the results of the simulations finished in this call."""
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    torch.set_num_threads(1)
    members = len(specs)
    env = BatchedWarehouseEnv(
        [WorldSpec(s.map, s.vision, s.pieces_array, s.position) for s in specs], config.max_steps
    )
    net = EnsembleMLP(env.obs_widths, [s.seed for s in specs], config.hidden)
    value_net = TensorDictSequential(
        TensorDictModule(net, in_keys=["observation"], out_keys=["action_value"]),
        QValueModule(action_space="categorical"),
    )
    exploration = EnsembleEpsilonGreedy(
        [s.seed + 1 for s in specs],
        config.buffer_size,
        config.eps_init,
        config.eps_decay,
        config.eps_min,
    )
    loss, target_updater = make_loss(config, value_net, reduction="none")
    optimiser = torch.optim.Adam(loss.parameters(), lr=config.lr, fused=True)
    memory = make_memory(config.buffer_size, [s.seed + 2 for s in specs])
    episodes = _Episodes(members, config.episodes)
    results: list[SimulationResult | None] = [None] * members
    wall_before, batches = 0.0, 0
    probe_state = exploration.state()
    if checkpoint is not None and Path(checkpoint).exists():
        state = load_latest(Path(checkpoint))
        if state.get("specs") != [s.__dict__ for s in specs]:
            raise CheckpointError(f"{checkpoint}: holds other simulations than this batch")
        net.load_state_dict(state["network"])
        loss.load_state_dict(state["loss"])
        optimiser.load_state_dict(state["optimizer"])
        if target_updater is not None:
            target_updater.counter = int(state["target_counter"])
        probe_state = state["exploration"]
        memory.load_state_dict(state["memory"])
        episodes.load(state["episodes"])
        env.restore_on_next_reset(state["env"])
        wall_before, batches = float(state["wall_s"]), int(state["batches"])
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        collector = Collector(
            env,
            TensorDictSequential(value_net, exploration),
            frames_per_batch=members * config.frames_per_batch,
            total_frames=-1,
            auto_register_policy_transforms=False,
        )
    exploration.load_state(probe_state)  # undo the collector's probing call of the policy
    start = time.perf_counter()

    def save() -> None:
        save_checkpoint(
            Path(checkpoint),
            {
                "agent": "dqn-batched",
                "specs": [s.__dict__ for s in specs],
                "config": config.to_dict(),
                "network": net.state_dict(),
                "loss": loss.state_dict(),
                "optimizer": optimiser.state_dict(),
                "target_counter": getattr(target_updater, "counter", 0),
                "exploration": exploration.state(),
                "memory": memory.state_dict(),
                "episodes": episodes.state(),
                "env": env.snapshot(),
                "wall_s": wall_before + time.perf_counter() - start,
                "batches": batches,
            },
        )

    try:
        for batch in collector:
            batches += 1
            steps = batch.transpose(0, 1)  # [T, S]: time-major, as the storage is written
            stored = steps.select(*STORED_KEYS)
            if config.truncation_as_terminal:
                stored.set(("next", "terminated"), stored.get(("next", "done")).clone())
            before = len(memory)
            memory.extend(stored)
            filled = before + torch.arange(1, steps.shape[0] + 1)
            n_updates = int((filled >= config.buffer_size).sum()) * config.updates_per_step
            _update(
                loss,
                optimiser,
                target_updater,
                memory,
                n_updates,
                config.batch_size,
                torch.from_numpy(episodes.learning),
            )
            for i in episodes.consume(steps):
                results[i] = _finish(
                    specs[i], i, net, episodes, wall_before + time.perf_counter() - start, config
                )
                if on_finish is not None:
                    on_finish(results[i])
            if not episodes.learning.any():
                break
            if checkpoint is not None and batches % checkpoint_every == 0:
                save()
    finally:
        collector.shutdown()
    if checkpoint is not None:
        for path in (Path(checkpoint), previous_path(Path(checkpoint))):
            path.unlink(missing_ok=True)
    return [r for r in results if r is not None]


def _update(loss, optimiser, target_updater, memory, n_updates, batch_size, learning) -> None:
    if n_updates == 0:
        return
    draws = memory.sample(batch_size * n_updates)  # [S, n * B], each row its own memory
    for minibatch in draws.split(batch_size, dim=1):
        values = loss(minibatch)["loss"]
        per_member = values.reshape(values.shape[0], -1).mean(dim=1)
        if not torch.isfinite(per_member[learning]).all():
            bad = torch.nonzero(~torch.isfinite(per_member) & learning).flatten().tolist()
            raise ArithmeticError(f"non-finite loss in simulation(s) {bad}")
        total = torch.where(learning, per_member, torch.zeros_like(per_member)).sum()
        optimiser.zero_grad(set_to_none=True)
        total.backward()
        optimiser.step()
        if target_updater is not None:
            target_updater.step()


def _finish(
    spec: SimulationSpec,
    i: int,
    net: EnsembleMLP,
    episodes: _Episodes,
    wall: float,
    config: TrainConfig,
) -> SimulationResult:
    member = net.member(i)

    def act(world, obs):
        with torch.no_grad():
            return member(torch.as_tensor(obs)).argmax(dim=-1).numpy()

    world = warehouse.parallel_env(
        map=spec.map,
        vision=spec.vision,
        max_steps=config.max_steps,
        n_robots=1,
        pieces_array=spec.pieces_array,
        position=spec.position,
    )
    greedy = run_greedy_episode(world, act).as_dict()
    rows = episodes.rows[i]
    return SimulationResult(
        spec=spec,
        returns=[r[0] for r in rows],
        steps=[r[1] for r in rows],
        pieces=[r[2] for r in rows],
        reached_goal=[r[3] for r in rows],
        epsilon=[r[4] for r in rows],
        env_steps=int(episodes.env_steps[i]),
        wall_s=wall,
        greedy=greedy,
    )
