"""The exact solver and the Table 3.1 classification."""

from __future__ import annotations

import pytest

import warehouse
from tests.helpers import ALL_MAPS
from warehouse import Rewards, SolverError, TaskResult, classify, classify_episode, parse_map, solve


def replay(name_or_layout, actions, rewards=None):
    env = warehouse.parallel_env(map=name_or_layout, rewards=rewards)
    env.reset()
    total, terms = 0.0, {}
    for action in actions:
        _, r, terms, _, infos = env.step({"robot_0": action})
        total += r["robot_0"]
    return total, terms.get("robot_0"), infos["robot_0"]["carrying"]


@pytest.mark.parametrize("name", ALL_MAPS)
def test_plan_replayed_in_the_env_earns_the_optimum(name):
    """Robot 0 alone on every bundled map (fleets: tests/world/test_fleet_solver.py)."""
    plan = solve(name, n_robots=1)
    assert plan == solve(warehouse.load_map(name).with_robots(1))
    total, terminated, pieces = replay(warehouse.load_map(name).with_robots(1), plan.actions)
    assert terminated and pieces == plan.pieces == warehouse.load_map(name).n_pieces
    assert total == plan.total_return == 200 * plan.pieces - plan.steps
    assert plan.as_dict()["steps"] == plan.steps


def test_configured_rewards_change_the_optimum():
    layout = parse_map("S.G\n...\nP..\n")
    default = solve(layout)
    assert (default.steps, default.pieces, default.total_return) == (6, 1, 194.0)
    stingy = Rewards(piece=1, delivery=1)
    plan = solve(layout, stingy)
    assert (plan.steps, plan.pieces, plan.total_return) == (2, 0, -2.0)  # skip the piece
    assert plan.min_steps == 6
    total, terminated, _ = replay(layout, plan.actions, rewards=stingy)
    assert terminated and total == -2.0


def test_paying_cycles_are_refused():
    with pytest.raises(SolverError, match="energy <= 0"):
        solve("simple_1", Rewards(energy=1.0))
    with pytest.raises(SolverError, match="energy <= 0 and energy \\+ bump <= 0"):
        solve("simple_1", Rewards(bump=5.0))


def test_too_large_layouts_are_refused_quickly():
    rows = ["S" + "." * 39] + ["." * 40 for _ in range(38)] + ["." * 39 + "G"]
    rows[5] = "P" * 40
    layout = parse_map("\n".join(rows))
    with pytest.raises(
        SolverError, match=r"single-robot states .* the exact solver does not search"
    ):
        solve(layout)


def test_classification_table_3_1():
    assert classify(False, 3, 10, 3, 16) is TaskResult.FAILED
    assert classify(True, 0, 10, 3, 16) is TaskResult.FAILED
    assert classify(True, 2, 10, 3, 16) is TaskResult.PARTIALLY
    assert classify(True, 3, 17, 3, 16) is TaskResult.SUBOPTIMALLY
    assert classify(True, 3, 16, 3, 16) is TaskResult.OPTIMALLY
    assert str(TaskResult.OPTIMALLY) == "optimally performed"
    assert [r.value for r in TaskResult] == [
        "failed",
        "partially performed",
        "suboptimally performed",
        "optimally performed",
        "performed, optimum unknown",  # not the thesis's: maps beyond the exact solver
    ]
    assert classify_episode("simple_3", True, 3, 16) is TaskResult.OPTIMALLY
    assert classify_episode("simple_3", True, 3, 18) is TaskResult.SUBOPTIMALLY


def test_classify_episode_is_the_one_grading_entry_for_one_robot_and_fleets():
    """The world's one grading entry: one robot against its minimum (a flag or a one-element
    list), a fleet against its team optimum, a map beyond the solver without it, and the
    collect rule's own minimum."""
    from warehouse import classify_episode, generate_map, solve

    best = solve("simple_3")
    assert classify_episode("simple_3", True, 3, best.min_steps) is TaskResult.OPTIMALLY
    assert classify_episode("simple_3", [True], 3, best.min_steps + 1) is TaskResult.SUBOPTIMALLY
    team = solve("fleet_corridor")
    assert classify_episode(
        "fleet_corridor", [True, True], 2, 0, team_return=team.total_return
    ) is TaskResult.OPTIMALLY  # fmt: skip
    big = generate_map(12, 12, 14, seed=2)
    assert classify_episode(big, True, 14, 400) is TaskResult.PERFORMED
    collect = solve("simple_3", collect="action")
    assert collect.min_steps > best.min_steps
    steps = collect.min_steps
    assert classify_episode("simple_3", True, 3, steps, collect="action") is TaskResult.OPTIMALLY
    assert classify_episode("simple_3", True, 3, steps) is TaskResult.SUBOPTIMALLY


def test_run_episode_plays_a_policy_and_grades_it_like_the_optimum_says():
    """The one episode runner: the optimal plan of simple_3 is optimally performed with the
    optimum's return and steps; a fleet's joint plan likewise; a policy that never moves
    fails at the step limit."""
    import warehouse
    from warehouse.episodes import run_episode

    plan = warehouse.solve("simple_3")
    env = warehouse.parallel_env(map="simple_3")
    episode = run_episode(env, lambda e, obs: {"robot_0": plan.actions[e.state_arrays.steps[0]]})
    assert (episode.result, episode.total_return, episode.steps) == (
        TaskResult.OPTIMALLY, plan.total_return, plan.steps,
    )  # fmt: skip
    assert episode.delivered == episode.pieces == 3 and episode.reached == (True,)
    team = warehouse.solve("fleet_corridor")
    fleet = warehouse.parallel_env(map="fleet_corridor")
    names = fleet.possible_agents

    def joint(e, obs):
        step = e.state_arrays.steps[0]
        moves = team.actions[step] if step < len(team.actions) else (0,) * len(names)
        return {a: int(moves[names.index(a)]) for a in obs}

    played = run_episode(fleet, joint)
    assert played.result is TaskResult.OPTIMALLY and played.total_return == team.total_return
    assert played.robots_at_goal == 2
    still = run_episode(warehouse.parallel_env(map="simple_3", max_steps=5),
                        lambda e, obs: {a: warehouse.UP for a in obs})  # fmt: skip
    assert still.result is TaskResult.FAILED and still.steps == 5 and not still.reached_goal
