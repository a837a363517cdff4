"""The world's state (docs/RULES.md section 6.5) against a reference built cell by cell from
the map's text and the state's fields."""

from __future__ import annotations

import numpy as np
import pytest

import warehouse
from warehouse import rules
from warehouse.types import LayoutSet, ObservationConfig, Rewards
from warehouse.world_state import world_state, world_state_size


def _reference(layout, positions, active, owner, pieces, rows, cols, slots) -> np.ndarray:
    """One world's state, written out from the map's characters: every cell of every layer
    decided on its own."""
    n = len(active)
    parts = []
    grid = [[layout.rows[r][c] if r < layout.height and c < layout.width else "#"
             for c in range(cols)] for r in range(rows)]  # fmt: skip
    parts.append([1.0 if grid[r][c] == "#" else 0.0 for r in range(rows) for c in range(cols)])
    parts.append([1.0 if grid[r][c] == "G" else 0.0 for r in range(rows) for c in range(cols)])
    lying = {tuple(pieces[p]) for p in range(len(owner)) if owner[p] == -1}
    parts.append([1.0 if (r, c) in lying else 0.0 for r in range(rows) for c in range(cols)])
    for i in range(n):
        here = tuple(positions[i]) if active[i] else None
        parts.append([1.0 if (r, c) == here else 0.0 for r in range(rows) for c in range(cols)])
    held = [[0.0] * n for _ in range(slots)]
    for p, who in enumerate(owner):
        if who >= 0:
            held[p][who] = 1.0
    parts.append([x for row in held for x in row])
    return np.array([x for part in parts for x in part], dtype=np.float32)


@pytest.mark.parametrize("name", ["simple_3", "complex_4", "fleet_3", "fleet_4"])
def test_the_state_of_a_random_rollout_is_the_reference(name):
    """Through the env (the default ``state="world"``), at every step of random episodes."""
    env = warehouse.parallel_env(map=name, max_steps=60)
    layout = warehouse.load_map(name)
    rng = np.random.default_rng(0)
    seen = {"held": False, "left": False}

    def check() -> None:
        state = env.state_arrays
        expected = _reference(
            layout, state.positions[0], state.active[0], state.owner[0],
            np.array(layout.pieces), layout.height, layout.width, layout.n_pieces,
        )  # fmt: skip
        got = env.state()
        assert got.shape == env.state_space.shape and np.array_equal(got, expected)
        seen["held"] |= bool((state.owner >= 0).any())
        seen["left"] |= bool(not state.active.all())

    env.reset(seed=0)
    check()
    for _ in range(300):
        env.step({a: int(rng.integers(4)) for a in env.agents})
        check()  # also after the last step of an episode: robots that left
        if not env.agents:
            env.reset()
            check()
    assert seen["held"] and seen["left"], "the rollout reached held pieces and robots that left"


def test_a_layout_set_batch_pads_each_world_to_the_grid_and_moving_pieces_show():
    """B worlds of a LayoutSet (fleet_3 and a 5x6 map of 2 pieces, padded to 7x9 and 4 piece
    slots: the padding cells are walls, the missing pieces' slots zero), pieces
    that move: every world equals its reference on its own layout."""
    layouts = [warehouse.load_map("fleet_3"), warehouse.generate_map(5, 6, 2, robots=3, seed=1)]
    pool = LayoutSet(layouts)
    world = warehouse.stepper.RulesStepper(
        pool, 4, Rewards(), ObservationConfig(3), 40, piece_motion=0.5, n_pieces=4
    )
    rng = np.random.default_rng(1)
    world.reset(None, np.array([0, 1, 1, 0]))
    for _ in range(40):
        state = world.state
        got = world_state(pool, state, (7, 9), 4)
        assert got.shape == (4, world_state_size(7, 9, 3, 4))
        for b in range(4):
            layout = pool[int(state.layout_id[b])]
            expected = _reference(
                layout, state.positions[b], state.active[b], state.owner[b], state.pieces[b],
                7, 9, 4,
            )  # fmt: skip
            assert np.array_equal(got[b], expected), b
        world.step(rng.integers(0, 4, (4, 3)), world.motion_draws(rng))
        if not world.state.active.any(axis=1).all():
            world.reset(~world.state.active.any(axis=1), np.array([1, 0, 0, 1]))


def test_a_layouts_env_keeps_one_state_space_for_every_episode():
    env = warehouse.parallel_env(layouts="generated:4-6x4-7:p1-3:w0.2:r2")
    rows, cols = env.source.max_shape
    assert env.state_space.shape == (world_state_size(rows, cols, 2, 3),)
    for seed in range(6):
        env.reset(seed=seed)
        state = env.state_arrays
        layout = env.layout
        expected = _reference(
            layout, state.positions[0], state.active[0], state.owner[0],
            np.array(layout.pieces).reshape(-1, 2), rows, cols, 3,
        )  # fmt: skip
        assert np.array_equal(env.state(), expected)


def test_a_map_larger_than_the_grid_is_refused_with_its_size():
    layout = warehouse.load_map("fleet_3")
    with pytest.raises(ValueError, match=r"'fleet_3' is 7x9, larger than the state's grid 5x5"):
        world_state(layout, rules.initial_state(layout), (5, 5))
    with pytest.raises(ValueError, match="4 piece slots, more than 2"):
        world_state(layout, rules.initial_state(layout), None, 2)


def test_a_bad_state_mode_is_refused():
    with pytest.raises(ValueError, match="state must be 'world' or 'observations', got 'grid'"):
        warehouse.parallel_env(map="fleet_3", state="grid")
