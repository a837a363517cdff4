"""Sources whose layouts differ in robot count (docs/RULES.md section 10.7): a generator's
robot range (``:r2-4``) or a list of maps of several counts. The world has the most robots;
a level with fewer has the others absent. Checked against the same layout played alone, by
the compiled fleet tables, and through every adapter."""

from __future__ import annotations

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

import warehouse
from warehouse import generate_map
from warehouse.layouts import GeneratorSource, LayoutSourceError, layout_source

RANGE = "generated:6-7x6-7:p3:w0.1:r2-4"


@pytest.mark.slow
def test_a_robot_range_reads_back_and_draws_every_count():
    source = layout_source(RANGE)
    assert source.spec == RANGE and layout_source(source.spec) == source
    table = {"rows": "6-7", "cols": [6, 7], "pieces": 3, "walls": 0.1, "robots": [2, 4]}
    assert layout_source(table) == source
    assert (source.n_robots, source.robot_range) == (4, (2, 4))
    assert layout_source("generated:6x6:p2:r3").robot_range == (3, 3)
    counts = [source.layout(level).n_robots for level in range(60)]
    assert set(counts) == {2, 3, 4}
    for level in range(12):  # each level is generate_map's map of its own drawn counts
        layout = source.layout(level, "test")
        rows, cols = layout.shape
        again = generate_map(rows, cols, 3, layout.n_robots, 0.1, source.seed(level, "test"))
        assert again.rows == layout.rows and again.name == layout.name


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("generated:6x6:p2:r0", "robots must be integers >= 1"),
        ("generated:6x6:p2:r4-2", "robots range 4-2 is empty"),
        ("generated:6x6:p2:r2-x", "robots must be N or LOW-HIGH"),
        ("generated:3x3:p4:r1-5", "need 10"),
    ],
)
def test_bad_robot_ranges_get_one_clear_error(spec, message):
    with pytest.raises(LayoutSourceError, match=message):
        layout_source(spec)


def test_the_world_has_the_most_robots():
    world = warehouse.World.of(layouts=RANGE)
    assert (world.n_robots, world.robot_range) == (4, (2, 4))
    assert warehouse.World.of(layouts=["simple_3", "fleet_3"]).n_robots == 3
    with pytest.raises(ValueError, match="n_robots=3 is fewer than the layouts' 4"):
        warehouse.World.of(layouts=RANGE, n_robots=3)
    padded = warehouse.World.of(layouts=["fleet_3"], n_robots=5)  # robot slots: 2 absent
    assert (padded.n_robots, padded.robot_range, padded.layout.n_robots) == (5, (3, 5), 3)
    assert warehouse.World.of(**padded.options()) == padded
    assert padded.replace(layouts=RANGE).n_robots == 4
    assert isinstance(GeneratorSource((5, 5), (5, 5), (1, 1), robots=2).robots, tuple)


def _absent_levels(count: int) -> list[int]:
    """Seeds whose first drawn level has fewer robots than the source's most."""
    env = warehouse.parallel_env(layouts=RANGE)
    found = []
    for seed in range(200):
        env.reset(seed=seed)
        if len(env.agents) < 4:
            found.append(seed)
        if len(found) == count:
            return found
    raise AssertionError("the range drew no small level")


def test_a_level_with_absent_robots_plays_as_its_layout_alone():
    """The padded world (rules over a slot of 4 robots) against the layout's own 2- or
    3-robot env on the compiled fleet tables: every present robot's observation, reward,
    flags, info and text rendering agree step by step; the absent robots never appear."""
    rng = np.random.default_rng(0)
    compared = 0
    for seed in _absent_levels(4):
        env = warehouse.parallel_env(layouts=RANGE, max_steps=60, render_mode="ansi")
        obs, infos = env.reset(seed=seed)
        alone = warehouse.parallel_env(map=env.layout, max_steps=60, render_mode="ansi")
        assert alone.backend == "table"  # the fleet tables: not the rules' padded path
        obs_b, infos_b = alone.reset(seed=seed)
        assert env.agents == alone.agents == alone.possible_agents[: len(env.agents)]
        assert len(env.possible_agents) == 4
        while env.agents:
            for agent in env.agents:
                np.testing.assert_array_equal(obs[agent], obs_b[agent])
                for key in ("position", "carrying", "blocked", "bumped", "steps"):
                    assert np.array_equal(infos[agent][key], infos_b[agent][key]), key
            assert env.render() == alone.render()  # the grid and each present robot's line
            actions = {a: int(rng.integers(4)) for a in env.agents}
            obs, rewards, term, trunc, infos = env.step(actions)
            obs_b, rewards_b, term_b, trunc_b, infos_b = alone.step(actions)
            assert (rewards, term, trunc) == (rewards_b, term_b, trunc_b)
            assert set(obs) == set(obs_b)
            compared += 1
        assert not alone.agents
    assert compared > 100


@pytest.mark.parametrize("finished", ["leave", "stay"])
def test_the_pettingzoo_api_test_passes_with_a_robot_range(finished):
    env = warehouse.parallel_env(layouts=RANGE, finished=finished)
    with pytest.warns(UserWarning, match="not all possible_agents"):  # absent robots, by design
        parallel_api_test(env, num_cycles=300)


def test_an_episode_with_absent_robots_resumes_from_its_snapshot():
    seed = _absent_levels(1)[0]
    env = warehouse.parallel_env(layouts=RANGE, finished="stay", max_steps=40)
    env.reset(seed=seed)
    rng = np.random.default_rng(1)
    for _ in range(5):
        env.step({a: int(rng.integers(4)) for a in env.agents})
    snapshot = env.snapshot()
    other = warehouse.parallel_env(layouts=RANGE, finished="stay", max_steps=40)
    obs_b, _ = other.reset(options={"snapshot": snapshot})
    assert other.agents == env.agents and other.layout.name == env.layout.name
    while env.agents:
        actions = {a: int(rng.integers(4)) for a in env.agents}
        obs, rewards, *_ = env.step(actions)
        obs_b, rewards_b, *_ = other.step(actions)
        assert rewards == rewards_b
        for agent in obs:
            np.testing.assert_array_equal(obs[agent], obs_b[agent])


def test_the_vector_env_equals_pettingzoo_envs_on_a_robot_range():
    """World i of the vector env against a PettingZoo env seeded seed + i (the same level
    draw): the present robots' rows agree; the absent robots' rows are zero, reward 0."""
    n = 6
    vec = warehouse.vector_env(n, layouts=RANGE, max_steps=30, autoreset_mode="disabled")
    obs, infos = vec.reset(seed=10)
    envs = [warehouse.parallel_env(layouts=RANGE, max_steps=30) for _ in range(n)]
    single = [env.reset(seed=10 + i)[0] for i, env in enumerate(envs)]
    assert [len(env.agents) for env in envs] == infos["robots"].tolist()
    assert len(set(infos["robots"].tolist())) > 1
    rng = np.random.default_rng(2)
    for _ in range(30):
        for i, env in enumerate(envs):
            k = env.layout.n_robots
            assert not obs[i, k:].any()
            for agent in single[i]:
                np.testing.assert_array_equal(obs[i, env.possible_agents.index(agent)],
                                              single[i][agent])  # fmt: skip
        actions = rng.integers(4, size=(n, 4))
        obs, reward, terminated, truncated, infos = vec.step(actions)
        for i, env in enumerate(envs):
            k = env.layout.n_robots
            assert not reward[i, k:].any()
            if not env.agents:
                continue
            single[i], rewards, term, trunc, _ = env.step(
                {a: int(actions[i, env.possible_agents.index(a)]) for a in env.agents}
            )
            for agent, value in rewards.items():
                assert reward[i, env.possible_agents.index(agent)] == np.float32(value)
            if not env.agents:
                assert terminated[i] or truncated[i]
                assert truncated[i] == any(trunc.values())
        if all(not env.agents for env in envs):
            break


def test_a_list_of_maps_given_robots_resumes_with_its_own_robot_counts():
    """A list of maps whose robot counts come from ``with_robots`` (the file's name, another
    count): a snapshot resumes on the level the env played, not the file of that name."""
    one, two = warehouse.load_map("simple_3"), warehouse.load_map("simple_3").with_robots(2)
    for maps in ([two, two], [one, two]):
        env = warehouse.parallel_env(layouts=maps, max_steps=30, finished="stay")
        for seed in range(4):
            env.reset(seed=seed)
            env.step({a: warehouse.DOWN for a in env.agents})
            other = warehouse.parallel_env(layouts=maps, max_steps=30, finished="stay")
            other.reset(options={"snapshot": env.snapshot()})
            assert other.agents == env.agents and other.layout.n_robots == env.layout.n_robots
            obs, *_ = env.step({a: warehouse.RIGHT for a in env.agents})
            again, *_ = other.step({a: warehouse.RIGHT for a in other.agents})
            for agent in obs:
                np.testing.assert_array_equal(obs[agent], again[agent])
