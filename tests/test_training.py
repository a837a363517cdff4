"""Training runs end to end: run files, the command line, and learning for real."""

from __future__ import annotations

import csv
import json
import math
import os
import pickle
import subprocess
import sys

import pytest
import torch

from trainers import TrainConfig, train

TINY = dict(map="simple_1", episodes=6, buffer_size=300, batch_size=32, max_steps=100, quiet=True)
CLI = [sys.executable, "-m", "warehouse"]


def run_cli(*args, timeout=600):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def metrics(run_dir):
    with open(os.path.join(run_dir, "metrics.csv"), newline="") as handle:
        return list(csv.DictReader(handle))


def test_cli_train_and_evaluate_smoke(tmp_path):
    out = tmp_path / "run"
    done = run_cli(
        "train",
        *sum(([f"--{k.replace('_', '-')}", str(v)] for k, v in TINY.items() if k != "quiet"), []),
        "--out",
        str(out),
        "--quiet",
    )
    assert done.returncode == 0, done.stderr
    assert "dqn (30-50-4) on simple_1" in done.stdout and "run directory" in done.stdout
    assert done.stderr == "", "no warnings or log lines leak to the user"
    for name in (
        "config.json",
        "metrics.csv",
        "checkpoint.pt",
        "learning_curve.png",
        "summary.json",
    ):
        assert (out / name).is_file(), name
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "map",
        "vision",
        "episodes",
        "seed",
        "env_steps",
        "wall_time_s",
        "network_layers",
        "greedy",
        "optimal",
    ):
        assert key in summary
    assert summary["network_layers"] == [30, 50, 4]
    assert set(summary["greedy"]) >= {"return", "steps", "pieces", "reached_goal", "result"}
    assert summary["greedy"]["result"] in (
        "failed",
        "partially performed",
        "suboptimally performed",
        "optimally performed",
    )
    assert summary["optimal"] == {"return": 188.0, "steps": 12, "min_steps_all_pieces": 12}
    config = json.loads((out / "config.json").read_text())
    assert config["config"]["lr"] == 0.005 and config["seed"] == 0
    assert config["versions"]["torchrl"] and config["versions"]["pettingzoo"]
    assert "git_commit" in config
    rows = metrics(out)
    assert [int(r["episode"]) for r in rows] == list(range(1, 7))
    assert list(rows[0]) == [
        "episode",
        "return",
        "steps",
        "pieces",
        "reached_goal",
        "epsilon",
        "mean_loss",
        "env_steps",
        "wall_s",
    ]

    shown = run_cli("evaluate", str(out), "--render", "ansi", "--gif", str(tmp_path / "a.gif"))
    assert shown.returncode == 0, shown.stderr
    assert "episode 1:" in shown.stdout and "optimum 188 in 12 steps" in shown.stdout
    assert "step 0: robot_0 carries 0" in shown.stdout
    assert (tmp_path / "a.gif").read_bytes()[:6] == b"GIF89a"


def test_no_learning_before_the_memory_is_full(tmp_path):
    result = train(TrainConfig(**TINY, out=str(tmp_path / "r")))
    rows = metrics(result.run_dir)
    summary = result.summary
    assert summary["updates"] == summary["env_steps"] - 300 + 1
    for row in rows:
        if int(row["env_steps"]) < 300:
            assert math.isnan(float(row["mean_loss"])) and float(row["epsilon"]) == 1.0
    assert any(not math.isnan(float(r["mean_loss"])) for r in rows)


def test_updates_per_step_multiplies_updates(tmp_path):
    one = train(TrainConfig(**TINY, out=str(tmp_path / "one"))).summary
    two = train(TrainConfig(**TINY, updates_per_step=2, out=str(tmp_path / "two"))).summary
    assert one["updates"] == one["env_steps"] - 299
    assert two["updates"] == 2 * (two["env_steps"] - 299)


@pytest.mark.parametrize(
    "changes",
    [
        {"target": "hard", "target_interval": 10, "double": True},
        {"target": "soft", "tau": 0.1},
        {"truncation_as_terminal": True, "frames_per_batch": 1},
        {"map": "fleet_3", "max_steps": 40},
        {"vision": 0, "pieces_array": False},
    ],
)
def test_options_run_end_to_end(tmp_path, changes):
    result = train(TrainConfig(**{**TINY, **changes}, out=str(tmp_path / "r")))
    assert len(metrics(result.run_dir)) == TINY["episodes"]
    assert result.summary["greedy"]["result"]


def test_fleet_shares_one_network(tmp_path):
    result = train(
        TrainConfig(**{**TINY, "map": "fleet_3", "max_steps": 30}, out=str(tmp_path / "f"))
    )
    assert result.summary["network_layers"] == [4 * 9 + 4 + 2, 50, 4]
    data = torch.load(result.run_dir / "checkpoint.pt", weights_only=True)
    assert data["network"]["0.weight"].shape == (50, 42)


def test_tensorboard_logging_through_torchrl(tmp_path):
    result = train(TrainConfig(**TINY, tensorboard=True, out=str(tmp_path / "tb")))
    events = [
        f
        for _, _, files in os.walk(result.run_dir)
        for f in files
        if f.startswith("events.out.tfevents")
    ]
    assert events


def test_existing_run_is_never_overwritten(tmp_path):
    out = tmp_path / "r"
    train(TrainConfig(**TINY, out=str(out)))
    before = (out / "metrics.csv").read_bytes()
    done = run_cli("train", "--map", "simple_1", "--episodes", "1", "--out", str(out))
    assert done.returncode == 2 and "already holds a run" in done.stderr
    assert (out / "metrics.csv").read_bytes() == before


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--lr", "0"], "lr must be a number in (0.0, inf), got 0.0"),
        (["train", "--gamma", "2"], "gamma must be a number in [0.0, 1.0]"),
        (["train", "--vision", "4"], "vision must be 0 or a positive odd integer"),
        (["train", "--target", "magic"], "target must be one of none, hard, soft"),
        (["train", "--map", "atlantis"], "map: atlantis: no such map file or bundled map"),
        (["train", "--config", "/nonexistent.toml"], "cannot read the config file"),
        (["train", "--batch-size", "20000"], "batch_size (20000) must not exceed buffer_size"),
        (["evaluate", "/nonexistent"], "no such checkpoint file"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, message):
    done = run_cli(*args)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], done.stderr


def test_toml_config_and_precedence(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(
        'map = "simple_1"\nepisodes = 3\nbuffer_size = 200\nbatch_size = 16\n'
        "max_steps = 60\nlr = 0.01\n"
    )
    out = tmp_path / "r"
    done = run_cli("train", "--config", str(path), "--lr", "0.02", "--out", str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    config = json.loads((out / "config.json").read_text())["config"]
    assert (config["map"], config["episodes"], config["lr"]) == ("simple_1", 3, 0.02)
    path.write_text("colour = 3\n")
    done = run_cli("train", "--config", str(path))
    assert done.returncode == 2 and "unknown config field 'colour'" in done.stderr


def test_evaluate_refuses_truncated_foreign_and_malicious_files(tmp_path):
    result = train(TrainConfig(**TINY, out=str(tmp_path / "r")))
    good = (result.run_dir / "checkpoint.pt").read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good[: len(good) // 2])
    foreign = tmp_path / "foreign.pt"
    torch.save([1, 2, 3], foreign)
    marker = tmp_path / "pwned"

    class Exploit:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    malicious = tmp_path / "malicious.pt"
    with open(malicious, "wb") as handle:
        pickle.dump(Exploit(), handle)
    torch_malicious = tmp_path / "malicious_zip.pt"
    torch.save({"format": "warehouse-checkpoint", "x": Exploit()}, torch_malicious)
    marker.unlink(missing_ok=True)
    for path, message in [
        (truncated, "truncated or corrupt checkpoint"),
        (foreign, "not a warehouse checkpoint"),
        (malicious, "refused to load"),
        (torch_malicious, "refused to load"),
    ]:
        done = run_cli("evaluate", str(path))
        assert done.returncode == 2, (path, done.stderr)
        assert message in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert not marker.exists(), "the crafted checkpoint's code must not run"


@pytest.mark.parametrize("map_name", ["simple_1", "simple_3", "complex_2", "complex_4"])
def test_tabular_agent_reaches_the_optimum(tmp_path, map_name):
    result = train(TrainConfig(agent="tabular", map=map_name, out=str(tmp_path / "t"), quiet=True))
    assert result.summary["greedy"]["result"] == "optimally performed"
    assert result.summary["greedy"]["return"] == result.summary["optimal"]["return"]


def test_dqn_learns_simple_1_optimally_within_the_thesis_schedule(tmp_path):
    result = train(
        TrainConfig(map="simple_1", vision=3, seed=0, out=str(tmp_path / "d"), quiet=True)
    )
    assert result.summary["episodes"] == 500
    assert result.summary["greedy"]["result"] == "optimally performed"
    assert result.summary["greedy"]["return"] == 188.0
