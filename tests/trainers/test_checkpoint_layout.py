"""One checkpoint layout (version 3) for every engine, and one upgrade from versions 1 and 2.

``tests/data/checkpoints_v1`` holds a 6-episode run of each engine kind written at commit
f66acf0 in layout version 1 (``make_runs.py`` says how), with the metrics and policy of the
same run made uninterrupted to 12 episodes there. Each old run, extended to 12 episodes by
this code, must end as that run did, bit for bit; and every kind this code writes holds the
same top-level entries. A version-2 actor-critic checkpoint (one generator of minibatch
orders, its sampled actions in torch's global generator) resumes as the version-3 one does.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import torch

from tests.data.checkpoints_v1.make_runs import metrics, policy_sha256
from trainers import TrainConfig, load_agent, resume, train
from trainers.runs.checkpoint import (
    VERSION,
    CheckpointError,
    load_checkpoint,
    save_checkpoint,
    upgrade_checkpoint,
)

V1_DIR = Path(__file__).resolve().parents[1] / "data" / "checkpoints_v1"
V1 = json.loads((V1_DIR / "runs_f66acf0.json").read_text())
NEEDS_AVX2 = pytest.mark.skipif(
    torch.backends.cpu.get_cpu_capability() != "AVX2",
    reason="the version-1 runs were recorded with ATen's AVX2 kernels",
)

#: What every checkpoint of a run holds at its top level, whichever engine wrote it.
COMMON = {"format", "version", "kind", "agent", "config", "episodes", "unlogged", "wall_s",
          "training", "worlds"}  # fmt: skip


def _old_run(name: str, tmp_path: Path) -> Path:
    run = tmp_path / name
    shutil.copytree(V1_DIR / "runs" / name, run)
    return run


@pytest.mark.parametrize("name", sorted(V1["runs"]))
def test_a_version_1_checkpoint_loads_upgraded_and_evaluates(name, tmp_path):
    run = _old_run(name, tmp_path)
    raw = torch.load(run / "checkpoint.pt", weights_only=True)
    assert raw["version"] == 1, "the fixture is a version-1 checkpoint"
    data = load_checkpoint(run)
    assert data["version"] == VERSION == 3
    assert set(data) >= COMMON, sorted(COMMON - set(data))
    assert data["episodes"] == V1["short"]
    agent = load_agent(run)  # the greedy policy of the upgraded checkpoint
    world = agent.world()
    observations, _ = world.reset(seed=0)
    actions = agent.act(world, observations)
    assert set(actions) == set(world.agents)


@NEEDS_AVX2
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(V1["runs"]))
def test_a_version_1_run_extended_by_this_code_ends_as_it_would_have(name, tmp_path):
    run = _old_run(name, tmp_path)
    resume(run, episodes=V1["long"])
    expected = V1["runs"][name]
    assert metrics(run) == expected["metrics"]
    assert policy_sha256(run) == expected["policy_sha256"]
    assert torch.load(run / "checkpoint.pt", weights_only=True)["version"] == VERSION


@pytest.mark.parametrize(
    "settings",
    [
        dict(agent="dqn", map="simple_1"),
        dict(agent="dqn", map="simple_1", engine="batched"),
        dict(agent="qmix", map="fleet_corridor", envs=2),
        dict(agent="ippo", map="simple_1", frames_per_batch=40),
        dict(agent="tabular", map="simple_1"),
        dict(agent="dqn", map="simple_1", greedy_every=1),
    ],
    ids=["pettingzoo", "batched", "many-maps", "ppo", "tabular", "greedy-every"],
)
def test_every_engine_writes_the_one_layout(settings, tmp_path):
    on_policy = settings["agent"] in ("ippo", "tabular")
    memory = {} if on_policy else {"buffer_size": 60, "batch_size": 10}
    config = TrainConfig(**settings, **memory, episodes=2, max_steps=20, quiet=True,
                         out=str(tmp_path / "run"))  # fmt: skip
    train(config)
    data = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert data["version"] == VERSION
    assert set(data) >= COMMON, sorted(COMMON - set(data))
    policy = {"q_table", "tried"} if settings["agent"] == "tabular" else {"n_inputs", "network"}
    extra = {"specs", "members", "width"} if settings.get("engine") == "batched" else set()
    extra |= {"selection"} if settings.get("greedy_every") else set()
    assert set(data) == COMMON | policy | extra
    assert data["episodes"] == 2


@pytest.mark.parametrize("agent", ["ippo", "mappo"])
def test_a_version_2_actor_critic_checkpoint_resumes_as_version_3(agent, tmp_path):
    config = TrainConfig(
        agent=agent, map="fleet_corridor", episodes=4, frames_per_batch=30, batch_size=16,
        ppo_epochs=2, hidden=16, max_steps=20, quiet=True,
    )  # fmt: skip
    runs = {}
    for version in (2, 3):
        run = tmp_path / f"v{version}"
        train(config.replace(out=str(run)))
        if version == 2:  # the layout version 2 wrote
            data = torch.load(run / "checkpoint.pt", weights_only=True)
            learner = data["training"]["learner"]
            (generator,), (sampler,) = learner.pop("generators"), learner.pop("samplers")
            learner["generator"], learner["torch_rng"] = generator, sampler
            save_checkpoint(run / "checkpoint.pt", {**data, "version": 2})
            upgraded = load_checkpoint(run)["training"]["learner"]
            assert torch.equal(upgraded["generators"][0], generator)
            assert torch.equal(upgraded["samplers"][0], sampler)
        resume(run, episodes=9)
        runs[version] = run
    assert metrics(runs[2]) == metrics(runs[3])
    assert policy_sha256(runs[2]) == policy_sha256(runs[3])
    assert torch.load(runs[2] / "checkpoint.pt", weights_only=True)["version"] == VERSION == 3


def test_the_upgrade_moves_every_version_1_entry_and_refuses_a_newer_version(tmp_path):
    v1 = {
        "format": "warehouse-checkpoint", "version": 1, "agent": "dqn-many-maps",
        "config": {"agent": "dqn"}, "n_inputs": 3, "network": {"w1": torch.zeros(1, 2, 3)},
        "parts": {"learner": {}}, "env": {"positions": 1}, "episodes": 4, "wall_s": 1.5,
    }  # fmt: skip
    up = upgrade_checkpoint(dict(v1), "old.pt")
    assert up["kind"] == "many-maps" and up["agent"] == "dqn"
    assert up["training"] == {"learner": {}} and up["worlds"] == {"positions": 1}
    assert up["unlogged"] == [] and "parts" not in up and "env" not in up
    ppo = {**v1, "agent": "ippo", "kind": "ppo", "learner": {"actor": 1}, "episodes_log": 2,
           "world": {"rng": 3}}  # fmt: skip
    for key in ("parts", "env"):
        ppo.pop(key)
    up = upgrade_checkpoint(ppo, "old.pt")
    assert up["training"] == {"learner": {"actor": 1}, "episodes": 2}
    assert up["worlds"] == {"rng": 3}
    tabular = {"format": "warehouse-checkpoint", "version": 1, "agent": "tabular",
               "config": {}, "q_table": torch.zeros(2, 4), "rng": {"s": 1},
               "schedule": {"t": 2}, "episodes": 1, "wall_s": 0.1}  # fmt: skip
    up = upgrade_checkpoint(tabular, "old.pt")
    assert up["training"] == {"rng": {"s": 1}, "schedule": {"t": 2}} and up["worlds"] is None
    path = tmp_path / "future.pt"
    save_checkpoint(path, {"kind": "pettingzoo"})
    data = torch.load(path, weights_only=True)
    torch.save({**data, "version": VERSION + 1}, path)
    with pytest.raises(CheckpointError, match=f"version {VERSION + 1}.*reads versions 1 to"):
        load_checkpoint(path)
