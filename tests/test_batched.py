"""The batched engine: one computation for many simulations, identical to separate runs."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torchrl.envs.utils import check_env_specs

import warehouse
from trainers import ConfigError, TrainConfig
from trainers.batched import SimulationSpec, train_simulations
from trainers.batched.ensemble import EnsembleMLP
from trainers.batched.env import BatchedWarehouseEnv, WorldSpec
from trainers.reproduce import ReproduceOptions, reproduce

WORLDS = [
    WorldSpec("simple_3"),
    WorldSpec("complex_4", 0),
    WorldSpec("simple_1", 5),
    WorldSpec("complex_2", 3, pieces_array=False),
]
SMALL = TrainConfig(episodes=10, buffer_size=300, batch_size=32, max_steps=80)


def test_batched_env_specs_and_padding():
    env = BatchedWarehouseEnv(WORLDS, max_steps=30)
    check_env_specs(env)
    assert env.obs_widths == [32, 6, 3 * 25 + 1 + 2, 3 * 9 + 2]
    assert env.observation_spec["observation"].shape == (4, 78)


def test_batched_env_matches_the_pettingzoo_env_world_by_world():
    env = BatchedWarehouseEnv(WORLDS, max_steps=25)
    worlds = [
        warehouse.parallel_env(
            map=w.map,
            vision=w.vision,
            max_steps=25,
            pieces_array=w.pieces_array,
            position=w.position,
        )
        for w in WORLDS
    ]
    td = env.reset()
    for w in worlds:
        w.reset()
    rng = np.random.default_rng(0)
    for _ in range(200):
        actions = torch.as_tensor(rng.integers(0, 4, size=len(WORLDS)))
        td.set("action", actions)
        out = env.step(td)["next"]
        for i, w in enumerate(worlds):
            obs, r, term, trunc, info = w.step({"robot_0": int(actions[i])})
            width = env.obs_widths[i]
            assert torch.equal(out["observation"][i, :width], torch.from_numpy(obs["robot_0"]))
            assert not out["observation"][i, width:].any(), "padding stays zero"
            assert out["reward"][i, 0].item() == r["robot_0"]
            assert out["terminated"][i, 0].item() == term["robot_0"]
            assert out["truncated"][i, 0].item() == trunc["robot_0"]
            assert out["carrying"][i].item() == info["robot_0"]["carrying"]
            if not w.agents:
                w.reset()
        reset = out["done"].clone()
        td = env.reset(out.set("_reset", reset)) if reset.any() else out


def test_ensemble_members_are_independent_networks():
    net = EnsembleMLP([32, 6, 3], [0, 1, 2])
    x = torch.rand(3, 7, 32)
    x[1, :, 6:] = 0
    x[2, :, 3:] = 0
    q = net(x)
    for i, width in enumerate([32, 6, 3]):
        member = net.member(i)
        assert torch.allclose(member(x[i, :, :width]), q[i], atol=1e-6)
    assert not net.w1[1, 6:].any() and not net.w1[2, 3:].any()
    again = EnsembleMLP([6], [1])
    assert torch.equal(again.w1[0], net.w1[1, :6]), "a member's init depends on its seed only"


def test_a_batch_of_k_simulations_equals_k_separate_runs():
    specs = [SimulationSpec("simple_1", 3, seed) for seed in (0, 1, 2)]
    together = train_simulations(specs, SMALL)
    assert [r.spec for r in together] == specs
    for spec, result in zip(specs, together):
        alone = train_simulations([spec], SMALL)[0]
        assert result.returns == alone.returns and result.steps == alone.steps
        assert result.epsilon == alone.epsilon and result.pieces == alone.pieces
        assert result.greedy == alone.greedy and result.env_steps == alone.env_steps
    assert together[0].returns != together[1].returns, "seeds differ"


def test_mixed_maps_and_widths_in_one_batch_give_the_same_episodes():
    specs = [
        SimulationSpec("simple_1", 3, 0),
        SimulationSpec("complex_2", 0, 1),
        SimulationSpec("simple_3", 3, 2),
    ]
    together = train_simulations(specs, SMALL)
    for spec, result in zip(specs, together):
        alone = train_simulations([spec], SMALL)[0]
        assert result.returns == alone.returns and result.greedy == alone.greedy


def test_learning_starts_when_the_memory_is_full():
    result = train_simulations([SimulationSpec("simple_1", 3, 0)], SMALL)[0]
    steps = np.cumsum(result.steps)
    for eps, total in zip(result.epsilon, steps):
        if total < SMALL.buffer_size:
            assert eps == 1.0


def test_reproduce_writes_results_and_resumes(tmp_path):
    options = ReproduceOptions(
        [1, 4],
        seeds=2,
        episodes=8,
        out=tmp_path / "r",
        agent=TrainConfig(buffer_size=200, batch_size=32, max_steps=60),
    )
    lines = []
    results = reproduce(options, progress=lines.append)
    assert lines[-1] == "4 simulations: 0 already finished, 4 to run"
    data = json.loads((tmp_path / "r" / "results.json").read_text())
    assert set(data) >= {"machine", "experiments"}
    first = data["experiments"][0]
    for key in (
        "id",
        "map",
        "vision",
        "simulations",
        "episodes",
        "final_mean_return",
        "final_stderr",
        "mean_time_per_simulation_s",
        "optimally_performed",
        "results",
        "thesis",
    ):
        assert key in first
    assert (first["id"], first["map"], first["vision"], first["simulations"]) == (
        1,
        "simple_1",
        3,
        2,
    )
    assert first["thesis"] == {
        "final_mean_return": 165.4,
        "stderr": 19.2,
        "time_s": 388,
        "note": "",
    }
    assert data["experiments"][1]["thesis"]["note"] == "did not converge"
    assert len(first["results"]) == 2
    for name in ("results.md", "figure_returns.png", "figure_epsilon.png"):
        assert (tmp_path / "r" / name).exists()
    kept = (tmp_path / "r" / "simulations" / "exp1-seed0.json").read_text()
    redo = tmp_path / "r" / "simulations" / "exp4-seed1.json"
    before = json.loads(redo.read_text())
    redo.unlink()
    lines.clear()
    again = reproduce(options, progress=lines.append)
    assert lines[-1] == "4 simulations: 3 already finished, 1 to run"
    assert (tmp_path / "r" / "simulations" / "exp1-seed0.json").read_text() == kept
    assert json.loads(redo.read_text())["returns"] == before["returns"]
    assert (
        again["experiments"][1]["final_mean_return"]
        == results["experiments"][1]["final_mean_return"]
    )
    other = ReproduceOptions([1], seeds=2, episodes=9, out=tmp_path / "r")
    with pytest.raises(ConfigError, match="holds a reproduction with other settings"):
        reproduce(other, progress=lines.append)


def test_reproduce_and_report_command_lines(tmp_path):
    import subprocess
    import sys

    out = tmp_path / "rep"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "warehouse",
            "reproduce",
            "--experiments",
            "3,8",
            "--seeds",
            "2",
            "--episodes",
            "3",
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "| 3 | simple_3 | 3x3 |" in done.stdout and "| 8 | complex_4 | none |" in done.stdout
    notes = tmp_path / "notes.md"
    notes.write_text("Some notes.")
    report = tmp_path / "docs" / "REPRODUCTION.md"
    report.parent.mkdir()
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "warehouse",
            "report",
            f"thesis={out}",
            "--out",
            str(report),
            "--notes",
            str(notes),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    text = report.read_text()
    assert "Some notes." in text and "## thesis" in text and "| 8 | complex_4 | none |" in text
    assert (report.parent / "reproduction" / "thesis" / "figure_returns.png").exists()
    for args, message in [
        (["reproduce", "--experiments", "9"], "experiments must be ids"),
        (["reproduce", "--experiments", "x"], "--experiments must be ids"),
        (["reproduce", "--seeds", "0"], "seeds must be an integer >= 1"),
        (["report", "nolabel"], "LABEL=DIR"),
    ]:
        bad = subprocess.run(
            [sys.executable, "-m", "warehouse", *args], capture_output=True, text=True, timeout=120
        )
        assert bad.returncode == 2 and message in bad.stderr, (args, bad.stderr)
        assert len(bad.stderr.strip().splitlines()) == 1
