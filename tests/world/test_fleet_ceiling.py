"""The fleet's gamma ceiling against value iteration over every joint state, robots numbered.

The reference below keeps what the search leaves out (the robots' numbering, which robot owns
which piece, no bound, no pruning, no symmetry) and steps every joint action of every reachable
state through the rules; its optimal discounted value must equal the ceiling's.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np
import pytest

import warehouse
from warehouse import Rewards, generate_map, load_map, rules
from warehouse.fleet_ceiling import fleet_gamma_bracket, fleet_gamma_ceiling
from warehouse.types import State


@lru_cache(maxsize=8)
def _joint_graph(layout, rewards: Rewards = Rewards(), capacity=None):
    """Every reachable joint state (positions, active, owner) and every joint action's edge:
    (source, target, team reward, every robot gone after it) arrays, and which states are
    over; the rules stepped under the robot ``capacity``."""
    n = layout.n_robots
    joint = np.array(list(itertools.product(range(4), repeat=n)), dtype=np.int64)
    start = rules.initial_state(layout)

    def key(s: State, i: int) -> tuple:
        return (tuple(s.positions[i].ravel()), tuple(s.active[i]), tuple(s.owner[i]))

    index = {key(start, 0): 0}
    states = [key(start, 0)]
    edges = []
    frontier = [0]
    while frontier:
        rows = np.repeat(np.array(frontier), len(joint))
        acts = np.tile(joint, (len(frontier), 1))
        pos = np.array([states[r][0] for r in rows]).reshape(len(rows), n, 2)
        active = np.array([states[r][1] for r in rows], dtype=bool)
        owner = np.array([states[r][2] for r in rows], dtype=np.int64).reshape(len(rows), -1)
        s = State(pos, owner, active, np.zeros(len(rows), dtype=np.int64))
        after, out = rules.step(layout, s, acts, rewards, None, "step", capacity)
        frontier = []
        for i, r in enumerate(rows):
            k = key(after, i)
            if k not in index:
                index[k] = len(states)
                states.append(k)
                frontier.append(index[k])
            reward = float(out.reward[i][s.active[i]].sum())
            edges.append((r, index[k], reward, not after.active[i].any()))
    src, dst, rew, end = (np.array(x) for x in zip(*edges))
    over = np.array([not any(k[1]) for k in states])
    return src, dst, rew, end, over


def _reachable_values(layout, gamma: float, capacity=None) -> float:
    """The optimal discounted team value of the start: value iteration over the graph."""
    src, dst, rew, end, over = _joint_graph(layout, capacity=capacity)
    value = np.zeros(len(over))
    for _ in range(100_000):
        q = rew + gamma * np.where(end, 0.0, value[dst])
        new = np.full(len(over), -np.inf)
        np.maximum.at(new, src, q)
        new[over] = 0.0
        if np.abs(new - value).max() < 1e-11:
            return float(new[0])
        value = new
    raise AssertionError("no convergence")


TINY = [
    load_map("fleet_corridor"),
    generate_map(3, 4, 2, robots=2, walls=0.1, seed=1),
    generate_map(3, 4, 1, robots=2, walls=0.0, seed=4),
    generate_map(2, 4, 2, robots=3, walls=0.0, seed=2),
]


@pytest.mark.parametrize("layout", TINY, ids=lambda x: x.name)
@pytest.mark.parametrize("gamma", [0.3, 0.8, 0.95])
@pytest.mark.slow
def test_the_ceiling_is_the_discounted_optimum_of_every_joint_state(layout, gamma):
    ceiling = fleet_gamma_ceiling(layout, gamma)
    assert ceiling.discounted_return == pytest.approx(_reachable_values(layout, gamma), abs=1e-6)
    state = rules.initial_state(layout)  # the plan itself earns what it says
    total, discounted = 0.0, 0.0
    for t, actions in enumerate(ceiling.actions):
        state, out = rules.step(layout, state, np.array(actions)[None])
        total += float(out.reward.sum())
        discounted += gamma**t * float(out.reward.sum())
    assert not state.active.any() and len(ceiling.actions) == ceiling.makespan
    assert total == ceiling.total_return and discounted == pytest.approx(ceiling.discounted_return)
    assert ceiling.total_return <= warehouse.solve(layout).total_return


@pytest.mark.parametrize(
    "layout, capacity",
    [
        (TINY[0], 1),
        (TINY[0], 2),
        (TINY[1], 1),
        (TINY[1], 2),
        pytest.param(TINY[3], 1, marks=pytest.mark.slow),  # three robots: 7 s
    ],
    ids=lambda x: getattr(x, "name", str(x)),
)
def test_a_capacitys_ceiling_is_the_discounted_optimum_of_every_joint_state(layout, capacity):
    """Under a robot capacity (docs/RULES.md section 10.5) the lone values come from the
    table compiled with it; the reference steps every numbered joint state with it."""
    for gamma in (0.5, 0.95):
        ceiling = fleet_gamma_ceiling(layout, gamma, capacity=capacity)
        reference = _reachable_values(layout, gamma, capacity)
        assert ceiling.discounted_return == pytest.approx(reference, abs=1e-6)
    state = rules.initial_state(layout)  # the plan replays under the capacity
    total = 0.0
    for actions in ceiling.actions:
        state, out = rules.step(layout, state, np.array(actions)[None], capacity=capacity)
        total += float(out.reward.sum())
    assert not state.active.any() and total == ceiling.total_return
    assert total <= warehouse.solve(layout, capacity=capacity).total_return
    bracket = fleet_gamma_bracket(layout, 0.95, capacity=capacity)
    assert bracket.lower - 1e-9 <= ceiling.discounted_return <= bracket.upper + 1e-9


def test_a_low_discount_settles_for_less_than_the_team_optimum():
    """Found by scanning generated maps: at gamma 0.3 the team leaves a piece."""
    for layout in TINY:
        optimum = warehouse.solve(layout)
        assert fleet_gamma_ceiling(layout, 1.0).total_return == optimum.total_return
    below = [
        x
        for x in TINY
        if fleet_gamma_ceiling(x, 0.3).total_return < warehouse.solve(x).total_return
    ]
    assert below, "some tiny map's 0.3-ceiling is below its optimum"
    for layout in below:
        c = fleet_gamma_ceiling(layout, 0.3)
        assert c.result.value != "optimally performed"


def test_fleet_3s_ceiling_is_the_plan_every_qmix_seed_found():
    """docs/FLEETS.md's question: at gamma 0.95 the team's best plan is 771 in 12 steps,
    two below the team optimum 773 in 14."""
    c = warehouse.gamma_ceiling("fleet_3", 0.95)
    assert (c.total_return, c.makespan, c.pieces) == (771.0, 12, 4)
    assert c.result.value == "suboptimally performed"
    assert warehouse.solve("fleet_3").total_return == 773.0


def test_bad_ceiling_requests_get_one_line():
    with pytest.raises(warehouse.SolverError, match="gamma must be a number in"):
        warehouse.gamma_ceiling("fleet_3", 1.5)
    with pytest.raises(warehouse.SolverError, match="would hold .* joint states at step"):
        fleet_gamma_ceiling(load_map("fleet_3"), 0.95, max_states=10)
    with pytest.raises(warehouse.SolverError, match="8 robots; the fleet's gamma ceiling is"):
        warehouse.gamma_ceiling("fleet_8", 0.95)
    with pytest.raises(warehouse.SolverError, match="would try .* joint moves at step"):
        fleet_gamma_ceiling(load_map("fleet_3"), 0.95, max_moves=1000)
    with pytest.raises(warehouse.SolverError, match="delivery >= 0"):
        fleet_gamma_ceiling(load_map("fleet_corridor"), 0.9, Rewards(delivery=-1.0))
