"""The world description (``warehouse.World``): one validated value that the env, the vector
env and the solvers take, built by the keyword API from one signature."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import warehouse
from warehouse.world import WORLD_ARGUMENTS, World

SPEC = "generated:5-7x5-7:p1-3:w0.2"


def test_the_keyword_api_and_the_world_give_the_same_env():
    kwargs = dict(map="complex_4", vision=5, max_steps=40, rewards={"bump": -3}, collect="action")
    by_keywords = warehouse.parallel_env(**kwargs)
    by_world = warehouse.parallel_env(world=World.of(**kwargs))
    assert by_keywords.world == by_world.world
    rng = np.random.default_rng(0)
    a, b = by_keywords.reset(seed=1)[0], by_world.reset(seed=1)[0]
    for _ in range(60):
        assert np.array_equal(a["robot_0"], b["robot_0"])
        action = {"robot_0": int(rng.integers(5))}
        a, ra, ta, ua, _ = by_keywords.step(action)
        b, rb, tb, ub, _ = by_world.step(action)
        assert (ra, ta, ua) == (rb, tb, ub)
        if ta["robot_0"] or ua["robot_0"]:
            a, b = by_keywords.reset()[0], by_world.reset()[0]


def test_one_signature_serves_every_factory():
    """The env's arguments are the world's (World.of) and the adapter's own, in the historic
    order; the factories share them, and positional calls keep working."""
    env_names = list(inspect.signature(warehouse.parallel_env).parameters)
    assert env_names[:4] == ["map", "vision", "max_steps", "render_mode"]
    for factory in (warehouse.raw_env, warehouse.env, warehouse.WarehouseEnv):
        names = [n for n in inspect.signature(factory).parameters if n != "self"]
        assert names == env_names
    assert set(WORLD_ARGUMENTS) <= set(env_names)
    vector_names = list(inspect.signature(warehouse.vector_env).parameters)
    assert vector_names[0] == "num_envs"  # a finished robot's reporting is the env's alone
    assert set(WORLD_ARGUMENTS) - {"finished"} <= set(vector_names)
    env = warehouse.parallel_env("simple_1", 0, 20)
    assert env.layout.name == "simple_1" and env.max_steps == 20
    assert env.observation_space("robot_0").shape == (1 + 2,)
    with pytest.raises(TypeError, match="unexpected keyword"):
        warehouse.parallel_env(vison=3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(vision=2), "vision must be 0 or a positive odd integer"),
        (dict(max_steps=0), "max_steps must be a positive integer"),
        (dict(max_steps=10, max_cycles=20), "disagree"),
        (dict(split="holdout"), "split must be"),
        (dict(collect="grab"), "collect must be"),
        (dict(finished="wait"), "finished must be"),
        (dict(piece_motion=-0.1), "piece_motion must be a probability"),
        (dict(rewards={"bonus": 1}), "bad rewards"),
        (dict(layouts="generated:5x5:p1:r3", n_robots=2), "fewer than the layouts' 3"),
        (
            dict(layouts="generated:8x8:p2", observation="agnostic", observation_max="7x7:p3"),
            "beyond",
        ),  # fmt: skip
        (dict(map="warehouse_10x12", observation="agnostic"), "larger than the agnostic"),
    ],
)
def test_a_bad_world_gets_one_error_naming_it(kwargs, message):
    with pytest.raises(ValueError, match=message):
        World.of(**kwargs)
    with pytest.raises(ValueError, match=message):  # the env reports the world's error
        warehouse.parallel_env(**kwargs)


def test_a_world_built_from_its_parts_is_validated_too():
    layout = warehouse.load_map("simple_3")
    with pytest.raises(ValueError, match="max_steps"):
        World(layout, max_steps=-1)
    with pytest.raises(ValueError, match="robots"):
        World(warehouse.load_map("fleet_3"), source=warehouse.layout_source(SPEC))
    with pytest.raises(ValueError, match="not both"):
        warehouse.parallel_env(world=World(layout), vision=5)


def test_a_world_reads_back_and_changes():
    world = World.of(layouts=SPEC, observation="agnostic", piece_motion=0.2, split="test")
    assert World.of(**world.options()) == world
    assert world.replace(max_steps=90).max_steps == 90
    assert world.replace(max_steps=90).source == world.source
    fixed = world.replace(map="simple_3", observation="thesis", piece_motion=0.0)
    assert fixed.source is None and fixed.layout.name == "simple_3" and not fixed.dynamic
    with pytest.raises(TypeError, match="unknown world argument"):
        world.replace(render_mode="ansi")
    assert hash(world) == hash(World.of(**world.options()))  # a cache key


def test_the_draw_is_the_envs_draw():
    """One draw of a level, for every adapter: the env's episodes play world.draw's levels."""
    world = World.of(layouts=SPEC)
    env = warehouse.parallel_env(world=world)
    env.reset(seed=4)
    rng = np.random.default_rng(4)
    for _ in range(10):
        level, layout = world.draw(rng)
        assert env.layout == layout and env.world.level(level) == layout
        env.reset()
    assert world.levels_in() == 1 << 30 and world.with_pool(50).levels_in() == 50
    assert world.pool(3) == [world.level(i) for i in range(3)]


def test_the_solvers_take_a_world():
    world = World.of(map="complex_2", rewards={"energy": -2})
    assert warehouse.solve(world) == warehouse.solve("complex_2", warehouse.Rewards(energy=-2))
    ceiling = warehouse.gamma_ceiling(world.replace(max_steps=60), 0.95)
    assert ceiling == warehouse.gamma_ceiling(
        "complex_2", 0.95, warehouse.Rewards(energy=-2), max_steps=60
    )
    with pytest.raises(warehouse.SolverError, match="each layout has its own optimum"):
        warehouse.solve(World.of(layouts=SPEC))
    with pytest.raises(warehouse.SolverError, match="not both"):
        warehouse.solve(world, collect="action")
    env = warehouse.parallel_env(world=world)
    env.reset()
    assert env.optimum() == warehouse.solve(world).total_return
