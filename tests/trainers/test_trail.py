"""Learners that read their trail (``--trail K``, docs/RULES.md section 10.6): the batched env
carries it, a killed run resumes exactly with it, and the held-out grade reads it too."""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

import warehouse
from trainers import TrainConfig
from trainers.engines.batched_env import BatchedEnv
from trainers.runs.checkpoint import load_checkpoint, previous_path
from trainers.training import resume, train
from trainers.worlds import ManyMapsSpec

from .helpers import FOUR_BY_FOUR, checkpoint_tensors, read_metrics


def _config(out, **changes) -> TrainConfig:
    fields = dict(FOUR_BY_FOUR, envs=4, episodes=40, buffer_size=200, batch_size=32,
                  hidden=16, checkpoint_every=12, trail=3, plot=False, out=str(out))  # fmt: skip
    return TrainConfig(**{**fields, **changes})


def test_the_batched_env_observes_the_trail_of_the_world_package(tmp_path):
    from torchrl.envs.utils import check_env_specs

    check_env_specs(BatchedEnv(ManyMapsSpec.of(_config(tmp_path))))
    env = BatchedEnv(ManyMapsSpec.of(_config(tmp_path)))
    out = env.rollout(12, break_when_any_done=False)
    obs = out.get(("robot", "observation"))  # (E, T, n, D)
    view = 7 * 7
    assert obs.shape[-1] == 4 * view + 1
    # an episode's first step has an empty trail, its second the cell left (brightness 1)
    trail = obs[..., 3 * view : 4 * view].amax(-1)[..., 0]  # (E, T)
    ended = out.get(("next", "done"))[..., 0]  # (E, T)
    first = torch.cat([torch.ones_like(ended[:, :1]), ended[:, :-1]], dim=1)
    assert (trail[first] == 0).all() and first.any()
    second = torch.cat([torch.zeros_like(first[:, :1]), first[:, :-1]], dim=1) & ~first
    assert (trail[second] == 1).all() and second.any()
    plain = BatchedEnv(ManyMapsSpec.of(_config(tmp_path, trail=0)))
    first = plain.reset().get(("robot", "observation"))  # the same levels: the same views
    assert torch.equal(obs[:, 0, ..., : 3 * view], first[..., : 3 * view])
    assert torch.equal(obs[:, 0, ..., -1], first[..., -1])


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["dqn", "ippo"])
def test_a_killed_run_with_a_trail_resumes_exactly(tmp_path, agent):
    whole = train(_ippo_or_dqn(tmp_path / "whole", agent)).run_dir
    killed = train(_ippo_or_dqn(tmp_path / "killed", agent)).run_dir
    (killed / "summary.json").unlink()
    os.replace(previous_path(killed / "checkpoint.pt"), killed / "checkpoint.pt")
    kept = load_checkpoint(killed)
    assert kept["episodes"] < 40 and "trail" in kept["worlds"]
    assert (kept["worlds"]["trail"] >= 0).any(), "worlds in mid-episode, trails in the file"
    resume(killed)
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert strip(read_metrics(killed)) == strip(read_metrics(whole))
    ours, theirs = (checkpoint_tensors(load_checkpoint(run)) for run in (killed, whole))
    assert ours.keys() == theirs.keys()
    for key, value in theirs.items():
        assert torch.equal(ours[key], value), key


def _ippo_or_dqn(out, agent: str) -> TrainConfig:
    if agent == "dqn":
        return _config(out)
    fields = dict(FOUR_BY_FOUR, agent="ippo", envs=4, episodes=40, hidden=16,
                  frames_per_batch=64, batch_size=32, checkpoint_every=12, trail=3,
                  plot=False, out=str(out))  # fmt: skip
    fields.pop("update_every")
    return TrainConfig(**fields)


@pytest.mark.slow
def test_the_held_out_grade_reads_the_trail(tmp_path):
    from trainers.heldout import evaluate_layouts
    from trainers.kinds import load_agent

    run = train(_config(tmp_path / "r", episodes=8)).run_dir
    agent = load_agent(run)
    layouts = warehouse.layout_source(FOUR_BY_FOUR["layouts"]).first(5, "test")
    report = evaluate_layouts(agent.network, agent.config, layouts)
    assert report["episodes"] == 5
    world = agent.world()
    obs, _ = world.reset(seed=0)
    assert obs["robot_0"].shape == (4 * 49 + 1,) and np.all(obs["robot_0"][3 * 49 : 4 * 49] == 0)


@pytest.mark.slow
def test_on_one_map_the_pettingzoo_and_the_batched_engine_give_the_same_run(tmp_path):
    """The PettingZoo env is the B = 1 reference: with a trail the batched engine steps the
    rules (the compiled tables hold no trail) and must write the same run."""
    fields = dict(map="simple_3", observation="agnostic", observation_max="5x5:p3", trail=4,
                  episodes=12, buffer_size=300, batch_size=32, max_steps=60, quiet=True,
                  plot=False)  # fmt: skip
    runs = {}
    for engine in ("pettingzoo", "batched"):
        runs[engine] = train(TrainConfig(**fields, engine=engine, out=str(tmp_path / engine)))
    first, second = (r.run_dir for r in runs.values())
    strip = lambda rows: [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]  # noqa: E731
    assert strip(read_metrics(first)) == strip(read_metrics(second))
    assert runs["pettingzoo"].summary["network_layers"][0] == 4 * 81 + 1
    a, b = (load_checkpoint(run)["network"] for run in (first, second))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_reproduce_with_a_trail_batches_one_world_at_a_time(tmp_path, cli):
    """The batched rules step one world per batch: with a trail, reproduce keeps each
    experiment's seeds together instead of mixing maps (which the rules refuse)."""
    import json

    from trainers.experiments.reproduce import _groups

    pairs = [(3, 0), (3, 1), (8, 0), (8, 1)]
    assert _groups(pairs, 1, None, one_world=True) == [[(3, 0), (3, 1)], [(8, 0), (8, 1)]]
    assert _groups(pairs, 1, None) == [pairs], "without a trail one batch mixes the maps"
    config = tmp_path / "trail.toml"
    config.write_text('observation = "agnostic"\ntrail = 2\n')
    out = tmp_path / "rep"
    code, _, err = cli("reproduce", "--experiments", "3,8", "--seeds", "2", "--episodes", "2",
                       "--jobs", "1", "--config", config, "--out", out)  # fmt: skip
    assert code == 0, err
    results = json.loads((out / "results.json").read_text())
    assert results["settings"]["agent"]["trail"] == 2
    assert [row["simulations"] for row in results["experiments"]] == [2, 2]
