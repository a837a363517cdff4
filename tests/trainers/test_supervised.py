"""The supervised learner (``agent = "supervised"``): its targets against an independent value
iteration over the PettingZoo env, its greedy trials against the env's greedy play, its
settings, and its runs (exact extension, evaluation)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import torch

import warehouse
from tests.trainers.helpers import FOUR_BY_FOUR, metrics_without_wall
from trainers import ConfigError, TrainConfig, load_agent, train
from trainers.engines.supervised import best_actions, level_targets, trial
from trainers.evaluation import greedy_actor, run_greedy_episode

#: Two pieces, walls, a goal in a corner: 3 x 5 free cells x 4 collected sets.
SMALL = "S.#.P\n.P...\n..#.G\n"
AGNOSTIC = warehouse.ObservationConfig(3, kind="agnostic", max_rows=4, max_cols=5, max_pieces=2)
GAMMA = 0.9
SUPERVISED = dict(
    agent="supervised", layouts="generated:4x4:p1:w0", observation="agnostic",
    observation_max="4x4:p1", max_steps=30, hidden=16, batch_size=16, buffer_size=400,
    update_every=2, lr=0.003, activation="relu", quiet=True, plot=False,
)  # fmt: skip


def _key(env: warehouse.WarehouseEnv) -> tuple:
    state = env.state_arrays
    return tuple(state.positions[0, 0]), tuple((state.owner[0] != -1).tolist())


def _value_iteration_over_the_env(layout: warehouse.Layout) -> dict[tuple, dict]:
    """Independently of the compiled tables: every state the robot reaches, found by stepping
    copies of the PettingZoo env, with its observation and its Q* at GAMMA by value
    iteration over that graph."""
    env = warehouse.parallel_env(map=layout, observation="agnostic", observation_max="4x5:p2",
                                 max_steps=10_000)  # fmt: skip
    observations, _ = env.reset(seed=0)
    graph = {}
    frontier = [(env, observations["robot_0"])]
    while frontier:
        world, obs = frontier.pop()
        key = _key(world)
        if key in graph:
            continue
        moves = []
        for action in range(warehouse.N_ACTIONS):
            after = copy.deepcopy(world)
            out, reward, terminated, _, _ = after.step({"robot_0": action})
            ended = terminated["robot_0"]
            moves.append((reward["robot_0"], ended, None if ended else _key(after)))
            if not ended:
                frontier.append((after, out["robot_0"]))
        graph[key] = {"observation": obs, "moves": moves}
    value = dict.fromkeys(graph, 0.0)
    for _ in range(2000):
        q = {k: [r + (0 if end else GAMMA * value[n]) for r, end, n in node["moves"]]
             for k, node in graph.items()}  # fmt: skip
        value = {k: max(v) for k, v in q.items()}
    for k in graph:
        graph[k]["q"] = q[k]
    return graph


def test_the_targets_are_an_independent_value_iteration_over_the_env():
    layout = warehouse.parse_map(SMALL)
    targets = level_targets(layout, AGNOSTIC, GAMMA, "step")
    graph = _value_iteration_over_the_env(layout)
    table = targets.table
    assert len(targets.states) == len(graph), "the same reachable states"
    for i, state in enumerate(targets.states):
        pieces = table.mask[state]
        key = (tuple(table.position[state]), tuple(bool(pieces >> p & 1) for p in range(2)))
        np.testing.assert_allclose(targets.q_star[i], graph[key]["q"], rtol=1e-5, atol=1e-3)
        np.testing.assert_array_equal(targets.observation[i], graph[key]["observation"])


def test_best_actions_break_ties_to_the_lowest_action():
    q = torch.tensor([[1.0, 3.0, 3.0, 0.0], [5.0, 5.0, 5.0, 5.0], [0.0, 0.0, 0.0, 2.0]])
    assert best_actions(q).tolist() == [1, 0, 3]


def test_a_trial_through_the_table_is_the_greedy_episode_in_the_env():
    """The row of a level (the network's greedy trial, played through the compiled table)
    is what greedy play in the PettingZoo env gives, for a network that fails and for Q*
    itself (the optimum)."""
    layout = warehouse.parse_map(SMALL)
    targets = level_targets(layout, AGNOSTIC, GAMMA, "step")
    optimum = warehouse.solve(layout)
    best = trial(targets, targets.q_star, 40)
    assert best.reward.sum() == optimum.total_return and len(best.reward) == optimum.steps
    net = torch.nn.Sequential(torch.nn.Linear(targets.observation.shape[1], 4))
    torch.nn.init.normal_(net[0].weight, generator=torch.Generator().manual_seed(3))
    with torch.no_grad():
        values = net(torch.from_numpy(targets.observation)).numpy()
    steps = trial(targets, values, 40)
    env = warehouse.parallel_env(map=layout, observation="agnostic", observation_max="4x5:p2",
                                 max_steps=40)  # fmt: skip
    greedy = run_greedy_episode(env, greedy_actor(net))
    assert steps.reward.sum() == greedy.total_return
    assert len(steps.reward) == greedy.steps
    assert int(steps.carrying[-1, 0, 0]) == greedy.pieces


def test_supervised_settings_are_checked_and_the_general_preset_serves_it():
    with pytest.raises(ConfigError, match="set layouts"):
        TrainConfig(agent="supervised").validate()
    with pytest.raises(ConfigError, match="eps_min is not used by agent = supervised"):
        TrainConfig(**{**SUPERVISED, "eps_min": 0.1}).validate()
    with pytest.raises(ConfigError, match="piece_motion is not used by agent = supervised"):
        TrainConfig(**{**SUPERVISED, "piece_motion": 0.1}).validate()
    with pytest.raises(ConfigError, match="supervised_loss must be one of values, actions"):
        TrainConfig(**{**SUPERVISED, "supervised_loss": "huber"}).validate()
    with pytest.raises(ConfigError, match="supervised_loss is not used by agent = dqn"):
        TrainConfig(supervised_loss="actions").validate()
    general = TrainConfig.preset("general")
    config = TrainConfig.preset("general", agent="supervised").validate()
    for name in ("network", "hidden", "hidden_layers", "layouts", "episodes", "lr",
                 "buffer_size", "batch_size", "update_every", "observation_max"):  # fmt: skip
        assert getattr(config, name) == getattr(general, name), name
    for name in ("envs", "eps_min", "target", "double"):  # what it does not read
        assert getattr(config, name) == getattr(TrainConfig(), name), name


def test_the_command_line_runs_it_with_the_general_preset(cli, tmp_path):
    code, _, err = cli("train", "--preset", "general", "--agent", "supervised", "--eps-min",
                       "0.1", "--out", tmp_path / "x")  # fmt: skip
    assert code == 2 and "eps_min is not used by agent = supervised" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.parametrize("loss", ["values", "actions"])
def test_a_supervised_run_learns_extends_exactly_and_is_evaluated(loss, tmp_path, cli):
    """Its loss falls (and with the actions loss it solves most validation layouts of the
    tiny generator in 80 levels); a run of 40 episodes extended to
    80 with ``--resume --episodes`` equals a run of 80 (metrics and every tensor); ``evaluate
    --layouts`` grades it on the test split."""
    settings = {**SUPERVISED, "supervised_loss": loss}
    whole = train(TrainConfig(**settings, episodes=80, out=str(tmp_path / "whole")))
    part = train(TrainConfig(**settings, episodes=40, out=str(tmp_path / "part")))
    code, _, err = cli("train", "--resume", part.run_dir, "--episodes", "80")
    assert code == 0, err
    assert metrics_without_wall(part.run_dir) == metrics_without_wall(whole.run_dir)
    a = torch.load(whole.run_dir / "checkpoint.pt", weights_only=True)
    b = torch.load(part.run_dir / "checkpoint.pt", weights_only=True)
    assert all(torch.equal(v, b["network"][k]) for k, v in a["network"].items())
    assert a["training"]["learner"]["updates"] > 0
    summary = whole.summary
    assert summary["engine"] == "supervised" and summary["validation"]["episodes"] > 0
    header, *rows = metrics_without_wall(whole.run_dir)
    assert len(rows) == 80
    losses = [float(row[header.index("mean_loss")]) for row in rows]
    learnt = [x for x in losses if x == x]  # the trials before the first update have none
    assert len(learnt) > 70 and np.mean(learnt[-10:]) < np.mean(learnt[:10]) / 2
    if loss == "actions":  # the argmax is learnt fast: most validation levels solved
        assert summary["validation"]["optimal_fraction"] >= 0.5
    code, out, err = cli("evaluate", whole.run_dir, "--layouts", FOUR_BY_FOUR["layouts"],
                         "--split", "test", "--json")  # fmt: skip
    assert code == 0, err
    graded = json.loads(out)
    assert graded["episodes"] > 0 and 0 <= graded["optimal_fraction"] <= 1
    assert load_agent(whole.run_dir).kind == "supervised"
