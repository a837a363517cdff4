"""The batched TorchRL env's own ``step_and_maybe_reset`` against TorchRL's: a collector over
each gives the same batches, entry for entry, and the same env state after them."""

from __future__ import annotations

import types

import numpy as np
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.envs import EnvBase

from trainers import TrainConfig
from trainers.engines import ppo
from trainers.worlds import make_world

FLEET_MAP = "SG.\nSP.\n"

WORLDS = {
    # one robot on the compiled tables: random walks reach the goal at different steps
    "one robot": dict(agent="ippo", map="simple_1", envs=8, max_steps=40),
    # a fleet on a map of 2 x 3 cells (robots leave the grid at the goal: a world goes on
    # while a robot has left), with the world state MAPPO's critic reads
    "fleet": dict(agent="mappo", map=FLEET_MAP, envs=4, max_steps=40, mixing_state="world"),
    # a level each episode, drawn by the prioritised curriculum
    "curriculum": dict(
        agent="ippo", layouts="generated:4x4:p1:w0", observation="agnostic",
        observation_max="4x4:p1", envs=4, max_steps=8, curriculum="plr",
    ),
}  # fmt: skip


def _collect(name: str, torchrls: bool, folder) -> tuple[list, dict]:
    settings = dict(WORLDS[name])
    if settings.get("map") == FLEET_MAP:
        (folder / "fleet.txt").write_text(FLEET_MAP)
        settings["map"] = str(folder / "fleet.txt")
    config = TrainConfig(**settings, hidden=8, frames_per_batch=128, episodes=100, quiet=True)
    world = None if config.layouts else make_world(config)
    env, learner = ppo.build_batched(config, world)
    if torchrls:  # TorchRL's own step, step_mdp, any_done, reset and merge
        env.__dict__["step_and_maybe_reset"] = types.MethodType(EnvBase.step_and_maybe_reset, env)
    collector = Collector(
        env,
        learner.policy,
        frames_per_batch=128,
        total_frames=-1,
        track_traj_ids=False,
        auto_register_policy_transforms=False,
    )
    for sampler in learner.samplers:  # the sampled actions' stream, past the collector's probe
        sampler.manual_seed(0)
    batches = []
    for batch in collector:
        batches.append(batch.clone())
        if len(batches) == 8:
            break
    return batches, env.snapshot()


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(WORLDS))
def test_the_collected_batches_are_torchrls(name, tmp_path):
    ours, our_state = _collect(name, False, tmp_path)
    theirs, their_state = _collect(name, True, tmp_path)
    done = torch.cat([b.get(("next", "done")) for b in theirs], dim=1)  # [E, T, 1]
    some = done.any(0) & ~done.all(0)
    assert some.sum() >= 3, "steps that ended the episodes of some worlds and not of others"
    if name == "fleet":
        robot_done = torch.cat([b.get(("next", "robot", "done")) for b in theirs], dim=1)
        assert (robot_done.any(-2) & ~done).any(), "a robot had left a world that went on"
    for t, (a, b) in enumerate(zip(ours, theirs)):
        assert set(a.keys(True, True)) == set(b.keys(True, True)), t
        for key in b.keys(True, True):
            assert torch.equal(a.get(key), b.get(key)), (t, key)
    _same_state(our_state, their_state, "snapshot")


def _same_state(ours, theirs, where: str) -> None:
    """Equal snapshots: the worlds' arrays, the last output's entries, the levels' draws."""
    if isinstance(theirs, dict):
        assert set(ours) == set(theirs), where
        for key in theirs:
            _same_state(ours[key], theirs[key], f"{where}.{key}")
    elif isinstance(theirs, torch.Tensor):
        assert torch.equal(ours, theirs), where
    elif isinstance(theirs, np.ndarray):
        assert np.array_equal(ours, theirs), where
    else:
        assert ours == theirs, where
