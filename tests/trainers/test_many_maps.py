"""One learner on many maps (``train --layouts``): levels, determinism, resume, held-out grading."""

from __future__ import annotations

import csv
import json
import os

import numpy as np
import pytest
import torch

import warehouse
from trainers import TrainConfig
from trainers.config import ConfigError
from trainers.engines.levels import LevelDraws
from trainers.heldout import evaluate_layouts, heldout_layouts
from trainers.runs.checkpoint import load_checkpoint, previous_path
from trainers.schedule import ThesisSchedule
from trainers.training import resume, train
from warehouse.layouts import TEST_SEED_BASE, layout_source

from .helpers import FOUR_BY_FOUR, assert_member_is_its_run, extended_run_equals_whole

TINY = FOUR_BY_FOUR["layouts"]


def tiny_config(out, **changes) -> TrainConfig:
    """A many-maps run small enough for the suite: 4x4 maps, one piece, 8 worlds."""
    fields = dict(
        FOUR_BY_FOUR,
        envs=8,
        episodes=60,
        buffer_size=300,
        batch_size=32,
        hidden=32,
        checkpoint_every=20,
        out=str(out),
    )
    return TrainConfig(**{**fields, **changes})


def metrics(run_dir) -> list[dict]:
    with open(run_dir / "metrics.csv") as handle:
        rows = list(csv.DictReader(handle))
    for row in rows:
        row.pop("wall_s")
    return rows


def weights(run_dir) -> dict:
    return load_checkpoint(run_dir)["network"]


def test_unlimited_levels_are_training_seeds_never_test_ones_and_a_prefix_of_longer_runs():
    source = layout_source("generated:5-7x5-7:p1-4:w0.2")
    draws = LevelDraws(source, worlds=4, episodes=300, seed=7)
    assert len(set(draws.levels.tolist())) == len(draws.levels) == 300, "one new level each"
    assert (draws.levels < TEST_SEED_BASE).all(), "training levels lie below the test seeds"
    played = [int(layout.name.rsplit("-s", 1)[1]) for layout in draws.layouts]
    assert played == draws.levels.tolist(), "each training level is its own generator seed"
    test = {layout.name for layout in heldout_layouts(source, "test", 200)}
    assert not test & {layout.name for layout in draws.layouts}
    validation = {layout.name for layout in heldout_layouts(source, "validation", 200)}
    assert len(validation) == 200 and not validation & test
    assert not validation & {layout.name for layout in draws.layouts}
    seeds = sorted(int(name.rsplit("-s", 1)[1]) for name in test)
    assert seeds == [TEST_SEED_BASE + i for i in range(200)], "the first 200 test levels"
    longer = LevelDraws(source, worlds=4, episodes=900, seed=7)
    assert np.array_equal(longer.levels[:300], draws.levels), "an extended run keeps its levels"
    assert np.array_equal(draws.next(3), [0, 1, 2]) and np.array_equal(draws.next(2), [3, 4])


def test_a_fixed_level_set_draws_uniformly_from_its_k_levels():
    draws = LevelDraws(layout_source(TINY + ":n5"), worlds=2, episodes=10, seed=0)
    picks = np.concatenate([draws.next(8) for _ in range(50)])
    assert set(picks.tolist()) == set(range(5))
    assert [layout.name for layout in draws.layouts] == [
        layout_source(TINY + ":n5").layout(i).name for i in range(5)
    ]


def test_epsilon_decays_once_per_episode_of_any_world():
    schedule = ThesisSchedule(1, capacity=0, eps_decay=0.9, eps_min=0.0)
    schedule.end_episodes(np.array([3]))
    assert schedule.eps[0] == pytest.approx(0.9**3) and schedule.episodes[0] == 3
    schedule.end_episodes(np.array([0]))
    assert schedule.eps[0] == pytest.approx(0.9**3)


@pytest.mark.slow
def test_a_run_is_deterministic_and_resumes_exactly(tmp_path):
    first = train(tiny_config(tmp_path / "a")).run_dir
    again = train(tiny_config(tmp_path / "b")).run_dir
    assert metrics(first) == metrics(again)
    assert len(metrics(first)) == 60
    for key, value in weights(first).items():
        assert torch.equal(value, weights(again)[key]), key
    # a run of 40 episodes extended to 60 goes exactly as the run of 60
    short = train(tiny_config(tmp_path / "c", episodes=40)).run_dir
    resume(short, episodes=60)
    assert metrics(short) == metrics(first)
    for key, value in weights(first).items():
        assert torch.equal(value, weights(short)[key]), key
    # killed after an earlier checkpoint: the resumed run ends as the uninterrupted one
    killed = train(tiny_config(tmp_path / "k")).run_dir
    (killed / "summary.json").unlink()
    os.replace(previous_path(killed / "checkpoint.pt"), killed / "checkpoint.pt")
    assert load_checkpoint(killed)["episodes"] < 60
    resume(killed)
    assert metrics(killed) == metrics(first)
    for key, value in weights(first).items():
        assert torch.equal(value, weights(killed)[key]), key
    # another seed draws other levels and learns other weights
    other = train(tiny_config(tmp_path / "d", seed=1)).run_dir
    assert metrics(other) != metrics(first)


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["dqn", "qmix"])
def test_a_q_learner_on_batched_copies_of_one_map_resumes_exactly(tmp_path, agent):
    """``envs = 4`` on one map (a fleet: ``fleet_corridor``) without a layout source: one
    learner over four copies of the world, each world's episodes logged, its greedy episode
    graded on the map; killed after a checkpoint, or extended, it ends as the uninterrupted
    run, metrics and weights."""
    fields = dict(map="fleet_corridor", agent=agent, envs=4, update_every=4, episodes=40,
                  buffer_size=200, batch_size=32, hidden=16, max_steps=30,
                  checkpoint_every=12, quiet=True, plot=False)  # fmt: skip
    first = train(TrainConfig(**fields, out=str(tmp_path / "a"))).run_dir
    summary = json.loads((first / "summary.json").read_text())
    assert summary["engine"] == "many-maps" and summary["envs"] == 4
    assert summary["greedy"]["result"] and summary["optimal"]["return"] is not None
    assert [int(r["episode"]) for r in metrics(first)] == list(range(1, 41))
    killed = train(TrainConfig(**fields, out=str(tmp_path / "k"))).run_dir
    (killed / "summary.json").unlink()
    os.replace(previous_path(killed / "checkpoint.pt"), killed / "checkpoint.pt")
    assert load_checkpoint(killed)["episodes"] < 40
    resume(killed)
    short = train(TrainConfig(**{**fields, "episodes": 25}, out=str(tmp_path / "s"))).run_dir
    resume(short, episodes=40)
    for run in (killed, short):
        assert metrics(run) == metrics(first)
        for key, value in weights(first).items():
            assert torch.equal(value, weights(run)[key]), (run, key)


def test_rows_are_stored_per_world_and_updates_follow_update_every(tmp_path):
    run = train(tiny_config(tmp_path / "r", episodes=30, update_every=3)).run_dir
    summary = json.loads((run / "summary.json").read_text())
    stored = summary["env_steps"]  # rows stored: one per world and env step
    rounds = stored // 3 - (300 - 1) // 3  # after every third row once 300 are stored
    assert summary["updates"] == rounds
    state = load_checkpoint(run)["training"]
    assert state["exploration"]["schedule"]["transitions"] == [stored]


def test_held_out_grading_against_each_layouts_optimum():
    """A policy that always moves right, graded by hand against the solver."""

    class Right(torch.nn.Module):
        def forward(self, x):
            q = torch.zeros(x.shape[0], 4)
            q[:, warehouse.RIGHT] = 1.0
            return q

    config = tiny_config("unused")
    layouts = heldout_layouts(layout_source(TINY), "test", 12)
    report = evaluate_layouts(Right(), config, layouts)
    assert report["episodes"] == 12
    optimal = delivered = 0
    ratios = []
    for layout, row in zip(layouts, report["layouts"]):
        env = warehouse.parallel_env(map=layout, max_steps=30)
        env.reset(seed=0)
        total, pieces = 0.0, 0
        while env.agents:
            _, rewards, terms, _, infos = env.step({"robot_0": warehouse.RIGHT})
            total += rewards["robot_0"]
            pieces = infos["robot_0"]["carrying"] if terms["robot_0"] else 0
        best = warehouse.solve(layout)
        assert row["return"] == total and row["optimum"] == best.total_return
        optimal += total == best.total_return
        delivered += pieces == layout.n_pieces
        ratios.append(total / best.total_return)
    assert report["optimal_fraction"] == optimal / 12
    assert report["delivered_fraction"] == delivered / 12
    assert report["return_ratio"] == pytest.approx(np.mean(ratios))


@pytest.mark.slow
def test_bad_many_maps_input_gets_one_line(tmp_path, cli):
    with pytest.raises(ConfigError, match="layouts that vary need observation = agnostic"):
        tiny_config(tmp_path, observation="thesis").validate()
    with pytest.raises(ConfigError, match="beyond observation_max"):
        tiny_config(tmp_path, observation_max="3x3:p1").validate()
    with pytest.raises(ConfigError, match="update_every is read by runs on many maps only"):
        TrainConfig(update_every=4).validate()  # one world: updates follow updates_per_step
    assert TrainConfig(agent="tabular", envs=4).validate().envs == 4  # the Q-table's worlds
    with pytest.raises(ConfigError, match="layouts trains agent = dqn, .* got agent = tabular"):
        TrainConfig(agent="tabular", layouts="simple_1,simple_2").validate()
    with pytest.raises(ConfigError, match="piece_motion is read by runs on many maps only"):
        TrainConfig(envs=4, piece_motion=0.1).validate()
    assert TrainConfig(envs=4, update_every=4).validate().envs == 4  # copies of one map
    with pytest.raises(ConfigError, match="layouts:"):
        tiny_config(tmp_path, layouts="generated:zz").validate()
    run = train(tiny_config(tmp_path / "run", episodes=10)).run_dir
    one_map = tmp_path / "one"
    code, _, err = cli("train", "--map", "simple_1", "--episodes", "2", "--buffer-size", "50",
                       "--batch-size", "10", "--out", one_map, "--quiet")  # fmt: skip
    assert code == 0, err
    for target, args, message in [
        (run, ["--layouts", "simple_3"], "beyond the run's agnostic observation"),
        (run, ["--layouts", "generated:zz"], "--layouts:"),
        (one_map, ["--split", "test"], "trained on one map (simple_1)"),
        (one_map, ["--layouts", TINY], "uses the thesis observation, tied to its map"),
        (tmp_path, ["--envs", "0"], ""),
    ][:4]:
        code, _, err = cli("evaluate", target, *args)
        lines = err.strip().splitlines()
        assert code == 2 and len(lines) == 1 and message in lines[0], err
    thesis = tmp_path / "thesis"
    short = ["--episodes", "2", "--buffer-size", "50", "--batch-size", "10", "--quiet"]
    code, _, err = cli("train", "--layouts", "simple_1", "--envs", "2", *short, "--out", thesis)
    assert code == 0, err
    code, _, err = cli("evaluate", thesis, "--layouts", "complex_2")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "not the map this run trained on" in lines[0]
    code, out, err = cli("evaluate", thesis, "--json")
    assert code == 0 and json.loads(out)["episodes"] == 1, err
    code, _, err = cli("train", "--agent", "supervised", "--layouts", "fleet_3",
                       "--observation", "agnostic")  # fmt: skip
    assert code == 2 and "agent = supervised learns one robot's optimal action values" in err
    code, _, err = cli("train", "--agent", "qmix", "--mixing-state", "world", "--layouts",
                       "fleet_3", "--observation", "agnostic")  # fmt: skip
    assert code == 2 and "mixing_state = 'world' is not built for layout sources" in err
    code, _, err = cli(
        "train",
        "--agent",
        "mappo",
        "--mixing-state",
        "world",
        "--layouts",
        TINY,
        "--observation",
        "agnostic",
    )  # one robot: no world state either
    assert code == 2 and "mixing_state = 'world' is not built for layout sources" in err
    code, _, err = cli("evaluate", run, "--layouts", "fleet_3")  # a one-robot run
    assert code == 2 and "fleet_3 has 3 robot(s); the run trained 1" in err
    code, _, err = cli("train", "--layouts", TINY, "--observation", "agnostic", "--envs", "0")
    assert code == 2 and err.strip() == "warehouse: error: envs must be an integer >= 1, got 0"


def test_held_out_layouts_played_together_are_each_played_as_alone():
    """The evaluation steps every layout in lockstep, one network call for all; a network
    that reads the observation grades each layout as it does when that layout is alone."""
    config = tiny_config("unused")
    layouts = heldout_layouts(layout_source(TINY), "test", 12)
    size = _observation_size(config, layouts[0])
    torch.manual_seed(3)
    net = torch.nn.Sequential(torch.nn.Linear(size, 16), torch.nn.Tanh(), torch.nn.Linear(16, 4))
    together = evaluate_layouts(net, config, layouts)["layouts"]
    alone = [evaluate_layouts(net, config, [layout])["layouts"][0] for layout in layouts]
    assert together == alone
    assert len({(row["steps"], row["return"]) for row in together}) > 3, "different episodes"


def _observation_size(config, layout) -> int:
    env = warehouse.parallel_env(
        map=layout, observation=config.observation, observation_max=config.observation_max,
        vision=config.vision,
    )  # fmt: skip
    return env.observation_space("robot_0").shape[0]


@pytest.mark.slow
def test_a_generalist_is_watched_and_a_map_too_large_is_skipped(tmp_path, cli):
    """``evaluate --layouts FOLDER --render ansi --gif F``: every map that fits is graded and
    shown (its frames among the lines, and in the GIF); one beyond the run's observation is
    named in a note and left out, not a reason to refuse the others."""
    run = train(tiny_config(tmp_path / "run", episodes=10)).run_dir
    folder = tmp_path / "maps"
    folder.mkdir()
    small = [warehouse.generate_map(4, 4, 1, seed=s) for s in (3, 4)]
    for layout in small:
        (folder / f"{layout.name}.txt").write_text(warehouse.format_layout(layout))
    (folder / "big.txt").write_text(warehouse.format_layout(warehouse.load_map("simple_3")))
    gif = tmp_path / "watch.gif"
    code, out, err = cli("evaluate", run, "--layouts", folder, "--render", "ansi", "--gif", gif)
    assert code == 0, err
    assert "note: skipped big is 5x5 with 3 pieces" in out
    assert "2 layouts of" in out and "(test)" not in out  # a list is its own split
    for layout in small:
        assert f"-- {layout.name}" in out  # its frames follow
    frames = out.split(f"-- {small[0].name}", 1)[1]
    assert "G" in frames and "step" in out and gif.exists() and gif.stat().st_size > 0
    code, _, err = cli("evaluate", run, "--layouts", folder, "--json", "--render", "ansi")
    assert code == 2 and "drop --render" in err
    code, out, err = cli("evaluate", run, "--layouts", folder, "--render", "human")  # Agg here
    assert code == 0 and "2 layouts of" in out, err
    assert err.strip().splitlines() == [
        "warehouse: warning: --render human shows nothing: matplotlib's backend is 'agg' (no "
        "display); use --render ansi or --gif FILE, or set MPLBACKEND to a window backend"
    ]


FLEET_LAYOUTS = "generated:4x5:p1-2:r2:w0.1"


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["qmix", "mappo"])
def test_a_team_learner_on_fleet_layouts_extends_exactly_and_is_graded_by_the_team(tmp_path, agent):
    """A layout source of two-robot levels (each world a new level every episode): QMIX (the
    many-maps engine's team rows) and MAPPO (the batched actor-critic, its central critic
    over both robots) train on it; a run extended with ``--resume --episodes`` ends as the
    longer run, metrics and weights; the summary grades the greedy team on validation
    layouts against each one's team optimum."""
    fields = dict(agent=agent, layouts=FLEET_LAYOUTS, observation="agnostic",
                  observation_max="4x5:p2", envs=4, batch_size=32, hidden=16,
                  max_steps=25, checkpoint_every=10, quiet=True, plot=False)  # fmt: skip
    if agent == "qmix":
        fields.update(update_every=4, buffer_size=200)
    else:
        fields.update(frames_per_batch=64)
    whole = extended_run_equals_whole(fields, tmp_path, short=12, total=20)
    summary = json.loads((whole / "summary.json").read_text())
    graded = summary["validation"]
    assert graded["episodes"] == 100 and summary["layouts"] == layout_source(FLEET_LAYOUTS).spec
    validation = heldout_layouts(layout_source(FLEET_LAYOUTS), "validation", 100)
    assert all(layout.n_robots == 2 for layout in validation)
    assert sum(graded["results"].values()) == 100


def test_held_out_fleets_are_graded_against_each_team_optimum_with_robot_ids():
    """A network trained with ``agent_id`` reads its robot's one-hot index at the end of
    each observation: here robot 0 always moves right and robot 1 always down; each layout's
    episode, replayed by hand in the env, and the team solver's optimum are the report's."""

    class ByRobot(torch.nn.Module):
        def forward(self, x):
            q = torch.zeros(x.shape[0], 4)
            q[:, warehouse.RIGHT] = x[:, -2]  # robot 0's one-hot column
            q[:, warehouse.DOWN] = x[:, -1]  # robot 1's
            return q

    config = TrainConfig(agent="qmix", layouts=FLEET_LAYOUTS, observation="agnostic",
                         observation_max="4x5:p2", agent_id=True, max_steps=20)  # fmt: skip
    layouts = heldout_layouts(layout_source(FLEET_LAYOUTS), "test", 8)
    report = evaluate_layouts(ByRobot(), config, layouts)
    for layout, row in zip(layouts, report["layouts"]):
        env = warehouse.parallel_env(map=layout, max_steps=20)
        env.reset(seed=0)
        moves = {"robot_0": warehouse.RIGHT, "robot_1": warehouse.DOWN}
        while env.agents:
            env.step({a: moves[a] for a in env.agents})
        assert row["return"] == sum(env.episode_returns.values())
        assert row["optimum"] == warehouse.solve(layout).total_return


@pytest.mark.slow
@pytest.mark.parametrize(
    ("agent", "levels", "envs", "extra"),
    [
        ("dqn", "generated:4x4:p1:w0", 2, {"buffer_size": 200, "batch_size": 16}),
        ("ippo", "generated:4x4:p1:w0:n10", 1, {"frames_per_batch": 24, "hidden": 16}),
        ("dqn", "generated:4x4:p1:w0", 1, {"buffer_size": 200, "piece_motion": 0.2}),
    ],
    ids=["dqn, a new level each episode, two worlds", "ippo, ten levels", "moving pieces"],
)
def test_a_member_of_a_batch_on_a_layout_source_trains_as_its_run_alone(
    tmp_path, agent, levels, envs, extra
):
    """Three seeds on a layout source as one batch of the batched engine (S x E worlds, each
    member's levels and moving pieces from its own stream; members leave as they finish):
    each member's episodes, env steps and validation grade are its ``warehouse train
    --layouts`` run's, its weights to float rounding; the members play levels of their own."""
    from trainers.engines.batched import SimulationSpec, train_simulations
    from trainers.worlds import ManyMapsSpec

    config = TrainConfig(
        **{**FOUR_BY_FOUR, "layouts": levels, "envs": envs, "update_every": envs},
        agent=agent, episodes=14, plot=False, **extra,
    )  # fmt: skip
    specs = [SimulationSpec(ManyMapsSpec.of(config.replace(seed=s)), s) for s in (0, 1, 2)]
    # the batch's config with another step limit: each member's world (its spec) decides
    # its episodes and its validation grade, as the docstring of train_simulations says
    results = {r.spec.seed: r for r in train_simulations(specs, config.replace(max_steps=3))}
    assert sorted(results) == [0, 1, 2]
    for seed, result in results.items():
        alone = train(config.replace(seed=seed, out=str(tmp_path / str(seed))))
        assert_member_is_its_run(result, alone.run_dir, alone.summary["validation"])
    steps = [[r.steps for r in results[s].rows] for s in (0, 1, 2)]
    assert steps[0] != steps[1] != steps[2], "each member its own levels and moves"


def test_a_batch_refuses_what_it_cannot_train_as_the_runs_alone():
    """A curriculum scores its levels in the many-maps engine's learn step (one simulation),
    and a world whose collect rule is not the config's would meet networks of another action
    count: a batch refuses both by name instead of training something else."""
    from trainers.engines.batched import SimulationSpec, train_simulations
    from trainers.worlds import ManyMapsSpec, WorldSpec

    plr = TrainConfig(**FOUR_BY_FOUR, curriculum="plr", episodes=2)
    specs = [SimulationSpec(ManyMapsSpec.of(plr.replace(seed=s)), s) for s in (0, 1)]
    with pytest.raises(ValueError, match="a curriculum trains one simulation"):
        train_simulations(specs, plr)
    config = TrainConfig(episodes=2, collect="action")
    with pytest.raises(ValueError, match="collects as the config does"):
        train_simulations([SimulationSpec(WorldSpec("simple_1"), 0)], config)


def test_members_leaving_keep_the_pool_and_draw_from_their_own_streams():
    """The pool of a batch on a layout source is every member's levels one after the other;
    members that stay keep it (no level generated again, each world's layout ids valid) and
    draw what they would have drawn in the larger batch, from streams of their own."""
    from trainers.engines.levels import MemberLevels

    source = layout_source(TINY)
    pool = [LevelDraws(source, 2, 6, seed) for seed in (10, 11, 12)]
    levels = MemberLevels(pool, worlds=2)
    assert levels.offsets == [0, 6, 12] and len(levels.layouts) == 18
    kept = levels.for_members([0, 2])
    assert kept.layouts is levels.layouts and kept.offsets == [0, 12]
    # worlds 0-1 are member 0's, 2-3 member 2's (in the kept batch's numbering)
    drawn = kept.next(4, np.arange(4))
    expected = MemberLevels([LevelDraws(source, 2, 6, s) for s in (10, 11, 12)], worlds=2)
    alone = expected.next(6, np.arange(6))  # the larger batch: members 0, 1, 2
    assert drawn.tolist() == [alone[0], alone[1], alone[4], alone[5]]
    assert levels.members[0].cursor == 0, "the larger batch's streams are left as they were"
    # a source of five fixed levels: one shared copy of the pool, the draws from each
    # member's generator
    fixed = layout_source(TINY + ":n5")
    shared = MemberLevels([LevelDraws(fixed, 2, 6, seed) for seed in (10, 11, 12)], worlds=2)
    assert shared.offsets == [0, 0, 0] and len(shared.layouts) == 5
    kept = shared.for_members([1])
    own = LevelDraws(fixed, 2, 6, 11)
    assert kept.next(2, np.arange(2)).tolist() == own.next(2).tolist()
    untouched = LevelDraws(fixed, 2, 6, 11).rng.bit_generator.state
    assert shared.members[1].rng.bit_generator.state == untouched, "its own copy drew"
