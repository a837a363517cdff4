"""Team learners on layouts of several robot counts (docs/RULES.md section 10.7): the
batched worlds mask the absent robots, the episode log does not wait for them, a run resumes
exactly, and held-out levels of every count are graded against their own team optima."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import warehouse
from trainers import TrainConfig
from trainers.engines.batched_env import BatchedEnv
from trainers.engines.episode_log import EpisodeLog, StepArrays
from trainers.heldout import evaluate_layouts, heldout_layouts
from trainers.keys import GROUP
from trainers.network import with_robot_ids
from trainers.training import train
from trainers.worlds import ManyMapsSpec
from warehouse.episodes import run_episode
from warehouse.layouts import layout_source

from .helpers import extended_run_equals_whole

RANGE = "generated:4-5x5:p1-2:w0.1:r1-3"
FIELDS = dict(layouts=RANGE, observation="agnostic", observation_max="5x5:p2")


@pytest.mark.slow
def test_the_batched_worlds_mask_the_robots_a_level_lacks():
    """Each world's mask is its level's robot count (read from the stepper's own layout),
    and an absent robot's observation row is zero, over many episode starts."""
    config = TrainConfig(agent="qmix", envs=6, max_steps=6, **FIELDS)
    env = BatchedEnv(ManyMapsSpec.of(config))
    assert env.robots == 3
    td = env.reset()
    counts = set()
    rng = np.random.default_rng(0)
    starts = 0
    for _ in range(40):
        mask, obs = td[GROUP, "mask"].numpy(), td[GROUP, "observation"].numpy()
        for w in range(6):
            k = env._world.layout_of(w).n_robots
            counts.add(k)
            if env._world.state.steps[w] == 0:  # an episode's start: the level's robots act
                assert mask[w].tolist() == [i < k for i in range(3)]
                starts += 1
            assert not mask[w, k:].any() and not obs[w, k:].any()
        td.set((GROUP, "action"), torch.from_numpy(rng.integers(0, 4, (6, 3))))
        td = env.step_and_maybe_reset(td)[1]
    assert starts > 12
    assert counts == {1, 2, 3}


def test_an_episode_ends_at_the_goal_without_its_absent_robots():
    """The episode log of a 3-robot world playing a 1-robot level: robot 0 reaches the goal
    at step 2, robots 1 and 2 never act; the episode reached the goal (and did not when
    robot 0 was cut by the step limit)."""
    log = EpisodeLog(members=2, robots=3, limit=5)
    finishing = np.zeros((2, 2, 3), dtype=bool)
    finishing[1, :, 0] = True
    terminated = finishing.copy()
    terminated[1, 1, 0] = False  # member 1: truncated
    steps = StepArrays(
        reward=np.ones((2, 2)),
        done=np.array([[False, False], [True, True]]),
        finishing=finishing,
        terminated=terminated,
        carrying=np.zeros((2, 2, 3), dtype=np.int64),
        epsilon=np.zeros((2, 2)),
    )
    ended = dict(log.consume(steps))
    assert ended[0].reached_goal and not ended[1].reached_goal


def test_held_out_levels_of_every_count_are_graded_as_their_own_layouts():
    """A network with robot ids (robot 0 always right, 1 down, 2 left) graded on test levels
    of 1 to 3 robots: each row is the episode the same policy plays in the layout's own env
    (no absent robots), graded against the layout's own team optimum."""

    class ByRobot(torch.nn.Module):
        def forward(self, x):
            q = torch.zeros(x.shape[0], 4)
            q[:, warehouse.RIGHT] = x[:, -3]
            q[:, warehouse.DOWN] = x[:, -2]
            q[:, warehouse.LEFT] = x[:, -1]
            return q

    config = TrainConfig(agent="qmix", agent_id=True, max_steps=20, **FIELDS)
    layouts = heldout_layouts(layout_source(RANGE), "test", 12)
    assert {layout.n_robots for layout in layouts} == {1, 2, 3}
    report = evaluate_layouts(ByRobot(), config, layouts)
    moves = [warehouse.RIGHT, warehouse.DOWN, warehouse.LEFT]
    for layout, row in zip(layouts, report["layouts"]):
        env = warehouse.parallel_env(map=layout, max_steps=20)
        episode = run_episode(env, lambda e, obs: {a: moves[int(a[-1])] for a in obs})
        assert row["robots"] == layout.n_robots
        assert row["return"] == episode.total_return
        assert row["result"] == (episode.result.value if episode.result else episode.why)
        assert row["optimum"] == warehouse.solve(layout).total_return
    for k, grades in report["by_robots"].items():
        rows = [row for row in report["layouts"] if row["robots"] == int(k)]
        assert grades["episodes"] == len(rows)
        assert grades["results"] == {
            r: sum(row["result"] == r for row in rows) for r in {row["result"] for row in rows}
        }


@pytest.mark.slow
@pytest.mark.parametrize("agent", ["qmix", "mappo"])
def test_a_team_learner_on_a_robot_range_resumes_exactly(tmp_path, agent):
    fields = dict(agent=agent, envs=4, batch_size=32, hidden=16, max_steps=20,
                  checkpoint_every=8, quiet=True, plot=False, **FIELDS)  # fmt: skip
    if agent == "qmix":
        fields.update(update_every=4, buffer_size=200)
    else:
        fields.update(frames_per_batch=64)
    whole = extended_run_equals_whole(fields, tmp_path, short=8, total=16)
    graded = json.loads((whole / "summary.json").read_text())["validation"]
    by_robots = graded["by_robots"]  # the validation levels' grades per robot count
    assert set(by_robots) == {"1", "2", "3"}
    assert sum(g["episodes"] for g in by_robots.values()) == graded["episodes"] == 100
    shares = [g["optimal_fraction"] * g["episodes"] for g in by_robots.values()]
    assert sum(shares) == pytest.approx(graded["optimal_fraction"] * 100)


def test_levels_played_by_their_optimal_plans_are_graded_optimal():
    """A network that looks up each robot's action in the team solver's plan of its layout
    (recorded in a world of the run's 3 robots, robot ids appended) is graded optimal on every test
    level of 1, 2 and 3 robots: the robots a level lacks are not asked to reach the goal."""
    config = TrainConfig(agent="qmix", agent_id=True, max_steps=20, **FIELDS)
    table: dict[bytes, int] = {}
    clash: set[bytes] = set()
    layouts = heldout_layouts(layout_source(RANGE), "test", 12)
    for layout in layouts:
        env = warehouse.parallel_env(layouts=[layout], n_robots=3, observation="agnostic",
                                     observation_max="5x5:p2", max_steps=20)  # fmt: skip
        obs, _ = env.reset(seed=0)
        for step in warehouse.solve(layout).actions:
            step = step if isinstance(step, tuple) else (step,)
            for agent in env.agents:
                i = env.possible_agents.index(agent)
                x = with_robot_ids(torch.as_tensor(obs[agent])[None], 3, torch.tensor([i]))
                key = x.numpy().tobytes()
                clash |= {key} if table.get(key, step[i]) != step[i] else set()
                table[key] = int(step[i])
            obs, *_ = env.step({a: int(step[env.possible_agents.index(a)]) for a in env.agents})
    assert not clash

    class Plans(torch.nn.Module):
        def forward(self, x):
            q = torch.zeros(x.shape[0], 4)
            for row, values in zip(x, q):
                values[table[row.numpy().tobytes()]] = 1.0
            return q

    report = evaluate_layouts(Plans(), config, layouts)
    assert set(report["by_robots"]) == {"1", "2", "3"}
    assert report["optimal_fraction"] == 1.0 and report["delivered_fraction"] == 1.0


def test_the_torchrl_wrapper_fills_the_robots_a_level_lacks():
    """The trainers' PettingZooWrapper on an env of a robot range passes TorchRL's
    ``check_env_specs``, and at each episode's start its mask is the level's robots."""
    from torchrl.envs.utils import check_env_specs

    from trainers.engines.wrapper import make_env

    world = warehouse.parallel_env(layouts=RANGE, max_steps=8, **{
        k: v for k, v in FIELDS.items() if k != "layouts"})  # fmt: skip
    env = make_env(world, 0)
    check_env_specs(env)
    for seed in range(6):
        td = env.reset(seed=seed)
        k = world.layout.n_robots
        assert td[GROUP, "mask"].tolist() == [i < k for i in range(3)]
        assert not td[GROUP, "observation"][k:].any()


@pytest.mark.slow
def test_robot_slots_are_not_a_training_setting_and_watching_plays_the_grades_world(tmp_path):
    """``n_robots`` beside ``layouts`` is refused in one line (the run trains its layouts'
    robots); ``warehouse evaluate --render ansi`` replays each level in the world the grade
    played it in (a level of one robot in a run of three: the network's input width)."""
    from trainers.cli import Watch, evaluate_layouts_run
    from trainers.config import ConfigError

    with pytest.raises(ConfigError, match="leave n_robots unset"):
        TrainConfig(agent="qmix", n_robots=4, **FIELDS).validate()
    run = train(TrainConfig(agent="vdn", envs=2, episodes=4, max_steps=10, quiet=True,
                            plot=False, out=str(tmp_path / "r"), **FIELDS)).run_dir  # fmt: skip
    lines = list(evaluate_layouts_run(run, RANGE, "test", 12, watch=Watch(render="ansi")))
    assert sum(line.startswith("-- generated-") for line in lines) == 12
