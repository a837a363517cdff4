"""Training runs end to end: run files, the command line, and learning for real."""

from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys

import pytest
import torch

import warehouse
from trainers import TrainConfig, load_agent, train
from trainers.runs.checkpoint import CheckpointError

from .helpers import TINY, tiny_flags
from .helpers import read_metrics as metrics

CLI = [sys.executable, "-m", "warehouse"]


def run_cli(*args, timeout=600):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, timeout=timeout)


def collected(env_steps: int, frames_per_batch: int = 10) -> int:
    """Env steps collected by the end of the batch in which the last episode ended."""
    return math.ceil(env_steps / frames_per_batch) * frames_per_batch


@pytest.mark.slow
def test_cli_train_and_evaluate_smoke(tmp_path, cli):
    out = tmp_path / "run"
    done = run_cli(
        "train",
        *tiny_flags(plot=True),
        "--out",
        str(out),
        "--quiet",
    )
    assert done.returncode == 0, done.stderr
    assert "dqn (30-50-4) on simple_1" in done.stdout and "run directory" in done.stdout
    # no log lines leak to the user; the one warning is that 6 episodes are short for the
    # thesis's exploration schedule (trainers/schedule.py::schedule_fit)
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "warehouse: warning: --episodes 6 is short for this schedule: epsilon ends at"
    ), done.stderr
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
        "robot_blocks",
        "wall_s",
    ]

    # the evaluation in this process (the entry point is proven above)
    code, shown, err = cli("evaluate", out, "--render", "ansi", "--gif", tmp_path / "a.gif")
    assert code == 0, err
    assert "episode 1:" in shown and "optimum 188 in 12 steps" in shown
    assert "step 0: robot_0 carries 0" in shown
    assert (tmp_path / "a.gif").read_bytes()[:6] == b"GIF89a"


@pytest.mark.slow
def test_no_learning_before_the_memory_is_full(tmp_path):
    result = train(TrainConfig(**TINY, out=str(tmp_path / "r")))
    rows = metrics(result.run_dir)
    summary = result.summary
    assert summary["updates"] == collected(summary["env_steps"]) - 300 + 1
    for row in rows:
        if int(row["env_steps"]) < 300:
            assert math.isnan(float(row["mean_loss"])) and float(row["epsilon"]) == 1.0
    assert any(not math.isnan(float(r["mean_loss"])) for r in rows)


@pytest.mark.slow
def test_updates_per_step_multiplies_updates(tmp_path):
    one = train(TrainConfig(**TINY, out=str(tmp_path / "one"))).summary
    two = train(TrainConfig(**TINY, updates_per_step=2, out=str(tmp_path / "two"))).summary
    assert one["updates"] == collected(one["env_steps"]) - 299
    assert two["updates"] == 2 * (collected(two["env_steps"]) - 299)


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
@pytest.mark.slow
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
    assert data["network"]["w1"].shape == (1, 42, 50), "one network for the three robots"
    assert load_agent(result.run_dir).kind == "pettingzoo"
    import warehouse

    team = warehouse.solve("fleet_3")  # graded against the team optimum, not one robot's
    optimal = result.summary["optimal"]
    assert (optimal["return"], optimal["robots"], optimal["makespan"]) == (
        team.total_return,
        3,
        team.makespan,
    )
    greedy = result.summary["greedy"]
    expected = warehouse.classify_episode(
        "fleet_3", [greedy["reached_goal"]] * 3, greedy["pieces"], greedy["steps"],
        team_return=greedy["return"],
    ) if greedy["reached_goal"] else warehouse.TaskResult.FAILED  # fmt: skip
    assert greedy["result"] == expected.value


@pytest.mark.parametrize("engine", ["pettingzoo", "batched"])
@pytest.mark.slow
def test_tensorboard_logs_episodes_loss_q_values_and_td_error(tmp_path, engine):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    result = train(TrainConfig(**TINY, engine=engine, tensorboard=True, out=str(tmp_path / "tb")))
    folders = {root for root, _, files in os.walk(result.run_dir)
               if any(f.startswith("events.out.tfevents") for f in files)}  # fmt: skip
    assert len(folders) == 1
    events = EventAccumulator(folders.pop())
    events.Reload()
    tags = set(events.Tags()["scalars"])
    for name in ("return", "steps", "pieces", "epsilon", "mean_loss", "updates"):
        assert f"episode/{name}" in tags, name
    assert {"learning/loss", "learning/mean_q", "learning/td_error"} <= tags
    returns = [e.value for e in events.Scalars("episode/return")]
    assert returns == [float(r["return"]) for r in metrics(result.run_dir)]
    for loss, error in zip(events.Scalars("learning/loss"), events.Scalars("learning/td_error")):
        assert error.value <= math.sqrt(loss.value) * (1 + 1e-4), "mean |d| <= sqrt(mean d^2)"


def test_existing_run_is_never_overwritten(tmp_path, cli):
    out = tmp_path / "r"
    train(TrainConfig(**TINY, out=str(out)))
    before = (out / "metrics.csv").read_bytes()
    code, _, err = cli("train", "--map", "simple_1", "--episodes", "1", "--out", out)
    assert code == 2 and "already holds a run" in err
    assert (out / "metrics.csv").read_bytes() == before


@pytest.mark.parametrize(
    "args, message",
    [
        (["train", "--lr", "0"], "lr must be a number in (0.0, inf), got 0.0"),
        (["train", "--gamma", "2"], "gamma must be a number in [0.0, 1.0]"),
        (["train", "--vision", "4"], "vision must be 0 or a positive odd integer"),
        (["train", "--target", "magic"], "target must be one of none, hard, soft"),
        (["train", "--engine", "gpu"], "engine must be one of pettingzoo, batched"),
        (["train", "--map", "atlantis"], "map: atlantis: no such map file or bundled map"),
        (["train", "--config", "/nonexistent.toml"], "cannot read the config file"),
        (["train", "--batch-size", "20000"], "batch_size (20000) must not exceed buffer_size"),
        (["train", "--agent", "vdn", "--map", "simple_1"], "agent = vdn learns a team value"),
        (["train", "--agent", "tabular", "--double"], "double is not used by agent = tabular"),
        (
            ["train", "--agent", "tabular", "--map", "fleet_corridor"],
            "agent = tabular supports one robot; fleet_corridor has 2",
        ),
        (
            ["train", "--vision", "0", "--no-pieces-array", "--no-position"],
            "the observation is empty",
        ),
        (["evaluate", "/nonexistent"], "no such checkpoint file"),
        (["evaluate", "x", "--episodes", "0"], "--episodes must be at least 1"),
    ],
)
def test_bad_input_exits_2_with_one_line(cli, args, message):
    code, _, err = cli(*args)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], err


def test_toml_config_and_precedence(tmp_path, cli):
    path = tmp_path / "c.toml"
    path.write_text(
        'map = "simple_1"\nepisodes = 3\nbuffer_size = 200\nbatch_size = 16\n'
        "max_steps = 60\nlr = 0.01\n"
    )
    out = tmp_path / "r"
    code, _, err = cli("train", "--config", path, "--lr", "0.02", "--out", out, "--quiet")
    assert code == 0, err
    config = json.loads((out / "config.json").read_text())["config"]
    assert (config["map"], config["episodes"], config["lr"]) == ("simple_1", 3, 0.02)
    path.write_text("colour = 3\n")
    code, _, err = cli("train", "--config", path)
    assert code == 2 and "unknown config field 'colour'" in err
    path.write_text('double = "no"\n')
    code, _, err = cli("train", "--config", path)
    assert code == 2 and "double must be a boolean (true or false), got 'no'" in err


def test_evaluate_refuses_truncated_foreign_and_malicious_files(tmp_path, cli):
    result = train(TrainConfig(**TINY, out=str(tmp_path / "r")))
    good = (result.run_dir / "checkpoint.pt").read_bytes()
    truncated = tmp_path / "truncated.pt"
    truncated.write_bytes(good[: len(good) // 2])
    random_bytes = tmp_path / "random.pt"
    random_bytes.write_bytes(bytes(range(256)) * 8)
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
    text = tmp_path / "notes.pt"
    text.write_text("episode,return\n1,-500\n")  # a text file (it was a traceback)
    for path, message in [
        (text, "not a warehouse checkpoint (not a torch file"),
        (result.run_dir / "metrics.csv", "not a warehouse checkpoint (not a torch file"),
        (truncated, "not a warehouse checkpoint (truncated"),
        (random_bytes, "not a warehouse checkpoint"),
        (foreign, "not a warehouse checkpoint"),
        (malicious, "refused to load"),
        (torch_malicious, "refused to load"),
    ]:
        code, _, err = cli("evaluate", path)
        assert code == 2, (path, err)
        assert message in err and str(path) in err and len(err.strip().splitlines()) == 1, err
    assert not marker.exists(), "the crafted checkpoint's code must not run"


@pytest.mark.parametrize("map_name", ["simple_1", "simple_3", "complex_2", "complex_4"])
@pytest.mark.slow
def test_tabular_agent_reaches_the_optimum(tmp_path, map_name):
    result = train(TrainConfig(agent="tabular", map=map_name, out=str(tmp_path / "t"), quiet=True))
    assert result.summary["greedy"]["result"] == "optimally performed"
    assert result.summary["greedy"]["return"] == result.summary["optimal"]["return"]


@pytest.mark.parametrize(
    "map_name, gamma, grade",
    [
        ("warehouse_10x12", 0.99, "optimally performed"),  # the ceiling is the optimum
        ("warehouse_10x12", 0.95, "partially performed"),  # the ceiling: 4 pieces of 5
        ("generated-7x9-p4", 0.95, None),
        ("generated-10x8-p5", 0.95, None),
    ],
)
@pytest.mark.slow
def test_optimistic_tabular_reaches_the_discounts_ceiling(tmp_path, map_name, gamma, grade):
    if map_name.startswith("generated"):
        size, pieces = map_name.split("-")[1:]
        rows, cols = (int(x) for x in size.split("x"))
        layout = warehouse.generate_map(rows, cols, int(pieces[1:]), walls=0.25, seed=7)
        map_name = str(tmp_path / "m.txt")
        (tmp_path / "m.txt").write_text(warehouse.format_layout(layout))
    config = TrainConfig(agent="tabular", map=map_name, gamma=gamma, out=str(tmp_path / "t"))
    summary = train(config.replace(quiet=True)).summary
    ceiling = warehouse.gamma_ceiling(map_name, gamma)
    assert summary["ceiling"] == ceiling.as_dict()
    assert summary["greedy"]["return"] == ceiling.total_return
    assert summary["greedy"]["result"] == (grade or ceiling.result.value)


def test_tabular_init_switches_between_optimistic_and_zero(tmp_path):
    """Untried entries keep the first value: the most an episode can earn (200 per piece on
    simple_3), or 0 for the plain Q-table (``tabular_init = "zero"``, no replay)."""
    config = TrainConfig(agent="tabular", map="simple_3", episodes=1, max_steps=5, quiet=True)
    tables = {}
    for init in ("optimistic", "zero"):
        run = train(config.replace(tabular_init=init, out=str(tmp_path / init))).run_dir
        data = torch.load(run / "checkpoint.pt", weights_only=True)
        tables[init] = (data["q_table"], data["tried"])
    q, tried = tables["optimistic"]
    assert (q[~tried] == 600.0 / (1 - 0.95)).all() and tried.sum() <= 5
    q, tried = tables["zero"]
    assert (q[~tried] == 0.0).all()


@pytest.mark.slow
def test_dqn_learns_simple_1_optimally_within_the_thesis_schedule(tmp_path):
    result = train(
        TrainConfig(map="simple_1", vision=3, seed=0, out=str(tmp_path / "d"), quiet=True)
    )
    assert result.summary["episodes"] == 500
    assert result.summary["greedy"]["result"] == "optimally performed"
    assert result.summary["greedy"]["return"] == 188.0


@pytest.mark.slow
def test_load_agent_serves_every_kind_and_refuses_what_is_not_one_agent(tmp_path):
    for changes, kind in [({}, "pettingzoo"), ({"engine": "batched"}, "batched")]:
        result = train(TrainConfig(**TINY, **changes, out=str(tmp_path / kind)))
        agent = load_agent(result.run_dir)
        assert agent.kind == kind and agent.config.map == "simple_1"
        assert not (result.run_dir / "learning_curve.png").exists(), "plot = false draws none"
        world = agent.world()
        obs, _ = world.reset()
        assert agent.act(world, obs["robot_0"][None]).shape == (1,)
        actions = agent.act(world, obs)  # the env's own dict, as a PettingZoo user has it
        assert set(actions) == {"robot_0"} and isinstance(actions["robot_0"], int)
        assert actions["robot_0"] == int(agent.act(world, obs["robot_0"][None])[0])
        world.step(actions)
    tab = train(TrainConfig(agent="tabular", map="simple_1", episodes=3, out=str(tmp_path / "t")))
    assert load_agent(tab.run_dir).kind == "tabular"
    from trainers.runs.checkpoint import FORMAT, save_checkpoint

    batch = tmp_path / "batch.pt"
    old = {"format": FORMAT, "version": 1, "agent": "dqn-batched"}  # before "kind"
    torch.save({**old, "specs": [{}, {}]}, batch)
    with pytest.raises(CheckpointError, match="no usable config"):
        load_agent(batch)
    torch.save({**old, "config": TrainConfig().to_dict(), "specs": [{}, {}]}, batch)
    with pytest.raises(CheckpointError, match="a batch of 2 simulations in progress"):
        load_agent(batch)
    save_checkpoint(batch, {"kind": "a2c", "config": TrainConfig().to_dict()})
    with pytest.raises(CheckpointError, match="unknown agent kind 'a2c'"):
        load_agent(batch)
    save_checkpoint(batch, {"config": TrainConfig().to_dict()})
    with pytest.raises(CheckpointError, match="unknown agent kind None"):
        load_agent(batch)


def test_a_run_turns_on_torchs_deterministic_algorithms_warning_only(tmp_path):
    torch.use_deterministic_algorithms(False)
    try:
        train(TrainConfig(**TINY, out=str(tmp_path / "d")))
        assert torch.are_deterministic_algorithms_enabled()
        assert torch.is_deterministic_algorithms_warn_only_enabled()
    finally:
        torch.use_deterministic_algorithms(True, warn_only=True)
