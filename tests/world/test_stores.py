"""Shelved stores (warehouse/stores.py): valid, solvable fleet layouts in a store's shape,
rebuilt from their names and drawn by a layout source."""

from __future__ import annotations

import numpy as np
import pytest

import warehouse
from warehouse import GeneratorError, generate_store, load_map, parse_map, solve
from warehouse.layouts import LayoutSourceError, layout_source
from warehouse.types import grid_layers


def aisles_connected(layout) -> bool:
    """Every free cell reaches every other one (the goal crossed too): one aisle grid."""
    free = [(r, c) for r in range(layout.height) for c in range(layout.width)
            if not layout.walls[r, c]]  # fmt: skip
    layers = grid_layers(layout.height, layout.width, [free[0]],
                         lambda r, c: not layout.walls[r, c])  # fmt: skip
    return sum(len(layer) for layer in layers) == len(free)


@pytest.mark.parametrize(("rows", "cols", "pieces", "robots"),
                         [(5, 5, 1, 1), (8, 9, 3, 1), (9, 12, 4, 3),
                          pytest.param(12, 12, 6, 6, marks=pytest.mark.slow)])  # fmt: skip
def test_stores_are_valid_solvable_and_rebuilt_from_their_names(rows, cols, pieces, robots):
    for seed in range(3):
        store = generate_store(rows, cols, pieces, robots, seed)
        again = parse_map("\n".join(store.rows))  # the map checks of every map file
        assert again.rows == store.rows and store.shape == (rows, cols)
        assert (store.n_pieces, store.n_robots) == (pieces, robots)
        walls = store.walls
        assert not walls[0].any() and not walls[-1].any(), "the border rows are aisles"
        assert not walls[:, 0].any() and not walls[:, -1].any(), "the border columns too"
        assert aisles_connected(store)
        assert load_map(store.name).rows == store.rows
        assert generate_store(rows, cols, pieces, robots, seed).rows == store.rows
        plan = solve(store)
        if robots == 1:  # one robot collects every piece
            assert plan.pieces == pieces
        else:  # the team's plan, exact or with its interval
            assert plan.pieces == pieces and plan.lower <= plan.upper
    assert generate_store(8, 9, 3, 1, 0).rows != generate_store(8, 9, 3, 1, 1).rows


def test_pieces_lie_on_picking_faces_while_there_are_some():
    store = generate_store(10, 10, 5, 2, seed=4)
    for r, c in store.pieces:
        beside = [(r + dr, c + dc) for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))]
        assert any(0 <= a < 10 and 0 <= b < 10 and store.walls[a, b] for a, b in beside)


def test_a_store_source_draws_stores_and_reads_back():
    source = layout_source("generated:8-10x8-10:p2-3:r2:store")
    assert source.spec == "generated:8-10x8-10:p2-3:store:r2"
    assert layout_source(source.spec).spec == source.spec
    layouts = source.first(4, "validation")
    assert all(x.name.startswith("generated-store-") and x.n_robots == 2 for x in layouts)
    assert layout_source({"rows": 6, "cols": 7, "pieces": 1, "store": True}).store
    world = warehouse.parallel_env(layouts=source.spec, observation="agnostic",
                                   observation_max="10x10:p3")  # fmt: skip
    obs, _ = world.reset(seed=0)
    assert set(obs) == {"robot_0", "robot_1"} and np.isfinite(world.optimum())


@pytest.mark.parametrize(("spec", "message"), [
    ("generated:4x6:p1:store", "a store is at least 5x5"),
    ({"rows": 6, "cols": 6, "pieces": 1, "store": True, "walls": 0.1}, "drop w"),
    ({"rows": 6, "cols": 6, "pieces": 1, "store": "yes"}, "store must be true or false"),
    ("generated:6x6:p1:store:store", "repeated field 'store'"),
])  # fmt: skip
def test_bad_store_requests_name_the_problem(spec, message):
    with pytest.raises(LayoutSourceError, match=message):
        layout_source(spec)


def test_impossible_stores_name_the_problem():
    with pytest.raises(GeneratorError, match="rows must be an integer >= 5"):
        generate_store(4, 8, 1)
    with pytest.raises(GeneratorError, match="no 5x5 store with 22 pieces"):
        generate_store(5, 5, 22, 2)  # 25 cells, the shelves take some
