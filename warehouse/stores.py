"""Seeded shelved stores: fleet layouts in the shape warehouses have, nobody tuned for.

``generate_store(rows, cols, pieces, robots=1, seed=0)`` lays out a store as ``fleet_6`` and
``fleet_8`` are drawn by hand: aisles round the border, bands of shelves (one or two rows
tall) between aisle rows, each band cut into shelf blocks (two to four cells wide) by
one-cell cross aisles, so the aisles form one connected grid with loops that robots can pass
each other on. The goal, the robot starts and the pieces go on distinct aisle cells, the
pieces on picking faces (aisle cells beside a shelf) while there are some. A draw is kept
when one robot can collect every piece before entering the goal and every robot can reach
it (:func:`warehouse.generator.solvable`, the random generator's test), and, for a fleet,
when prioritised planning (:func:`warehouse.fleet_planner.plan_fleet`) brings every robot
home: the team's optimum, or its interval, is then :func:`warehouse.solve`'s on request.

Draws come from one ``numpy.random.default_rng([seed, 0x5708E])``; a store is named
``generated-store-RxC-pP-rK-sS`` and :func:`warehouse.load_map` rebuilds it from its name.
"""

from __future__ import annotations

import re

import numpy as np

from .fleet_planner import plan_fleet
from .generator import MAX_TRIES, GeneratorError, solvable
from .maps import MapError, register_name_loader
from .text import count
from .types import Layout

#: The smallest store: a border aisle round one band of shelves.
MIN_STORE = (5, 5)


def generate_store(rows: int, cols: int, pieces: int, robots: int = 1, seed: int = 0) -> Layout:
    """A shelved store (see the module doc); raises :class:`GeneratorError` for an
    impossible request, naming what is wrong."""
    checks = (("rows", rows, MIN_STORE[0]), ("cols", cols, MIN_STORE[1]),
              ("pieces", pieces, 0), ("robots", robots, 1), ("seed", seed, 0))  # fmt: skip
    for name, value, low in checks:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise GeneratorError(f"a store's {name} must be an integer >= {low}, got {value!r}")
    rng = np.random.default_rng([seed, 0x5708E])
    name = f"generated-store-{rows}x{cols}-p{pieces}-r{robots}-s{seed}"
    for _ in range(MAX_TRIES):
        wall = _shelves(rows, cols, rng)
        aisle = np.flatnonzero(~wall)
        if len(aisle) < 1 + robots + pieces:
            continue
        faces = [c for c in aisle.tolist() if _beside_shelf(wall, c)]
        goal = int(rng.choice(aisle))
        rest = [c for c in aisle.tolist() if c != goal]
        on_faces = [c for c in faces if c != goal]
        rng.shuffle(on_faces)
        spots = on_faces[:pieces]
        chosen = set(spots)
        others = [c for c in rest if c not in chosen]
        rng.shuffle(others)
        spots += others[: pieces - len(spots)]
        taken = set(spots)
        free = [c for c in rest if c not in taken]
        starts = [int(c) for c in rng.choice(free, size=robots, replace=False)]
        if not solvable(wall, goal, starts, spots):
            continue
        grid = np.where(wall, "#", ".").astype("<U1")
        grid.flat[goal] = "G"
        grid.flat[starts] = "S"
        grid.flat[spots] = "P"
        layout = Layout(tuple("".join(row) for row in grid), name=name)
        if robots > 1 and plan_fleet(layout) is None:
            continue
        return layout
    raise GeneratorError(
        f"no {rows}x{cols} store with {count(pieces, 'piece')} and {count(robots, 'robot')} "
        f"in {MAX_TRIES} draws; ask for fewer robots or pieces, or a larger store"
    )


def _shelves(rows: int, cols: int, rng: np.random.Generator) -> np.ndarray:
    """(rows, cols) bool, True on shelves: bands of shelves between aisle rows, each band cut
    into blocks by one-cell cross aisles, the border an aisle."""
    wall = np.zeros((rows, cols), dtype=bool)
    r = 1
    while r < rows - 1:
        height = int(rng.integers(1, 3))
        if r + height > rows - 1:  # the border row stays an aisle
            break
        c = 1
        while c < cols - 1:
            width = int(rng.integers(2, 5))
            end = min(c + width, cols - 1)
            if end - c >= 1:
                wall[r : r + height, c:end] = True
            c = end + 1
        r += height + 1
    return wall


def _beside_shelf(wall: np.ndarray, cell: int) -> bool:
    rows, cols = wall.shape
    r, c = divmod(cell, cols)
    return any(
        0 <= r + dr < rows and 0 <= c + dc < cols and wall[r + dr, c + dc]
        for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1))
    )


#: The name :func:`generate_store` gives a store; ``load_map`` rebuilds the store from it.
STORE_NAME = re.compile(r"generated-store-(\d+)x(\d+)-p(\d+)-r(\d+)-s(\d+)")


def _regenerate(name: str) -> Layout:
    rows, cols, pieces, robots, seed = (int(x) for x in STORE_NAME.fullmatch(name).groups())
    try:
        return generate_store(rows, cols, pieces, robots, seed)
    except GeneratorError as error:
        raise MapError(name, f"not a store the generator can make ({error})") from None


register_name_loader(STORE_NAME, _regenerate)


__all__ = ["MIN_STORE", "STORE_NAME", "generate_store"]
