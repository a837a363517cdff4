"""The Q-table on E worlds (``--agent tabular --envs E``): E = 1 is the run of before, bit
for bit; E > 1 is the sequential Q-learning of E worlds stepped together, checked against a
loop written here over E PettingZoo envs; it learns, and a killed run resumes exactly."""

from __future__ import annotations

import csv
import hashlib
import json
import os
from pathlib import Path

import numpy as np
import pytest
import torch

import warehouse
from trainers import TrainConfig, train
from trainers.runs.checkpoint import load_checkpoint, previous_path
from warehouse.tables import compile_transitions

from .helpers import read_metrics

GOLDEN = json.loads(
    (Path(__file__).resolve().parents[1] / "data" / "golden" / "tabular_cc4a9e7.json").read_text()
)


def _table(run: Path) -> tuple[np.ndarray, np.ndarray]:
    data = torch.load(run / "checkpoint.pt", weights_only=False)
    return data["q_table"].numpy(), data["tried"].numpy()


@pytest.mark.parametrize("name", sorted(GOLDEN["runs"]))
def test_one_world_is_the_run_of_the_one_world_table(name, tmp_path):
    golden = GOLDEN["runs"][name]
    train(TrainConfig(**golden["settings"], quiet=True, plot=False, out=str(tmp_path)))
    rows = list(csv.DictReader((tmp_path / "metrics.csv").open()))
    for row in rows:
        row.pop("wall_s")
    assert rows == golden["metrics"]
    q, tried = _table(tmp_path)
    assert hashlib.sha256(q.tobytes() + tried.tobytes()).hexdigest() == golden["table_sha256"]


def _reference(settings: dict, worlds: int, total: int) -> tuple[np.ndarray, list[tuple]]:
    """The zero-started Q-table over ``worlds`` PettingZoo envs of the map, stepped together
    world by world with one random stream and one epsilon schedule for ``total`` env steps
    of all worlds, written out here: the final table and, per ended episode in the order
    they end, (return, steps, pieces, reached, epsilon, mean loss). The mean loss follows the
    engine's batches (a batch lasts until ``worlds`` episodes have ended in it; its summed
    squared TD errors over its T x E updates count in every episode running when it began)."""
    env_kwargs = dict(map=settings["map"], max_steps=settings["max_steps"])
    envs = [warehouse.parallel_env(**env_kwargs) for _ in range(worlds)]
    table = compile_transitions(envs[0].layout)  # its numbering of (cell, collected) only
    q = np.zeros((table.n_states, table.n_actions))
    rng = np.random.default_rng(settings["seed"])
    gamma, lr = 0.95, settings["tabular_lr"]
    eps, transitions = 1.0, 0
    started = lambda: transitions >= settings["buffer_size"]  # noqa: E731

    def index(env) -> int:
        state = env.state_arrays
        row, col = state.positions[0, 0]
        collected = int(sum(1 << i for i, o in enumerate(state.owner[0]) if o != -1))
        return table.state_index(int(row), int(col), collected)

    for env in envs:
        env.reset(seed=0)
    states = [index(env) for env in envs]
    returns, steps = [0.0] * worlds, [0] * worlds
    rows: list[tuple] = []
    batches: list[tuple[float, int]] = []  # closed batches: (summed squared errors, updates)
    batch_sum, batch_count, batch_ended = 0.0, 0, 0
    live_from = [0] * worlds  # the first batch each world's running episode counts
    ends: list[tuple[int, int]] = []  # per row: (live_from, the batch it ended in)
    while transitions < total:
        ended = 0
        for e, env in enumerate(envs):
            epsilon = eps if started() else 1.0
            if rng.random() < epsilon:
                action = int(rng.integers(table.n_actions))
            else:
                action = int(q[states[e]].argmax())
            transitions += 1
            _, reward, term, trunc, info = env.step({"robot_0": action})
            r, goal = reward["robot_0"], term["robot_0"]
            steps[e] += 1
            returns[e] += r
            if goal:
                target = r
            else:
                s2 = index(env)
                target = r + gamma * q[s2].max()
            error = target - q[states[e], action]
            q[states[e], action] += lr * error
            batch_sum, batch_count = batch_sum + error * error, batch_count + 1
            if goal or trunc["robot_0"]:
                pieces = info["robot_0"]["carrying"]
                rows.append((returns[e], steps[e], pieces, goal, epsilon))
                ends.append((live_from[e], len(batches)))
                live_from[e] = len(batches) + 1
                ended += 1
                env.reset()
                returns[e], steps[e] = 0.0, 0
                states[e] = index(env)
            else:
                states[e] = s2
        if ended and started():
            eps = max(settings["eps_min"], eps * settings["eps_decay"] ** ended)
        batch_ended += ended
        if batch_ended >= worlds:
            batches.append((batch_sum, batch_count))
            batch_sum, batch_count, batch_ended = 0.0, 0, 0
    losses = []
    for first, last in ends:
        total_sum, count = 0.0, 0
        for part_sum, part_count in batches[first : last + 1]:
            total_sum, count = total_sum + part_sum, count + part_count
        losses.append(total_sum / count if count else float("nan"))
    return q, [(*row, loss) for row, loss in zip(rows, losses)]


@pytest.mark.parametrize("map_name", ["simple_1", "generated-5x6-p2-r1-w0.2-s7"])
def test_several_worlds_are_the_sequential_q_learning_of_the_worlds_stepped_together(
    tmp_path, map_name
):
    settings = dict(map=map_name, max_steps=40, episodes=150, seed=4, buffer_size=100,
                    eps_decay=0.95, eps_min=0.1, tabular_lr=0.5)  # fmt: skip
    worlds = 8  # enough worlds that two share a state in one step (a test of the order)
    result = train(TrainConfig(agent="tabular", tabular_init="zero", envs=worlds, quiet=True,
                               plot=False, out=str(tmp_path), **settings))  # fmt: skip
    total = result.summary["env_steps"]
    q_ref, rows_ref = _reference(settings, worlds, total)
    q, _ = _table(tmp_path)
    rows = read_metrics(tmp_path)
    assert len(rows) == settings["episodes"] <= len(rows_ref)
    for row, (ret, steps, pieces, reached, epsilon, loss) in zip(rows, rows_ref):
        assert float(row["return"]) == ret and int(row["steps"]) == steps
        assert int(row["pieces"]) == pieces and int(row["reached_goal"]) == reached
        assert float(row["epsilon"]) == pytest.approx(epsilon, abs=5e-7)  # 6 digits
        assert float(row["mean_loss"]) == pytest.approx(loss, rel=1e-5, nan_ok=True)
    # the worlds step together: a row's env steps are the steps of all worlds so far
    assert all(int(row["env_steps"]) % worlds == 0 for row in rows)
    # the same env steps of all worlds: the same table, bit for bit
    assert total % worlds == 0 and np.array_equal(q, q_ref)
    assert {r[3] for r in rows_ref} == {True, False}, "both endings seen"
    assert 0 < min(r[4] for r in rows_ref) < 1.0, "the schedule left its random phase"
    assert sum(np.isfinite(r[5]) for r in rows_ref) > 100, "most rows have a mean loss"


def test_several_optimistic_worlds_learn_the_optimum():
    from tempfile import TemporaryDirectory

    with TemporaryDirectory() as out:
        result = train(TrainConfig(agent="tabular", map="simple_3", envs=8, episodes=160,
                                   quiet=True, plot=False, out=out))  # fmt: skip
    assert result.summary["greedy"]["result"] == "optimally performed"
    assert result.summary["changed_settings"]["envs"] == 8


@pytest.mark.slow
def test_a_killed_run_on_several_worlds_resumes_exactly(tmp_path):
    from trainers.training import resume

    config = dict(agent="tabular", map="complex_4", envs=4, episodes=48, checkpoint_every=10,
                  tabular_init="zero", buffer_size=2000, quiet=True, plot=False)  # fmt: skip
    whole = train(TrainConfig(**config, out=str(tmp_path / "whole")))
    part = tmp_path / "part"
    train(TrainConfig(**config, out=str(part)))
    (part / "summary.json").unlink()
    os.replace(previous_path(part / "checkpoint.pt"), part / "checkpoint.pt")
    kept = load_checkpoint(part / "checkpoint.pt")
    assert 30 <= kept["episodes"] < 48 and kept["worlds"]["steps"] != [0, 0, 0, 0]
    resume(part)
    strip = lambda path: [line.split(",")[:8] for line in path.read_text().splitlines()]  # noqa: E731
    assert strip(part / "metrics.csv") == strip(whole.run_dir / "metrics.csv")
    q, tried = _table(part)
    q_whole, tried_whole = _table(whole.run_dir)
    assert np.array_equal(q, q_whole) and np.array_equal(tried, tried_whole)
