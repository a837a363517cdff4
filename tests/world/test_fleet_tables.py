"""The fleet fast path (warehouse/fleet_tables.py) against rules.step, transition by transition."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import warehouse
from tests.helpers import same
from warehouse import MapError, ObservationConfig, Rewards, parse_map, rules
from warehouse.fleet_tables import FleetStepper, fleet_tables

FLEETS = [n for n in warehouse.bundled_maps() if warehouse.load_map(n).n_robots > 1]


@st.composite
def crowded_fleet_maps(draw):
    """Small maps with 2-4 robots, few walls: robots meet, queue, swap and circle often."""
    height, width = draw(st.integers(2, 5)), draw(st.integers(3, 6))
    n_robots = draw(st.integers(2, min(4, height * width - 2)))
    n_pieces = draw(st.integers(0, min(3, height * width - n_robots - 1)))
    cells = height * width
    order = draw(st.permutations(range(cells)))
    grid = [draw(st.sampled_from(".....#")) for _ in range(cells)]
    for cell, char in zip(order, ["G"] + ["S"] * n_robots + ["P"] * n_pieces):
        grid[cell] = char
    try:
        return parse_map(
            "\n".join("".join(grid[r * width : (r + 1) * width]) for r in range(height))
        )
    except MapError:
        assume(False)


def play(layout, backend: str, seed: int, steps: int, **kwargs) -> list:
    """Every reset and step output of an env driven by seeded random actions."""
    env = warehouse.parallel_env(map=layout, backend=backend, **kwargs)
    rng = np.random.default_rng(seed)
    log = [env.reset(seed=seed)]
    for _ in range(steps):
        if not env.agents:
            log.append(env.reset())
            continue
        log.append(env.step({a: int(rng.integers(4)) for a in env.agents}))
        log.append((env.episode_returns, env.state()))
    return log


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(
    layout=crowded_fleet_maps(),
    seed=st.integers(0, 2**16),
    vision=st.sampled_from([0, 3, 5]),
    finished=st.sampled_from(["leave", "stay"]),
    flags=st.tuples(st.booleans(), st.booleans()),
)
@pytest.mark.slow
def test_fast_fleet_env_equals_the_rules_backend(layout, seed, vision, finished, flags):
    options = dict(
        vision=vision,
        finished=finished,
        max_steps=25,
        pieces_array=flags[0],
        position=flags[1],
        rewards={"robot_block": -3.0},
    )
    fast = play(layout, "table", seed, 200, **options)
    slow = play(layout, "rules", seed, 200, **options)
    assert same(fast, slow)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(layout=crowded_fleet_maps(), seed=st.integers(0, 2**16))
@pytest.mark.slow
def test_stepper_equals_rules_step_transition_by_transition(layout, seed):
    """FleetStepper alone against rules.step and rules.observe, including robots that bump,
    block each other and finish, over several episodes."""
    rewards, config, max_steps = Rewards(robot_block=-4.0), ObservationConfig(3), 30
    stepper = FleetStepper(fleet_tables(layout, rewards, config), max_steps)
    state = rules.initial_state(layout)
    rng = np.random.default_rng(seed)
    n = layout.n_robots
    for _ in range(150):
        if not state.active.any():
            state = rules.initial_state(layout)
            stepper.set_state(state)
        before = state.active[0].copy()
        actions = rng.integers(0, 4, size=(1, n))
        state, out = rules.step(layout, state, actions, rewards, max_steps)
        results = stepper.step_one(actions[0].tolist())
        expected_obs = rules.observe(layout, state, config)[0]
        for i in range(n):
            if not before[i]:
                assert results[i] is None
                continue
            reward, terminated, truncated, blocked, bumped, obs, info = results[i]
            assert np.array_equal(obs, expected_obs[i]) and obs.dtype == np.float32
            assert tuple(info["position"]) == tuple(state.positions[0, i])
            assert info["carrying"] == (state.owner[0] == i).sum()
            assert info["steps"] == state.steps[0] and info["blocked"] == out.blocked[0, i]
            assert reward == out.reward[0, i]
            assert (terminated, truncated) == (out.terminated[0, i], out.truncated[0, i])
            assert (blocked, bumped) == (out.blocked[0, i], out.bumped[0, i])
        after = stepper.state
        assert np.array_equal(after.positions, state.positions)
        assert np.array_equal(after.owner, state.owner)
        assert np.array_equal(after.active, state.active)
        assert np.array_equal(after.steps, state.steps)
        robots = np.flatnonzero(before).tolist()
        expected = rules.observe(layout, state, config)[0]
        for i, row in zip(robots, stepper.observe_one(robots)):
            assert row.dtype == np.float32 and np.array_equal(row, expected[i])


@pytest.mark.parametrize("name", FLEETS)
@pytest.mark.parametrize("finished", ["leave", "stay"])
@pytest.mark.slow
def test_bundled_fleets_give_identical_episodes_on_both_backends(name, finished):
    assert warehouse.parallel_env(map=name).backend == "table"  # what users get by default
    fast = play(warehouse.load_map(name), "table", 3, 1500, max_steps=60, finished=finished)
    slow = play(warehouse.load_map(name), "rules", 3, 1500, max_steps=60, finished=finished)
    assert same(fast, slow)


def test_three_robots_circling_all_move_and_a_chain_behind_a_blocked_robot_stops():
    """The two fleet rules whose outcome depends on every robot at once (docs/RULES.md 6)."""
    layout = parse_map("SS.\nSSG")  # robots 0, 1 on the top row, 2, 3 below; goal (1, 2)
    for backend in ("table", "rules"):
        env = warehouse.parallel_env(map=layout, backend=backend)
        env.reset()
        # 1 bumps into the border, 0 pushes into 1, 2 into 0: a chain of refusals; 3 leaves.
        _, _, terms, _, infos = env.step({"robot_0": 3, "robot_1": 0, "robot_2": 0, "robot_3": 3})
        assert [infos[a]["blocked"] for a in env.possible_agents] == [1, 1, 1, 0]
        assert [infos[a]["bumped"] for a in env.possible_agents] == [0, 1, 0, 0]
        assert terms["robot_3"] and env.agents == ["robot_0", "robot_1", "robot_2"]
        with pytest.warns(UserWarning, match="still on the grid"):  # reset as robot_3 left
            env.reset()  # a cycle of four round the 2x2 block: everyone moves
        _, _, _, _, infos = env.step({"robot_0": 3, "robot_1": 1, "robot_3": 2, "robot_2": 0})
        assert [infos[a]["blocked"] for a in env.possible_agents] == [0, 0, 0, 0]
        positions = [infos[a]["position"].tolist() for a in env.possible_agents]
        assert positions == [[0, 1], [1, 1], [0, 0], [1, 0]]


def test_snapshot_of_a_fast_fleet_continues_on_either_backend():
    env = warehouse.parallel_env(map="fleet_3", max_steps=50)
    env.reset()
    rng = np.random.default_rng(0)
    for _ in range(12):
        env.step({a: int(rng.integers(4)) for a in env.agents})
    snap = env.snapshot()
    tails = []
    for backend in ("table", "rules"):
        other = warehouse.parallel_env(map="fleet_3", max_steps=50, backend=backend)
        first = other.reset(options={"snapshot": snap})
        rng = np.random.default_rng(1)
        tail = [first]
        while other.agents:
            tail.append(other.step({a: int(rng.integers(4)) for a in other.agents}))
        tails.append(tail)
    assert same(tails[0], tails[1]) and len(tails[0]) > 1
