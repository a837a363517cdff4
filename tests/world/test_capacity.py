"""Robot capacity (docs/RULES.md section 10.5): pickup and delivery, through the world
description, the rules, the compiled tables, the solver, the ceiling, both envs and the CLI.
The solver is checked against an independent search written from the rule's text."""

from __future__ import annotations

import json

import numpy as np
import pytest

import warehouse
from warehouse.maps import parse_map
from warehouse.types import DELIVERED

#: Hand-written maps in shapes the rule makes interesting: pieces on both sides of the goal,
#: a corridor through the goal, a dead end behind a piece.
MAPS = [
    "P.G.P\nS....",
    "S.P\n.#.\nPGP",
    "P#..P\n.#.#.\nS...G",
    "SP.GP.P\n##...##",
]


def _best_by_hand(text: str, capacity: int | None, rewards=warehouse.Rewards()) -> float:
    """The best return by value iteration over (cell, piece states), the rule written out
    from docs/RULES.md: a move into a wall or off the grid is a bump; entering a piece's cell
    collects it while the robot holds fewer than ``capacity``; entering the goal pays
    ``delivery`` per piece held and ends the episode if the robot held none or no piece is
    left in the world, else the robot goes on from the goal with nothing."""
    rows = text.splitlines()
    height, width = len(rows), len(rows[0])
    pieces = [(r, c) for r in range(height) for c in range(width) if rows[r][c] == "P"]
    start = next((r, c) for r in range(height) for c in range(width) if rows[r][c] == "S")
    goal = next((r, c) for r in range(height) for c in range(width) if rows[r][c] == "G")
    limit = len(pieces) if capacity is None else capacity
    cells = [(r, c) for r in range(height) for c in range(width) if rows[r][c] != "#"]
    # a piece's state: 0 in the world, 1 held, 2 delivered
    from itertools import product

    states = [(cell, code) for cell in cells for code in product((0, 1, 2), repeat=len(pieces))]
    value = {s: -1e9 for s in states}
    for _ in range(4 * len(states)):
        changed = False
        for cell, code in states:
            best = -1e9
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                r, c = cell[0] + dr, cell[1] + dc
                if not (0 <= r < height and 0 <= c < width) or rows[r][c] == "#":
                    best = max(best, rewards.energy + rewards.bump + value[(cell, code)])
                    continue
                new = list(code)
                gain = rewards.energy
                held = new.count(1)
                if (r, c) in pieces:
                    i = pieces.index((r, c))
                    if new[i] == 0 and held < limit:
                        new[i], gain = 1, gain + rewards.piece
                if (r, c) == goal:
                    gain += rewards.delivery * held
                    if held == 0 or 0 not in new or capacity is None:
                        best = max(best, gain)  # the episode ends here
                        continue
                    new = [2 if x == 1 else x for x in new]
                best = max(best, gain + value[((r, c), tuple(new))])
            if best > value[(cell, code)] + 1e-9:
                value[(cell, code)], changed = best, True
        if not changed:
            break
    return value[(start, (0,) * len(pieces))]


@pytest.mark.parametrize("capacity", [None, 1, 2])
@pytest.mark.parametrize("text", MAPS)
def test_the_solver_equals_an_independent_search(text, capacity):
    layout = parse_map(text, name="hand")
    plan = warehouse.solve(layout, capacity=capacity)
    assert plan.total_return == _best_by_hand(text, capacity)
    env = warehouse.parallel_env(map=layout, capacity=capacity)  # the plan replays
    env.reset(seed=0)
    total = 0.0
    for action in plan.actions:
        _, reward, term, trunc, info = env.step({"robot_0": action})
        total += reward["robot_0"]
    assert total == plan.total_return and term["robot_0"]
    if capacity is not None:
        assert info["robot_0"]["delivered"] + info["robot_0"]["carrying"] == plan.pieces


@pytest.mark.parametrize("seed", range(4))
def test_the_solver_equals_the_independent_search_on_generated_maps(seed):
    layout = warehouse.generate_map(4, 4, 3, seed=seed)
    text = "\n".join(layout.rows)
    for capacity in (1, 2):
        assert warehouse.solve(layout, capacity=capacity).total_return == _best_by_hand(
            text, capacity
        )


def test_the_rule_step_by_step():
    """Full hands pass a piece by; a loaded arrival hands over and goes on; an empty arrival
    ends the episode; pieces handed over show 0.5 in the pieces array."""
    layout = parse_map("SPPG.\n#####", name="row")
    env = warehouse.parallel_env(map=layout, capacity=1, vision=0, position=False)
    obs, _ = env.reset(seed=0)
    right, left = warehouse.RIGHT, warehouse.LEFT
    steps = [
        (right, 99.0, False, [1, 0]),  # collects the first piece
        (right, -1.0, False, [1, 0]),  # full: the second stays in the world
        (right, 99.0, False, [0.5, 0]),  # the goal: hands it over, goes on
        (left, 99.0, False, [0.5, 1]),  # back for the second
        (right, 99.0, True, [0.5, 0.5]),  # hands it over: nothing left in the world, ends
    ]
    for action, reward, done, array in steps:
        obs, rewards, terms, _, infos = env.step({"robot_0": action})
        assert rewards["robot_0"] == reward and terms["robot_0"] == done
        assert obs["robot_0"].tolist() == array
    assert infos["robot_0"]["delivered"] == 2 and infos["robot_0"]["carrying"] == 0


def test_an_empty_handed_arrival_ends_the_episode():
    layout = parse_map("S.GP\n....", name="row")
    env = warehouse.parallel_env(map=layout, capacity=2)
    env.reset(seed=0)
    env.step({"robot_0": warehouse.RIGHT})
    _, reward, term, _, _ = env.step({"robot_0": warehouse.RIGHT})
    assert term["robot_0"] and reward["robot_0"] == -1.0


def test_a_capacity_of_the_piece_count_loses_nothing_against_the_thesis():
    """With room for every piece the only difference is that a loaded robot may pass through
    the goal, which can only help."""
    for name in ("simple_1", "simple_3", "complex_2", "complex_4"):
        layout = warehouse.load_map(name)
        free = warehouse.solve(layout, capacity=layout.n_pieces).total_return
        assert free >= warehouse.solve(layout).total_return
        assert warehouse.solve(layout, capacity=1).total_return <= free


def test_the_vector_env_and_the_tables_follow_the_rule():
    """The compiled tables (3^P states), the vector env and the single env agree."""
    from warehouse import rules
    from warehouse.tables import compile_transitions

    layout = warehouse.load_map("complex_4")
    table = compile_transitions(layout, capacity=2)
    assert table.n_states == int((~layout.walls).sum()) * 3**4
    states = table.states()
    for action in range(4):
        after, out = rules.step(layout, states, np.full((table.n_states, 1), action), capacity=2)
        assert np.array_equal(out.reward[:, 0], table.reward[:, action])
        assert np.array_equal(out.terminated[:, 0], table.terminated[:, action])
    vec = warehouse.vector_env(3, map="complex_4", capacity=2, max_steps=60)
    single = [
        warehouse.PieceCollectEnv(map="complex_4", capacity=2, max_steps=60) for _ in range(3)
    ]
    obs, info = vec.reset(seed=0)
    assert "delivered" in info and info["_delivered"].all()
    for i, env in enumerate(single):
        assert np.array_equal(env.reset(seed=i)[0], obs[i])
    plan = warehouse.solve("complex_4", capacity=2).actions
    for t, action in enumerate(plan):
        obs, reward, term, _, info = vec.step(np.full(3, action))
        for i, env in enumerate(single):
            o, r, d, _, _ = env.step(action)
            assert np.array_equal(o, obs[i]) and r == reward[i] and d == term[i], t
    assert term.all() and (info["delivered"] == 4).all()


def test_capacity_through_the_world_the_ceiling_and_fleets():
    world = warehouse.World.of(map="simple_3", capacity=1)
    assert warehouse.solve(world) == warehouse.solve("simple_3", capacity=1)
    ceiling = warehouse.gamma_ceiling(world, 0.95)
    assert ceiling.total_return <= warehouse.solve(world).total_return
    with pytest.raises(ValueError, match="capacity must be None or a positive integer"):
        warehouse.World.of(map="simple_3", capacity=0)
    fleet = warehouse.parallel_env(map="fleet_3", capacity=1)  # the rules step it
    fleet.reset(seed=0)
    assert fleet.backend == "rules"
    team = warehouse.solve("fleet_3", capacity=1)  # one piece a trip: less than without
    assert team.exact and team.total_return == 769.0 < warehouse.solve("fleet_3").total_return
    assert warehouse.gamma_ceiling("fleet_3", 0.95, capacity=1).total_return <= 769.0
    with pytest.raises(ValueError, match="does not serve a robot capacity"):
        warehouse.parallel_env(map="simple_3", capacity=1, backend="table")
    state = fleet.state_arrays
    assert (state.owner > DELIVERED).all()


def test_the_command_line_solves_with_a_capacity(capsys):
    from warehouse.cli import main

    assert main(["solve", "simple_3", "--capacity", "1", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["return"] == warehouse.solve("simple_3", capacity=1).total_return == 580.0
    assert main(["solve", "simple_3", "--capacity", "0"]) == 2
    assert "--capacity: must be at least 1" in capsys.readouterr().err
