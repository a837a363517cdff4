"""The map generator (valid, solvable, reproducible) and the discount's ceiling."""

from __future__ import annotations

import json
from collections import deque

import numpy as np
import pytest

import warehouse
from warehouse import GeneratorError, Rewards, SolverError, TaskResult, gamma_ceiling
from warehouse.cli import main
from warehouse.generator import generate_map, generated_text, parse_size


def _reachable_without_goal(layout) -> set:
    """Cells robot 0 can enter from its start without passing through the goal (a plain BFS
    on the rows, independent of the generator's own check)."""
    start, seen = layout.starts[0], {layout.starts[0]}
    queue = deque([start])
    while queue:
        r, c = queue.popleft()
        for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
            inside = 0 <= rr < layout.height and 0 <= cc < layout.width
            if inside and layout.rows[rr][cc] not in "#G" and (rr, cc) not in seen:
                seen.add((rr, cc))
                queue.append((rr, cc))
    return seen


@pytest.mark.slow
def test_thousands_of_generated_maps_parse_validate_and_are_solved_with_every_piece():
    rng = np.random.default_rng(0)
    for seed in range(2000):
        rows, cols = (int(x) for x in rng.integers(2, 11, size=2))
        pieces = int(rng.integers(0, min(5, rows * cols - 2) + 1))
        walls = float(rng.choice([0.0, 0.1, 0.2, 0.3]))
        layout = warehouse.generate_map(rows, cols, pieces, walls=walls, seed=seed)
        assert layout.shape == (rows, cols) and layout.n_pieces == pieces
        again = warehouse.parse_map(generated_text(layout))  # the text is a valid map file
        assert again.rows == layout.rows
        region = _reachable_without_goal(layout)
        assert all(p in region for p in layout.pieces)
        r, c = layout.goal
        assert any(n in region for n in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)))
        if seed % 10 == 0:  # the exact solver: every piece, then the goal
            plan = warehouse.solve(layout)
            assert plan.pieces == pieces and plan.steps == plan.min_steps


def test_generated_fleets_have_a_team_plan():
    for seed in range(30):
        layout = warehouse.generate_map(4, 5, 2, robots=2, walls=0.15, seed=seed)
        assert layout.n_robots == 2
        plan = warehouse.solve(layout)
        assert plan.pieces == 2 and all(s > 0 for s in plan.robot_steps)


def test_same_arguments_same_text_and_other_seeds_other_maps():
    first = generated_text(warehouse.generate_map(8, 9, 4, walls=0.25, seed=11))
    assert first == generated_text(warehouse.generate_map(8, 9, 4, walls=0.25, seed=11))
    others = {
        generated_text(warehouse.generate_map(8, 9, 4, walls=0.25, seed=s)) for s in range(20)
    }
    assert len(others) == 20


@pytest.mark.parametrize(
    "args, message",
    [
        ((1, 8, 1), "the size must be at least 2x2"),
        ((3, 3, 9), "9 pieces, 1 robot and the goal need 11 cells; a 3x3 map has 9"),
        ((5, 5, 1, 1, 1.0), "walls must be a fraction in [0, 1)"),
        ((5, 5, -1), "pieces must be an integer >= 0"),
        ((5, 5, 3, 1, 0.97), "no solvable 5x5 map with 3 pieces and 1 robot in 1000 draws"),
    ],
)
def test_impossible_requests_name_the_problem(args, message):
    with pytest.raises(GeneratorError) as info:
        warehouse.generate_map(*args)
    assert message in str(info.value)


def test_generate_command_prints_writes_and_refuses_with_exit_2(tmp_path, capsys):
    assert main(["generate", "--size", "6x7", "--pieces", "3", "--seed", "5"]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("; warehouse generate --size 6x7 --pieces 3")
    assert warehouse.parse_map(printed).rows == warehouse.generate_map(6, 7, 3, seed=5).rows
    out = tmp_path / "m.txt"
    assert (
        main(["generate", "--size", "6x7", "--pieces", "3", "--seed", "5", "--out", str(out)]) == 0
    )
    assert out.read_text() == printed and "wrote" in capsys.readouterr().out
    for bad in (["--size", "6by7"], ["--size", "1x7"], ["--size", "3x3", "--pieces", "12"]):
        argv = ["generate", "--pieces", "3", "--seed", "1", *bad]
        if bad[-1] == "12":
            argv = ["generate", "--seed", "1", *bad]
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("warehouse: error:")


# -- the discount's ceiling --------------------------------------------------------------------


def _discounted_best(layout, gamma: float, depth: int) -> float:
    """The best discounted return by exhaustive search over action sequences (independent of
    the value iteration), depth-limited: exact for tiny maps."""
    from warehouse import rules

    def best(state, left):
        if left == 0:
            return 0.0
        values = []
        for action in range(4):
            nxt, out = rules.step(layout, state, np.array([[action]]))
            reward = float(out.reward[0, 0])
            values.append(reward if out.terminated[0, 0] else reward + gamma * best(nxt, left - 1))
        return max(values)

    return best(rules.initial_state(layout), depth)


@pytest.mark.slow
def test_ceiling_follows_the_discounted_optimum_found_by_brute_force():
    layout = warehouse.parse_map("S.P\nP.G")
    for gamma in (0.5, 0.9):
        ceiling = gamma_ceiling(layout, gamma)
        # replay the ceiling's episode and discount it: it must match the brute force
        from warehouse.ceiling import optimal_action_values
        from warehouse.tables import compile_transitions

        q = optimal_action_values(compile_transitions(layout), gamma)
        table = compile_transitions(layout)
        brute = _discounted_best(layout, gamma, 7)  # the best plan takes 5 steps
        assert q[table.start].max() == pytest.approx(brute, abs=1e-6)
        assert ceiling.reached_goal


def test_ceiling_of_the_thesis_discount_on_the_larger_map_and_with_gamma_099():
    low = gamma_ceiling("warehouse_10x12", 0.95)
    assert (low.total_return, low.steps, low.pieces) == (770.0, 30, 4)
    assert low.result is TaskResult.PARTIALLY
    high = gamma_ceiling("warehouse_10x12", 0.99)
    assert (high.total_return, high.steps, high.pieces) == (960.0, 40, 5)
    assert high.result is TaskResult.OPTIMALLY
    for name in ("simple_1", "simple_3", "complex_2", "complex_4"):
        assert gamma_ceiling(name, 0.95).total_return == warehouse.solve(name).total_return


def test_ceiling_refuses_bad_gammas():
    for gamma in (0, 1.5, -0.1):
        with pytest.raises(SolverError, match="gamma must be a number in"):
            gamma_ceiling("simple_3", gamma)
    assert gamma_ceiling("simple_3", 1).total_return == 584
    assert gamma_ceiling("simple_3", 0.95, Rewards(piece=10.0)).pieces <= 3


def test_solve_and_maps_show_the_ceiling(capsys):
    assert main(["solve", "warehouse_10x12", "--gamma", "0.95", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["return"] == 960 and data["ceiling"] == {"return": 770.0, "steps": 30, "pieces": 4}
    assert main(["solve", "simple_3", "--json"]) == 0
    assert "ceiling" not in json.loads(capsys.readouterr().out)
    assert main(["maps", "warehouse_10x12", "simple_3"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "gamma 0.95 ceiling" in lines[0] and len(lines) == 3
    row = next(line for line in lines if line.startswith("warehouse_10x12"))
    assert "30 steps, 770 (4 of 5 pieces)" in row
    assert main(["maps", "warehouse_10x12", "--gamma", "0.99"]) == 0
    row = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("warehouse_10x12"))
    assert row.rstrip().endswith("40 steps, 960")
    assert main(["solve", "fleet_3", "--gamma", "0.95", "--json"]) == 0  # the team's ceiling
    data = json.loads(capsys.readouterr().out)
    assert data["return"] == 773 and data["makespan"] == 14
    assert {k: data["ceiling"][k] for k in ("return", "makespan", "pieces", "result")} == {
        "return": 771.0, "makespan": 12, "pieces": 4, "result": "suboptimally performed"
    }  # fmt: skip
    assert main(["solve", "fleet_3", "--gamma", "0.95"]) == 0
    assert "gamma 0.95 ceiling (team): makespan 12 steps, team return 771, 4 of 4 pieces" in (
        capsys.readouterr().out
    )
    assert main(["maps", "fleet_3"]) == 0
    row = next(x for x in capsys.readouterr().out.splitlines() if x.startswith("fleet_3"))
    assert row.rstrip().endswith("12 steps, 771 (team)")
    assert main(["solve", "fleet_3", "--gamma", "1.5"]) == 2
    assert main(["maps", "--gamma", "2"]) == 2
    assert parse_size("7X9") == (7, 9)


def test_a_request_the_team_solver_refuses_names_the_solver_not_the_walls():
    with pytest.raises(GeneratorError, match="the team solver found no plan") as caught:
        generate_map(6, 6, 2, robots=17, walls=0.0, seed=1)
    assert "lower --walls" not in str(caught.value) and "at most 16" in str(caught.value)
    with pytest.raises(GeneratorError, match="lower --walls"):  # walls that wall everyone in
        generate_map(2, 2, 1, robots=1, walls=0.99, seed=0)


def test_generator_region_is_the_plain_search_on_random_grids():
    """The generator's bit-mask growth finds the cells a plain BFS (this file's, on the rows)
    finds, on random walls, goals and starts of many shapes: a shift that wrapped a row or
    a goal that let the search through it would show here."""
    from warehouse.generator import _region

    rng = np.random.default_rng(7)
    for _ in range(400):
        rows, cols = (int(n) for n in rng.integers(2, 12, size=2))
        wall = rng.random((rows, cols)) < rng.uniform(0.0, 0.5)
        free = np.flatnonzero(~wall)
        if len(free) < 2:
            continue
        goal, start = (int(c) for c in rng.choice(free, size=2, replace=False))
        grid = np.where(wall, "#", ".")
        grid.flat[goal], grid.flat[start] = "G", "S"
        layout = warehouse.Layout(tuple("".join(row) for row in grid))
        expected = {r * cols + c for r, c in _reachable_without_goal(layout)}
        if any(divmod(cell, cols) in _neighbours(divmod(goal, cols)) for cell in expected):
            expected.add(goal)
        mask = _region(wall, goal, start)
        found = {cell for cell in range(rows * cols) if mask >> (cell + cell // cols) & 1}
        assert found == expected, (layout.rows, sorted(found ^ expected))


def _neighbours(cell: tuple[int, int]) -> set[tuple[int, int]]:
    r, c = cell
    return {(r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)}


def test_a_generated_layouts_filled_in_fields_equal_those_parsed_from_its_rows():
    """``Layout.from_cells`` fills walls, goal, starts and pieces from the generator's draw;
    a layout parsed back from the same rows (nothing filled in) must agree field by field."""
    rng = np.random.default_rng(3)
    for seed in range(300):
        rows, cols = (int(x) for x in rng.integers(3, 9, size=2))
        robots = 1 + int(seed % 7 == 0)
        pieces = int(rng.integers(0, min(4, rows * cols - 1 - robots) + 1))
        made = generate_map(rows, cols, pieces, robots, walls=0.2, seed=seed)
        parsed = warehouse.Layout(made.rows)
        assert made.goal == parsed.goal and made.starts == parsed.starts
        assert made.pieces == parsed.pieces
        assert made.walls.dtype == parsed.walls.dtype == bool
        assert np.array_equal(made.walls, parsed.walls) and not made.walls.flags.writeable
        assert np.array_equal(made.piece_index, parsed.piece_index)


def test_the_generated_levels_are_the_published_ones():
    """The training and held-out levels are a function of their seeds alone: a faster
    generator must draw the same maps, or every held-out grade in docs/ changes. The digest
    is of the rows of 300 levels per split of two one-robot sources and 30 of a fleet."""
    import hashlib

    from warehouse.layouts import layout_source

    digest = hashlib.sha256()
    for spec, count in (("generated:3-9x3-9:p0-4:w0.3", 300), ("generated:5-7x5-7:p1-3:w0.2", 300),
                        ("generated:4-6x4-6:p1-3:r2:w0.1", 30)):  # fmt: skip
        source = layout_source(spec)
        for split in ("train", "test"):
            for level in range(count):
                digest.update("\n".join(source.layout(level, split).rows).encode() + b"|")
    assert digest.hexdigest() == "ab19e2a8aa70f22d36f2ffdcc6acadaf19ea4e7ca53e1293829c248753bf38d3"
