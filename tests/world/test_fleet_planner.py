"""Prioritised planning (warehouse/fleet_planner.py): real plans, so lower bounds, checked
against the brute force over the env's states, the exact team search and the env itself."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from hypothesis import example, given

import warehouse
from warehouse import Rewards, load_map, parse_map, rules, solve
from warehouse.cli import main
from warehouse.fleet_ceiling import fleet_gamma_bracket
from warehouse.fleet_planner import best_assignment, candidate_plans, plan_fleet
from warehouse.fleet_solver import FleetSolution, _FleetSearch

from .test_fleet_solver import PROPERTY, brute_force, check_replay, fleet_maps

pytestmark = pytest.mark.xdist_group("bundled_fleets")


def refused_moves(layout, actions, collect="step") -> int:
    """Moves the rules refuse because of another robot when ``actions`` are replayed."""
    state = rules.initial_state(layout)
    refused = 0
    for joint in actions:
        state, out = rules.step(layout, state, np.array([joint]), Rewards(), None, collect)
        refused += int((out.blocked & ~out.bumped).sum())
    return refused


def as_solution(layout, planned) -> FleetSolution:
    return FleetSolution(
        actions=planned.actions, total_return=planned.total_return,
        makespan=len(planned.actions), sum_of_steps=sum(planned.robot_steps),
        pieces=planned.pieces, n_pieces=layout.n_pieces, returns=planned.returns,
        robot_steps=planned.robot_steps, exact=False, bound=np.inf, states=0,
    )  # fmt: skip


@PROPERTY
@given(layout=fleet_maps(pieces=(0, 2)))
def test_a_plan_of_two_robots_is_collision_free_and_at_most_the_optimum(layout):
    best, _ = brute_force(layout)
    planned = plan_fleet(layout)
    if planned is None:  # a start may wall another robot in: no order of plans gets by
        return
    assert planned.total_return <= best
    assert planned.pieces == layout.n_pieces
    assert refused_moves(layout, planned.actions) == 0, "the reservations keep robots apart"
    check_replay(layout, as_solution(layout, planned))


@PROPERTY
@given(layout=fleet_maps(pieces=(1, 2)))
def test_a_plan_under_the_collect_action_is_at_most_the_optimum(layout):
    best, _ = brute_force(layout, collect="action")
    planned = plan_fleet(layout, collect="action")
    if planned is None:
        return
    assert planned.total_return <= best and planned.pieces == layout.n_pieces
    assert refused_moves(layout, planned.actions, "action") == 0
    check_replay(layout, as_solution(layout, planned), collect="action")


@pytest.mark.parametrize("name", ["simple_1", "simple_3", "complex_2", "complex_4"])
def test_one_robot_plans_the_single_robot_optimum(name):
    """One robot: the tour through every piece (breadth-first distances and a subset
    recursion) is the value iteration's optimum over the compiled table."""
    planned = plan_fleet(load_map(name))
    exact = solve(name)
    assert (planned.total_return, len(planned.actions)) == (exact.total_return, exact.steps)
    assert planned.tour_cost == exact.steps


def test_the_split_of_the_pieces_is_the_cheapest_of_every_split():
    rng = np.random.default_rng(0)
    for robots, pieces in [(2, 3), (3, 3), (4, 2), (3, 4)]:
        costs = rng.integers(0, 50, size=(robots, 1 << pieces))
        total, sets = best_assignment(costs)
        brute = min(
            sum(costs[r, sum(1 << j for j, who in enumerate(share) if who == r)]
                for r in range(robots))
            for share in itertools.product(range(robots), repeat=pieces)
        )  # fmt: skip
        assert total == brute == sum(costs[r, s] for r, s in enumerate(sets))
        assert sorted(itertools.chain.from_iterable(
            [j for j in range(pieces) if s >> j & 1] for s in sets
        )) == list(range(pieces))  # fmt: skip


@pytest.mark.parametrize("name", ["fleet_3", "fleet_4", "fleet_corridor", "fleet_split"])
def test_bundled_fleet_plans_lie_under_the_team_optimum(name):
    layout, exact = load_map(name), solve(name)
    planned = plan_fleet(layout)
    assert exact.total_return - 4 <= planned.total_return <= exact.total_return
    assert refused_moves(layout, planned.actions) == 0
    check_replay(layout, as_solution(layout, planned))


def test_a_robot_that_must_yield_waits_off_the_corridor():
    """Two robots face each other in a corridor with one bay: the later one steps into the
    bay (or bumps a wall) and lets the other pass; swapping through each other is refused."""
    layout = parse_map("S.....G\n##.####\nS......\n")
    planned = plan_fleet(layout)
    assert planned is not None and refused_moves(layout, planned.actions) == 0
    assert planned.total_return == brute_force(layout)[0]


@pytest.mark.slow
def test_a_search_that_stops_brackets_the_optimum_with_the_better_plan():
    layout = load_map("fleet_4")
    exact = solve(layout)
    bounded = solve(layout, max_states=200)
    assert bounded.lower <= exact.total_return <= bounded.upper
    assert bounded.lower >= plan_fleet(layout).total_return
    assert bounded.method in ("beam", "prioritised")
    check_replay(layout, bounded)


@pytest.mark.slow
def test_fleet_8_is_bracketed_within_20():
    """Past the exact search: the bound of lone robots sharing the pieces, and the better of
    the greedy beam's plan and prioritised planning's."""
    layout = load_map("fleet_8")
    plan = solve(layout)
    search = _FleetSearch(layout, Rewards())
    cells, masks = search.start()
    assert plan.upper == float(search.upper(cells, masks)[0])
    assert plan.lower <= plan.upper < plan.lower + 20
    assert plan.method == "prioritised" and plan.pieces == 8
    check_replay(layout, plan)


@pytest.mark.slow
def test_solve_json_reports_the_interval(capsys):
    assert main(["solve", "fleet_8", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    plan = solve("fleet_8")
    assert (data["lower"], data["upper"]) == (plan.lower, plan.upper)
    assert data["return"] == data["lower"] and data["bound"] == data["upper"]
    env = warehouse.parallel_env(map="fleet_8")
    env.reset()
    for joint in data["actions"]:
        env.step({a: joint[i] for i, a in enumerate(env.possible_agents) if a in env.agents})
    assert env.agents == [] and sum(env.episode_returns.values()) == data["lower"]
    assert main(["solve", "fleet_3", "--json"]) == 0
    exact = json.loads(capsys.readouterr().out)
    assert exact["lower"] == exact["upper"] == exact["return"] and exact["method"] == "search"


@PROPERTY
@given(layout=fleet_maps(robots=(2, 3), pieces=(0, 2)))
@example(layout=parse_map("PG.\nS.S\nS..\n"))  # maps on which some order's cheapest path
@example(layout=parse_map("SS#..\n#.GP.\n#..S.\n"))  # swaps cells with a planned robot
@example(layout=parse_map("SGS\n..S\n#..\n.#.\n"))
def test_every_order_plans_paths_that_never_meet(layout):
    """Each priority order's paths, before any replay picks among them: every robot moves
    as planned (no move refused by another robot) and reaches the goal on its last action."""
    for _, paths, _ in candidate_plans(layout):
        length = max(len(p) for p in paths.values())
        joint = np.zeros((length, layout.n_robots), dtype=np.int64)
        for i, actions in paths.items():
            joint[: len(actions), i] = actions
        assert refused_moves(layout, joint) == 0
        state = rules.initial_state(layout)
        for t in range(length):
            state, out = rules.step(layout, state, joint[t][None], Rewards())
            for i, actions in paths.items():
                assert out.terminated[0, i] == (t + 1 == len(actions))


def discounted(layout, actions, gamma, collect="step") -> float:
    """``sum_t gamma^t R_t`` of joint ``actions`` played in the PettingZoo env."""
    env = warehouse.parallel_env(map=layout, max_steps=10_000, collect=collect)
    env.reset()
    total = 0.0
    for t, joint in enumerate(actions):
        moves = {a: joint[i] for i, a in enumerate(env.possible_agents) if a in env.agents}
        _, rewards, _, _, _ = env.step(moves)
        total += gamma**t * sum(rewards.values())
    assert env.agents == []
    return total


@pytest.mark.parametrize("name", ["fleet_3", "fleet_4", "fleet_corridor", "fleet_split"])
def test_the_gamma_bracket_holds_the_exact_ceiling(name):
    layout = load_map(name)
    bracket = fleet_gamma_bracket(layout, 0.95)
    ceiling = warehouse.gamma_ceiling(name, 0.95)
    assert bracket.lower <= ceiling.discounted_return + 1e-9 <= bracket.upper + 2e-9
    assert bracket.lower == pytest.approx(discounted(layout, bracket.actions, 0.95), abs=1e-9)


@PROPERTY
@given(layout=fleet_maps(pieces=(1, 2)))
def test_the_gamma_bracket_holds_on_small_maps(layout):
    bracket = fleet_gamma_bracket(layout, 0.9)
    ceiling = warehouse.gamma_ceiling(layout, 0.9)
    assert bracket.lower <= ceiling.discounted_return + 1e-9 <= bracket.upper + 2e-9


@pytest.mark.slow
def test_solve_brackets_the_ceiling_past_the_search(capsys):
    assert main(["solve", "fleet_8", "--gamma", "0.95", "--json"]) == 0
    ceiling = json.loads(capsys.readouterr().out)["ceiling"]
    assert ceiling["exact"] is False
    assert ceiling["discounted_return"] <= ceiling["discounted_upper"]
    assert ceiling["return"] == solve("fleet_8").lower
    assert main(["solve", "fleet_8", "--gamma", "0.95"]) == 0
    assert "discounted team return lies in [" in capsys.readouterr().out


@pytest.mark.slow
def test_a_fleet_past_the_beam_gets_the_planners_plan_and_the_bound():
    """Twelve robots (past the greedy beam's eight): the bound of lone robots sharing the
    pieces, and prioritised planning's plan, which replays in the env; the gamma ceiling
    bracketed around the plan's discounted return."""
    store = warehouse.generate_store(14, 16, 6, 12, seed=1)
    plan = solve(store)
    search = _FleetSearch(store, Rewards())
    cells, masks = search.start()
    assert plan.upper == float(search.upper(cells, masks)[0])
    assert plan.method == "prioritised" and plan.lower <= plan.upper
    assert plan.pieces == 6 and len(plan.actions[0]) == 12
    check_replay(store, plan)
    bracket = fleet_gamma_bracket(store, 0.95)
    assert bracket.lower == pytest.approx(discounted(store, plan.actions, 0.95), abs=1e-9)
    assert bracket.lower <= bracket.upper
