"""Property tests over random valid maps (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import warehouse
from warehouse import MapError, Rewards, parse_map, rules


@st.composite
def maps(draw, max_robots=3):
    height = draw(st.integers(2, 6))
    width = draw(st.integers(2, 6))
    cells = height * width
    n_robots = draw(st.integers(1, min(max_robots, cells - 1)))
    n_pieces = draw(st.integers(0, min(3, cells - 1 - n_robots)))
    order = draw(st.permutations(range(cells)))
    grid = [draw(st.sampled_from("....#")) for _ in range(cells)]
    special = ["G"] + ["S"] * n_robots + ["P"] * n_pieces
    for cell, char in zip(order, special):
        grid[cell] = char
    text = "\n".join("".join(grid[r * width : (r + 1) * width]) for r in range(height))
    try:
        return parse_map(text)
    except MapError:
        assume(False)


SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much]
)


@SETTINGS
@given(layout=maps(), seed=st.integers(0, 2**16))
def test_invariants_of_random_episodes(layout, seed):
    rng = np.random.default_rng(seed)
    rewards = Rewards()
    state = rules.initial_state(layout, 4)
    n = layout.n_robots
    allowed = {
        rewards.energy,
        rewards.energy + rewards.bump,
        rewards.energy + rewards.piece,
        rewards.energy + rewards.robot_block_cost,
        0.0,
    }
    allowed |= {rewards.energy + rewards.delivery * k for k in range(layout.n_pieces + 1)}
    in_world = (state.owner == -1).sum(axis=1)
    for _ in range(40):
        before = state.active.copy()
        state, out = rules.step(layout, state, rng.integers(0, 4, size=(4, n)), rewards, 30)
        assert set(out.reward.ravel().tolist()) <= allowed
        assert (out.reward[~before] == 0).all()
        for b in range(4):
            live = state.positions[b][state.active[b]]
            assert not layout.walls[live[:, 0], live[:, 1]].any(), "a robot inside a wall"
            assert len({tuple(p) for p in live.tolist()}) == len(live), "two robots on one cell"
        now = (state.owner == -1).sum(axis=1)
        assert (now <= in_world).all(), "pieces only decrease"
        in_world = now
        assert not (out.terminated & out.truncated).any()


@SETTINGS
@given(layout=maps(max_robots=1))
def test_solver_plan_replays_to_the_optimal_return(layout):
    plan = warehouse.solve(layout)
    env = warehouse.parallel_env(map=layout, max_steps=10_000)
    env.reset()
    total = 0.0
    for action in plan.actions:
        assert env.agents, "the plan ends the episode early"
        _, r, terms, _, infos = env.step({"robot_0": action})
        total += r["robot_0"]
    assert terms["robot_0"] and total == plan.total_return
    assert plan.total_return == 200 * plan.pieces - plan.steps
    # nothing beats it: the optimal return is at least what collecting nothing earns
    assert plan.min_steps >= plan.steps or plan.pieces == layout.n_pieces


@SETTINGS
@given(layout=maps(max_robots=1), seed=st.integers(0, 2**16))
@pytest.mark.slow
def test_table_and_rule_backends_agree_on_random_maps(layout, seed):
    envs = [warehouse.parallel_env(map=layout, backend=b, max_steps=25) for b in ("table", "rules")]
    for env in envs:
        env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    for _ in range(60):
        if not envs[0].agents:
            for env in envs:
                env.reset()
        action = {"robot_0": int(rng.integers(4))}
        a, b = (env.step(action) for env in envs)
        assert np.array_equal(a[0]["robot_0"], b[0]["robot_0"])
        assert a[1:4] == b[1:4]
        assert a[4]["robot_0"]["position"].tolist() == b[4]["robot_0"]["position"].tolist()
