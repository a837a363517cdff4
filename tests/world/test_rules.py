"""Scripted golden cases of the pure rules: every reward case, the step limit, vision, fleets."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from warehouse import DOWN, LEFT, RIGHT, UP, ObservationConfig, Rewards, load_map, parse_map, rules
from warehouse.types import State


def world(rows: str):
    layout = parse_map(rows)
    return layout, rules.initial_state(layout)


def act(layout, state, *actions, rewards=None, max_steps=None):
    rewards = rewards or Rewards()
    return rules.step(layout, state, np.array([actions]), rewards, max_steps)


def test_thesis_observation_is_32_wide():
    layout = load_map("simple_3")
    obs = rules.observe(layout, rules.initial_state(layout), ObservationConfig(vision=3))
    assert obs.shape == (1, 1, 32) and obs.dtype == np.float32
    assert ObservationConfig(3).size(layout) == 32


def test_plain_step_costs_energy_and_moves():
    layout, state = world("S..\n...\n..G\n")
    nxt, out = act(layout, state, RIGHT)
    assert nxt.positions.tolist() == [[[0, 1]]] and out.reward.tolist() == [[-1.0]]
    assert not out.blocked.any() and not out.terminated.any() and not out.truncated.any()
    assert state.positions.tolist() == [[[0, 0]]], "the input state is not mutated"
    assert nxt.steps.tolist() == [1]


@pytest.mark.parametrize("action", [UP, LEFT])
def test_border_bump(action):
    layout, state = world("S..\n...\n..G\n")
    nxt, out = act(layout, state, action)
    assert nxt.positions.tolist() == [[[0, 0]]]
    assert out.reward.tolist() == [[-11.0]] and out.bumped.all() and out.blocked.all()


def test_wall_bump_is_a_step():
    layout, state = world("S#.\n...\n..G\n")
    nxt, out = act(layout, state, RIGHT, max_steps=1)
    assert nxt.positions.tolist() == [[[0, 0]]] and out.reward.tolist() == [[-11.0]]
    assert out.truncated.all(), "a refused move still counts against the step limit"


def test_collecting_and_delivering_pieces():
    layout, state = world("SPP\n..G\n")
    state, out = act(layout, state, RIGHT)
    assert out.reward.tolist() == [[99.0]] and out.collected.all()
    assert state.owner.tolist() == [[0, -1]]
    state, out = act(layout, state, LEFT)
    assert out.reward.tolist() == [[-1.0]] and not out.collected.any(), "a piece is collected once"
    state, _ = act(layout, state, RIGHT)
    state, out = act(layout, state, RIGHT)
    assert out.reward.tolist() == [[99.0]] and state.carrying().tolist() == [[2]]
    state, out = act(layout, state, DOWN)
    assert out.reward.tolist() == [[199.0]] and out.terminated.all() and not out.truncated.any()
    assert not state.active.any()


def test_goal_with_no_piece_still_terminates():
    layout, state = world("SG\n.P\n")
    state, out = act(layout, state, RIGHT)
    assert out.terminated.all() and out.reward.tolist() == [[-1.0]]


def test_configurable_reward_terms():
    rewards = Rewards(piece=7, delivery=3, bump=-2, energy=-0.5)
    layout, state = world("SP\n.G\n")
    _, out = act(layout, state, UP, rewards=rewards)
    assert out.reward.tolist() == [[-2.5]]
    state, out = act(layout, state, RIGHT, rewards=rewards)
    assert out.reward.tolist() == [[6.5]]
    _, out = act(layout, state, DOWN, rewards=rewards)
    assert out.reward.tolist() == [[2.5]]


def test_step_limit_at_exactly_t():
    layout, state = world("S..\n...\n..G\n")
    for t in range(1, 4):
        state, out = act(layout, state, LEFT, max_steps=3)
        assert out.truncated.tolist() == [[t == 3]]
        assert not out.terminated.any()
    assert not state.active.any()


def test_reaching_the_goal_on_the_last_step_is_terminated_not_truncated():
    layout, state = world("SG\n..\n")
    _, out = act(layout, state, RIGHT, max_steps=1)
    assert out.terminated.all() and not out.truncated.any()


def test_invalid_actions_are_rejected():
    layout, state = world("SG\n..\n")
    with pytest.raises(ValueError, match="actions must be 0"):
        act(layout, state, 4)
    with pytest.raises(ValueError, match="shape"):
        rules.step(layout, state, np.array([1, 2]))


def _vision(obs, k, layers=3):
    return obs[: layers * k * k].reshape(layers, k, k)


def test_vision_at_a_corner_and_a_border():
    layout, state = world("S.P\n#.G\n...\n")
    obs = rules.observe(layout, state, ObservationConfig(vision=3))[0, 0]
    walls, goal, pieces = _vision(obs, 3)
    assert walls.tolist() == [[1, 1, 1], [1, 0, 0], [1, 1, 0]]
    assert goal.sum() == 0 and pieces.sum() == 0
    assert obs[27:].tolist() == [0.0, 0.0, 0.0]  # piece array, row / 2, col / 2
    state, _ = act(layout, state, RIGHT)
    obs = rules.observe(layout, state, ObservationConfig(vision=3))[0, 0]
    walls, goal, pieces = _vision(obs, 3)
    assert walls.tolist() == [[1, 1, 1], [0, 0, 0], [1, 0, 0]]
    assert goal.tolist() == [[0, 0, 0], [0, 0, 0], [0, 0, 1]]
    assert pieces.tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 0]]
    assert obs[27:].tolist() == [0.0, 0.0, 0.5]
    state, _ = act(layout, state, RIGHT)
    obs = rules.observe(layout, state, ObservationConfig(vision=3))[0, 0]
    assert _vision(obs, 3)[2].sum() == 0, "a collected piece leaves the pieces layer"
    assert obs[27:].tolist() == [1.0, 0.0, 1.0]


def test_vision_5_and_switches_and_no_vision():
    layout, state = world("S.P\n#.G\n...\n")
    obs = rules.observe(layout, state, ObservationConfig(vision=5))[0, 0]
    assert obs.shape == (3 * 25 + 1 + 2,)
    walls = obs[:25].reshape(5, 5)
    assert walls[:2].all() and walls[:, :2].all() and walls[3, 2] == 1 and walls[2, 2] == 0
    assert rules.observe(layout, state, ObservationConfig(0)).shape == (1, 1, 3)
    assert rules.observe(layout, state, ObservationConfig(0, False, True)).shape == (1, 1, 2)
    assert rules.observe(layout, state, ObservationConfig(3, True, False)).shape == (1, 1, 28)
    assert rules.observe(layout, state, ObservationConfig(0, False, False)).shape == (1, 1, 0)
    for bad in (2, -1, 4, 1.0, True):
        with pytest.raises(ValueError, match="vision must be 0 or a positive odd integer"):
            ObservationConfig(bad)


def test_non_square_map_positions_and_vision():
    layout, state = world("S...P\n#..#G\n")
    assert layout.shape == (2, 5)
    for _ in range(3):
        state, _ = act(layout, state, RIGHT)
    obs = rules.observe(layout, state, ObservationConfig(vision=3))[0, 0]
    walls, goal, pieces = _vision(obs, 3)
    assert walls.tolist() == [[1, 1, 1], [0, 0, 0], [0, 1, 0]]
    assert goal.tolist() == [[0, 0, 0], [0, 0, 0], [0, 0, 1]]
    assert pieces.tolist() == [[0, 0, 0], [0, 0, 1], [0, 0, 0]]
    assert obs[-2:].tolist() == [0.0, 0.75]


# -- fleets: the collision catalogue ----------------------------------------------------------


def fleet(rows: str):
    layout = parse_map(rows)
    return layout, rules.initial_state(layout)


def test_two_robots_aiming_at_one_cell_both_stay():
    layout, state = fleet("S.S\n...\n..G\n")
    nxt, out = act(layout, state, RIGHT, LEFT)
    assert nxt.positions.tolist() == state.positions.tolist()
    assert out.blocked.all() and not out.bumped.any()
    assert out.reward.tolist() == [[-11.0, -11.0]]


def test_robot_block_cost_is_configurable():
    layout, state = fleet("S.S\n...\n..G\n")
    _, out = act(layout, state, RIGHT, LEFT, rewards=Rewards(robot_block=-3))
    assert out.reward.tolist() == [[-4.0, -4.0]]


def test_swap_is_refused():
    layout, state = fleet("SS.\n...\n..G\n")
    nxt, out = act(layout, state, RIGHT, LEFT)
    assert nxt.positions.tolist() == state.positions.tolist() and out.blocked.all()


def test_moving_into_a_robot_that_stays():
    layout, state = fleet("SS.\n...\n..G\n")
    nxt, out = act(layout, state, RIGHT, UP)  # robot 1 bumps the border and stays
    assert nxt.positions.tolist() == state.positions.tolist()
    assert out.blocked.tolist() == [[True, True]] and out.bumped.tolist() == [[False, True]]
    assert out.reward.tolist() == [[-11.0, -11.0]]


def test_a_train_moves_together():
    layout, state = fleet("SSS.\n....\n...G\n")
    nxt, out = act(layout, state, RIGHT, RIGHT, RIGHT)
    assert nxt.positions.tolist() == [[[0, 1], [0, 2], [0, 3]]] and not out.blocked.any()


def test_a_blocked_chain_stays_whole():
    layout, state = fleet("SSS#\n....\n...G\n")
    nxt, out = act(layout, state, RIGHT, RIGHT, RIGHT)  # the head hits a wall
    assert nxt.positions.tolist() == state.positions.tolist()
    assert out.bumped.tolist() == [[False, False, True]] and out.blocked.all()


def test_a_cycle_of_four_rotates():
    layout, state = fleet("SS.\nSS.\n..G\n")  # robots 0 (0,0) 1 (0,1) 2 (1,0) 3 (1,1)
    nxt, out = act(layout, state, RIGHT, DOWN, UP, LEFT)
    assert nxt.positions.tolist() == [[[0, 1], [1, 1], [0, 0], [1, 0]]]
    assert not out.blocked.any()


def test_robot_leaving_at_the_goal_frees_the_goal_and_its_cell():
    layout, state = fleet("SSG\n...\n")
    state, out = act(layout, state, RIGHT, RIGHT)  # robot 1 enters the goal, robot 0 follows
    assert out.terminated.tolist() == [[False, True]]
    assert state.positions[0, 0].tolist() == [0, 1] and state.active.tolist() == [[True, False]]
    state, out = act(layout, state, RIGHT, UP)  # robot 1's action is ignored
    assert out.terminated.tolist() == [[True, False]] and out.reward[0, 1] == 0.0
    assert not state.active.any()


def test_finished_robots_are_invisible_and_ignore_actions():
    layout, state = fleet("SSG\n...\n")
    state, _ = act(layout, state, DOWN, RIGHT)
    obs = rules.observe(layout, state, ObservationConfig(vision=3))
    assert obs.shape == (1, 2, 4 * 9 + 0 + 2)
    robots_layer = obs[0, 0, 27:36]
    assert robots_layer.sum() == 0, "robot 1 left at the goal"
    nxt, out = act(layout, state, UP, 7)  # an out-of-range action of a finished robot is ignored
    assert out.reward.tolist() == [[-1.0, 0.0]]


def test_fleet_observation_robots_layer_and_pieces_owner():
    layout, state = fleet("SPS\n...\n..G\n")
    state, _ = act(layout, state, RIGHT, DOWN)  # robot 0 collects the piece
    obs = rules.observe(layout, state, ObservationConfig(vision=3))
    mine, theirs = obs[0, 0, 36], obs[0, 1, 36]
    assert (mine, theirs) == (1.0, 0.5)
    robots0 = obs[0, 0, 27:36].reshape(3, 3)
    assert robots0.tolist() == [[0, 0, 0], [0, 0, 0], [0, 0, 1]]  # robot 1 at (1, 2)


def _all_action_tuples(n):
    return list(itertools.product(range(4), repeat=n))


@pytest.mark.parametrize("rows", ["SSS\nS.S\n..G\n", "SS.\nSS.\n..G\n", "S.S.S\n.S.S.\n....G\n"])
def test_resolution_is_order_independent(rows):
    """Permuting the robots permutes the outcome and changes nothing else."""
    layout, state = fleet(rows)
    n = state.n_robots
    rng = np.random.default_rng(0)
    actions = np.array(_all_action_tuples(n))
    if len(actions) > 300:
        actions = actions[rng.choice(len(actions), 300, replace=False)]
    batch = State(
        np.repeat(state.positions, len(actions), 0),
        np.repeat(state.owner, len(actions), 0),
        np.repeat(state.active, len(actions), 0),
        np.repeat(state.steps, len(actions)),
    )
    base, out = rules.step(layout, batch, actions)
    for _ in range(5):
        perm = rng.permutation(n)
        shuffled = State(batch.positions[:, perm], batch.owner, batch.active[:, perm], batch.steps)
        nxt, out_p = rules.step(layout, shuffled, actions[:, perm])
        assert np.array_equal(nxt.positions, base.positions[:, perm])
        for name in ("reward", "blocked", "bumped", "terminated"):
            assert np.array_equal(getattr(out_p, name), getattr(out, name)[:, perm])
