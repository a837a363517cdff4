"""The fleet solver's team optimum: replayed in the env, against a brute force, Table 3.1."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import warehouse
from warehouse import (
    FleetSolution,
    MapError,
    Rewards,
    SolverError,
    TaskResult,
    classify,
    classify_episode,
    load_map,
    parse_map,
    rules,
    solve,
)
from warehouse.cli import main
from warehouse.fleet_solver import _FleetSearch, solve_fleet
from warehouse.types import State

#: One worker runs these and `warehouse maps`'s test: fleet_6 and fleet_8 are solved (4 s)
#: once there, not once per worker (the solver keeps its answers for the process).
pytestmark = pytest.mark.xdist_group("bundled_fleets")

FLEETS = [name for name in warehouse.bundled_maps() if load_map(name).n_robots > 1]


def replay(layout, plan: FleetSolution, rewards=None, collect="step", capacity=None):
    """Play ``plan`` in the PettingZoo env: (team return, per-robot returns, steps, the step
    each robot terminated on, pieces delivered)."""
    env = warehouse.parallel_env(
        map=layout, rewards=rewards, max_steps=10_000, collect=collect, capacity=capacity
    )
    env.reset()
    index = {agent: i for i, agent in enumerate(env.possible_agents)}
    finished, delivered, steps = {}, 0, 0
    for joint in plan.actions:
        assert env.agents, "the plan goes on after every robot has left"
        _, _, terms, truncs, infos = env.step({a: joint[index[a]] for a in env.agents})
        steps += 1
        assert not any(truncs.values())
        for agent, done in terms.items():
            if done:
                finished[agent] = steps
                delivered += infos[agent]["carrying"] + infos[agent].get("delivered", 0)
    assert env.agents == [], "every robot has reached the goal"
    returns = env.episode_returns
    order = env.possible_agents
    return (
        sum(returns.values()),
        tuple(returns[a] for a in order),
        steps,
        tuple(finished[a] for a in order),
        delivered,
    )


def check_replay(layout, plan, rewards=None, collect="step", capacity=None):
    total, returns, steps, finished, delivered = replay(layout, plan, rewards, collect, capacity)
    assert total == plan.total_return and returns == plan.returns
    assert steps == plan.makespan == len(plan.actions) == max(finished)
    assert finished == plan.robot_steps and sum(finished) == plan.sum_of_steps
    assert delivered == plan.pieces
    assert all(len(joint) == layout.n_robots for joint in plan.actions)


# -- a brute force over the env's own states ----------------------------------------------


def brute_force(
    layout, rewards: Rewards = Rewards(), collect="step", capacity=None
) -> tuple[float, int]:
    """The best team return in which every robot reaches the goal, and the fewest steps of
    such a plan: every reachable state of ``rules.step`` (robots numbered, owners and
    deliveries as the env has them, under the robot ``capacity``), then a longest-path fixed
    point. -inf if none."""
    n, p = layout.n_robots, layout.n_pieces
    base = max(layout.height * layout.width, 2 * n + 3)  # owners -2-n .. n-1 shifted to >= 0
    actions = warehouse.n_actions(collect)
    joint = np.array(list(itertools.product(range(actions), repeat=n)), dtype=np.int64)

    def keys(state: State) -> np.ndarray:
        here = state.positions[..., 0] * layout.width + state.positions[..., 1]
        key = np.zeros(len(here), dtype=np.int64)
        for column in [*here.T, *state.active.T.astype(np.int64), *(state.owner.T + n + 2)]:
            key = key * base + column
        return key

    start = rules.initial_state(layout)
    index = {int(keys(start)[0]): 0}
    frontier, src, dst, gain = start, [], [], []
    frontier_ids = np.array([0])
    while len(frontier_ids):
        size = len(frontier_ids)
        batch = State(
            np.repeat(frontier.positions, len(joint), axis=0),
            np.repeat(frontier.owner, len(joint), axis=0),
            np.repeat(frontier.active, len(joint), axis=0),
            np.zeros(size * len(joint), dtype=np.int64),
        )
        after, out = rules.step(
            layout, batch, np.tile(joint, (size, 1)), rewards, None, collect, capacity
        )
        child = keys(after)
        unique, first, inverse = np.unique(child, return_index=True, return_inverse=True)
        ids = np.empty(len(unique), dtype=np.int64)
        fresh = []
        for i, key in enumerate(unique.tolist()):
            if key not in index:
                index[key] = len(index)
                fresh.append(i)
            ids[i] = index[key]
        src.append(np.repeat(frontier_ids, len(joint)))
        dst.append(ids[inverse.ravel()])
        gain.append(out.reward.astype(np.float64).sum(axis=1))
        rows = first[fresh]
        frontier = State(
            after.positions[rows], after.owner[rows], after.active[rows], after.steps[rows]
        )
        frontier_ids = ids[fresh]
    src, dst, gain = np.concatenate(src), np.concatenate(dst), np.concatenate(gain)
    n_states = len(index)
    done = np.zeros(n_states, dtype=bool)
    for key, i in index.items():
        done[i] = key % (base ** (n + p)) // (base**p) == 0
    value = np.where(done, 0.0, -np.inf)
    length = np.where(done, 0, 1 << 40)
    live = ~done[src]
    for _ in range(n_states + 2):
        q = np.where(live, gain + value[dst], -np.inf)
        best = np.full(n_states, -np.inf)
        np.maximum.at(best, src, q)
        best[done] = 0.0
        tie = np.where(live & (q == best[src]) & np.isfinite(q), 1 + length[dst], 1 << 40)
        fewest = np.full(n_states, 1 << 40)
        np.minimum.at(fewest, src, tie)
        fewest[done] = 0
        if np.array_equal(best, value) and np.array_equal(fewest, length):
            return float(value[0]), int(length[0])
        value, length = best, fewest
    raise AssertionError("the fixed point did not converge")


@st.composite
def fleet_maps(draw, heights=(3, 4), widths=(4, 5), robots=(2, 2), pieces=(0, 2)):
    height, width = draw(st.integers(*heights)), draw(st.integers(*widths))
    n_robots, n_pieces = draw(st.integers(*robots)), draw(st.integers(*pieces))
    cells = height * width
    order = draw(st.permutations(range(cells)))
    grid = [draw(st.sampled_from("....##")) for _ in range(cells)]
    for cell, char in zip(order, ["G"] + ["S"] * n_robots + ["P"] * n_pieces):
        grid[cell] = char
    text = "\n".join("".join(grid[r * width : (r + 1) * width]) for r in range(height))
    try:
        layout = parse_map(text)
    except MapError:
        assume(False)
    assume(all(_reaches_goal(layout, i) for i in range(n_robots)))
    return layout


def only(layout, robot: int, pieces: bool = True):
    """``layout`` with robot ``robot`` alone on it (and without the pieces if not ``pieces``)."""
    start = layout.starts[robot]
    rows = [
        "".join(
            "." if (ch == "S" and (r, c) != start) or (ch == "P" and not pieces) else ch
            for c, ch in enumerate(row)
        )
        for r, row in enumerate(layout.rows)
    ]
    return parse_map("\n".join(rows))


def _reaches_goal(layout, robot: int) -> bool:
    try:
        only(layout, robot, pieces=False)
    except MapError:
        return False
    return True


PROPERTY = settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.filter_too_much]
)


@PROPERTY
@given(layout=fleet_maps())
def test_two_robots_match_the_brute_force(layout):
    best, fewest = brute_force(layout)
    plan = solve(layout)
    assert plan.exact and (plan.total_return, plan.makespan) == (best, fewest)
    check_replay(layout, plan)


@PROPERTY
@given(layout=fleet_maps(pieces=(1, 2)))
def test_the_collect_action_matches_the_brute_force(layout):
    """Under collect="action" COLLECT is also a cheap way to wait, so the team optimum is no
    simple function of the thesis rule's: the brute force over the env's states decides."""
    best, fewest = brute_force(layout, collect="action")
    plan = solve(layout, collect="action")
    assert plan.exact and (plan.total_return, plan.makespan) == (best, fewest)
    check_replay(layout, plan, collect="action")


@pytest.mark.slow
@PROPERTY
@given(
    layout=fleet_maps(pieces=(1, 3)),
    capacity=st.sampled_from([1, 2]),
    collect=st.sampled_from(["step", "action"]),
)
def test_a_robot_capacity_matches_the_brute_force(layout, capacity, collect):
    """With a capacity (docs/RULES.md section 10.5) how many pieces each robot holds counts,
    and a loaded robot at the goal hands over and goes on while pieces are left: the brute
    force over the env's numbered states, stepped with the capacity, decides."""
    best, fewest = brute_force(layout, collect=collect, capacity=capacity)
    plan = solve(layout, collect=collect, capacity=capacity)
    assert plan.exact and (plan.total_return, plan.makespan) == (best, fewest)
    check_replay(layout, plan, collect=collect, capacity=capacity)


@pytest.mark.slow
def test_a_capacity_search_that_stops_brackets_the_optimum():
    """Three robots, capacity 1, the exact search cut short: the beam's plan (replayed in
    the env) and the open bound hold the brute force's optimum between them."""
    layout = parse_map("S.P.\nS#..\nS.PG")
    best, _ = brute_force(layout, capacity=1)
    exact = solve(layout, capacity=1)
    assert exact.exact and exact.total_return == best
    cut = solve_fleet(layout, max_states=20, beam_width=1, capacity=1)
    assert cut.states > 20 and cut.method == "beam"
    assert cut.lower <= best <= cut.upper and cut.exact == (cut.lower == cut.upper)
    check_replay(layout, cut, capacity=1)
    with pytest.raises(SolverError, match="with a robot capacity the fleet solver takes at most"):
        solve("fleet_8", capacity=2)


@PROPERTY
@given(
    layout=fleet_maps(heights=(2, 3), widths=(3, 4), robots=(3, 3), pieces=(0, 1)),
    rewards=st.sampled_from(
        [Rewards(), Rewards(piece=3, delivery=2, bump=-1), Rewards(piece=-2, robot_block=0)]
    ),
)
@pytest.mark.slow
def test_three_robots_and_other_rewards_match_the_brute_force(layout, rewards):
    best, fewest = brute_force(layout, rewards)
    plan = solve(layout, rewards)
    assert plan.exact and (plan.total_return, plan.makespan) == (best, fewest)
    check_replay(layout, plan, rewards)


def test_four_robots_match_the_brute_force():
    layout = parse_map("SS.\n.#P\nSSG\n")
    plan = solve(layout)
    assert (plan.total_return, plan.makespan) == brute_force(layout)
    check_replay(layout, plan)


# -- the bundled fleets in the env ----------------------------------------------------------


@pytest.mark.parametrize("name", FLEETS)
@pytest.mark.slow
def test_bundled_fleet_plans_replay_in_the_env(name):
    layout = load_map(name)
    plan = solve(name)
    assert isinstance(plan, FleetSolution) and plan.n_robots == layout.n_robots
    if layout.n_robots <= 6:  # beyond: a plan and a bound (test below)
        assert plan.exact and plan.bound == plan.total_return
    assert plan.pieces == layout.n_pieces
    check_replay(layout, plan)


@pytest.mark.parametrize("name, n", [("fleet_3", 2), ("complex_4", 2), ("simple_3", 3)])
def test_with_robots_solves_the_team(name, n):
    layout = load_map(name).with_robots(n)
    plan = solve(name, n_robots=n)
    assert plan == solve(layout) and plan.n_robots == n
    check_replay(layout, plan)


def test_one_robot_keeps_its_solution_and_the_fleet_search_agrees():
    for name in ("simple_1", "simple_3", "complex_2", "complex_4"):
        single = solve(name)
        assert type(single) is warehouse.Solution
        team = solve_fleet(load_map(name))
        assert (team.total_return, team.makespan) == (single.total_return, single.steps)
    assert solve("fleet_3", n_robots=1) == solve(load_map("fleet_3").with_robots(1))


def test_the_corridor_makes_one_robot_yield():
    """Both robots would reach the junction on the same step: one steps back and forth."""
    layout = load_map("fleet_corridor")
    plan = solve(layout)
    lone = [solve(only(layout, i, pieces=False)) for i in range(2)]
    assert [p.steps for p in lone] == [9, 9] and plan.exact, "each has 9 steps to the goal"
    assert sorted(plan.robot_steps) == [9, 11], "one robot loses two steps"
    assert plan.total_return == 400 - 20
    yielder = plan.robot_steps.index(11)
    moves = [joint[yielder] for joint in plan.actions[: plan.robot_steps[yielder]]]
    assert {warehouse.LEFT, warehouse.RIGHT} <= set(moves), "it turns back in the corridor"


def test_splitting_the_pieces_pays_off():
    layout = load_map("fleet_split")
    team = solve(layout)
    assert team.exact and team.pieces == layout.n_pieces == 4
    assert all(r > 0 for r in team.returns), "each robot delivers pieces"
    for fetcher in range(2):  # one robot fetches every piece, the other goes home
        others = [solve(only(layout, i, pieces=False)) for i in range(2) if i != fetcher]
        alone = solve(only(layout, fetcher)).total_return + sum(p.total_return for p in others)
        assert team.total_return > alone


def test_a_bounded_search_gives_a_plan_and_a_proven_bound():
    layout = load_map("fleet_3")
    exact = solve(layout)
    bounded = solve(layout, max_states=150)
    assert not bounded.exact or bounded.total_return == exact.total_return
    assert bounded.total_return <= exact.total_return <= bounded.bound
    check_replay(layout, bounded)
    assert bounded.states > 150


def test_the_fleet_limits_are_named():
    with pytest.raises(SolverError, match="robot_1 cannot reach the goal"):
        solve(parse_map("S.G\n###\nS#.\n"))
    with pytest.raises(SolverError, match="at most 16"):
        solve(parse_map("SSSSSSSSSSSSSSSSS\n................G\n"))
    with pytest.raises(SolverError, match="energy \\+ robot_block"):
        solve("fleet_3", Rewards(robot_block=5.0))
    with pytest.raises(SolverError, match="energy <= 0"):
        solve("fleet_3", Rewards(energy=1.0))


def test_the_bound_shares_pieces_exactly():
    """U of five robots (pairs merged, then the last) against every way to hand each piece
    still in the world to one of them."""
    layout = parse_map("SSSSS\n.P.P.\nP...G\n")
    search = _FleetSearch(layout, Rewards())
    rng = np.random.default_rng(0)
    for _ in range(5):
        cells = np.sort(rng.choice(search.f, 5, replace=False))
        remaining = int(rng.integers(0, 8))
        left = [j for j in range(3) if remaining >> j & 1]
        best = max(
            sum(
                search.alone[cell, sum(1 << j for j, r in zip(left, share) if r == i)]
                for i, cell in enumerate(cells)
            )
            for share in itertools.product(range(5), repeat=len(left))
        )
        assert search._upper_k(cells[None, :], np.array([remaining]))[0] == best


# -- Table 3.1 for fleets ---------------------------------------------------------------------


def test_classification_of_a_fleet():
    plan = solve("fleet_3")
    opt = plan.total_return
    grade = lambda reached, pieces, ret: classify(  # noqa: E731
        reached, pieces, 14, 4, team_return=ret, optimum=plan
    )
    assert grade([True, True, True], 4, opt) is TaskResult.OPTIMALLY
    assert grade([True, True, True], 4, opt - 2) is TaskResult.SUBOPTIMALLY
    assert grade([True, True, True], 3, opt - 200) is TaskResult.PARTIALLY
    assert grade([True, False, True], 4, opt) is TaskResult.FAILED
    assert grade([True, True, True], 0, -30) is TaskResult.FAILED
    assert classify([True, True], 4, 9, 4, team_return=opt, optimum=opt) is TaskResult.OPTIMALLY
    assert classify_episode("fleet_3", [True] * 3, 4, 14, team_return=opt) is TaskResult.OPTIMALLY
    assert (
        classify_episode("fleet_3", (True, True), 4, 14, team_return=opt, n_robots=2)
        is TaskResult.SUBOPTIMALLY  # two robots earn 776
    )
    assert classify_episode("simple_3", True, 3, 16) is TaskResult.OPTIMALLY
    with pytest.raises(TypeError, match="team_return"):
        classify([True, True], 4, 9, 4)


def test_classification_against_a_bound():
    inexact = FleetSolution(
        actions=(), total_return=700.0, makespan=0, sum_of_steps=0, pieces=4, n_pieces=4,
        returns=(), robot_steps=(), exact=False, bound=720.0, states=0,
    )  # fmt: skip
    grade = lambda ret: classify([True], 4, 0, 4, team_return=ret, optimum=inexact)  # noqa: E731
    assert grade(720.0) is TaskResult.OPTIMALLY
    assert grade(690.0) is TaskResult.SUBOPTIMALLY
    assert grade(700.0) is TaskResult.PERFORMED  # the plan's return: the optimum may be more
    assert grade(710.0) is TaskResult.PERFORMED, "between the plan and the bound: unknown"


@pytest.mark.slow
def test_a_fleet_beyond_the_exact_search_gets_a_greedy_plan_and_its_bound():
    """fleet_8 (8 robots, 4^8 joint moves per state): no A*; the bound of the start, lone
    robots sharing the pieces, and a plan from a beam over each robot's two best lone moves."""
    from warehouse.fleet_solver import _FleetSearch

    layout = load_map("fleet_8")
    plan = solve(layout)
    assert not plan.exact and plan.pieces == layout.n_pieces == 8
    check_replay(layout, plan)
    search = _FleetSearch(layout, Rewards())
    cells, masks = search.start()
    assert plan.bound == float(search.upper(cells, masks)[0]) >= plan.total_return
    assert plan.bound - plan.total_return <= 0.02 * plan.bound, "the plan is close to the bound"


def test_an_optimal_fleet_episode_in_the_env_is_optimally_performed(capsys):
    assert main(["rollout", "fleet_3", "--policy", "optimal"]) == 0
    out = capsys.readouterr().out
    assert "with 3 robots: optimally performed, team return 773 in 14 steps" in out
    assert main(["rollout", "fleet_3", "--robots", "2", "--max-steps", "30"]) == 0
    assert "with 2 robots: failed" in capsys.readouterr().out


# -- the command line -------------------------------------------------------------------------


def test_solve_json_of_a_fleet_and_of_one_robot(capsys):
    assert main(["solve", "fleet_3", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    plan = solve("fleet_3")
    assert data["steps"] == data["makespan"] == plan.makespan == len(data["actions"])
    assert data["return"] == plan.total_return and data["exact"] is True
    assert data["sum_of_steps"] == plan.sum_of_steps
    assert data["actions"] == [list(joint) for joint in plan.actions]
    assert main(["solve", "fleet_3", "--robots", "1", "--json"]) == 0
    single = json.loads(capsys.readouterr().out)
    assert set(single) == {"steps", "return", "actions"}
    assert all(isinstance(a, int) for a in single["actions"])
    assert main(["solve", "fleet_3", "--robots", "0"]) == 2


@pytest.mark.slow
def test_show_and_maps_give_the_team_optimum(capsys):
    assert main(["show", "fleet_3"]) == 0
    out = capsys.readouterr().out
    assert "team optimum for 3 robots: makespan 14 steps, 27 robot-steps, return 773" in out
    assert out.count("\nrobot_") == 3
    assert main(["maps"]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    for name in FLEETS:
        plan = solve(name)
        text = f"{plan.makespan} steps, {plan.total_return:g}"
        if plan.exact:
            text += " (team)"
        else:  # a plan and its proven bound
            text = f"at most {plan.bound:g} (team; a plan of {text})"
        assert text in lines[name]


@pytest.mark.slow
def test_the_rules_list_the_bundled_fleets_with_their_team_optima():
    """docs/RULES.md section 6.4's table is the solver's and the gamma ceiling's."""
    from tests.helpers import ROOT

    text = (ROOT / "docs" / "RULES.md").read_text()
    for name in FLEETS:
        layout, plan = load_map(name), solve(name)
        try:
            c = warehouse.gamma_ceiling(name, 0.95)
            ceiling = f"{c.makespan}, {c.total_return:g}"
        except SolverError:
            ceiling = "too large"
        optimum = f"{plan.total_return:g}"
        if not plan.exact:
            optimum = f"at most {plan.bound:g} (a plan of {plan.total_return:g})"
        row = next(line for line in text.splitlines() if line.startswith(f"| `{name}`"))
        numbers = [cell.strip() for cell in row.strip("|").split("|")][1:]
        assert numbers == [
            str(layout.n_robots),
            str(layout.n_pieces),
            str(plan.makespan),
            str(plan.sum_of_steps),
            optimum,
            ceiling,
        ], name


@pytest.mark.parametrize("rows", [3, 300])  # both of best_split's ways: gather and pair loop
def test_best_split_is_the_best_of_every_split_of_every_piece_set(rows):
    from warehouse.values import best_split

    rng = np.random.default_rng(rows)
    pieces = 4
    left = rng.normal(size=(rows, 1 << pieces))
    right = rng.normal(size=(1, 1 << pieces))  # broadcast against left
    want = np.full((rows, 1 << pieces), -np.inf)
    for r in range(rows):
        for a in range(1 << pieces):
            for s in range(1 << pieces):
                if s & ~a == 0:  # S within A: the right group takes S, the left the rest
                    want[r, a] = max(want[r, a], left[r, a & ~s] + right[0, s])
    np.testing.assert_array_equal(best_split(left, right), want)
