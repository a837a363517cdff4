"""Seeded random maps that are valid and solvable: test sets nobody tuned for.

``generate_map(rows, cols, pieces, robots=1, walls=0.2, seed=0)`` draws walls (each cell with
probability ``walls``), then the goal, the robot starts and the pieces on distinct free cells,
and keeps the first draw in which the map is solvable: every piece and every start lie in one
region that a robot can cross without entering the goal (the goal ends a robot's episode, so no
piece may lie only behind it), and the goal borders that region. Then one robot can collect
every piece before entering the goal, and every robot can reach the goal. A fleet's draw must
also have a team plan (:func:`warehouse.solve`). Draws come from one
``numpy.random.default_rng(seed)``, so the same arguments give the same map on every machine.
"""

from __future__ import annotations

import re

import numpy as np

from .fleet_solver import BEAM_WIDTH, solve_fleet
from .maps import MapError, format_layout, register_name_loader
from .text import count
from .types import Layout, Rewards
from .values import MAX_SOLVER_STATES, SolverError

#: Draws tried before a request is declared impossible.
MAX_TRIES = 1000


class GeneratorError(ValueError):
    """A request no map can satisfy (too small, too many pieces, too many walls)."""


def parse_size(text: str) -> tuple[int, int]:
    """``"RxC"`` (e.g. ``"5x7"``) as ``(rows, cols)``; raises :class:`GeneratorError`."""
    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
        raise GeneratorError(f"size must be ROWSxCOLS like 5x7, got {text!r}")
    return int(parts[0]), int(parts[1])


def generate_map(
    rows: int, cols: int, pieces: int, robots: int = 1, walls: float = 0.2, seed: int = 0
) -> Layout:
    """A valid, solvable map (see the module doc); raises :class:`GeneratorError` for an
    impossible request, naming what is wrong."""
    _check(rows, cols, pieces, robots, walls, seed)
    rng = np.random.default_rng(seed)
    wanted = 1 + robots + pieces
    unplanned: SolverError | None = None  # the team solver's last refusal, if any
    refused = 0
    for _ in range(MAX_TRIES):
        wall = rng.random((rows, cols)) < walls
        free = np.flatnonzero(~wall)
        if len(free) < wanted:
            continue
        chosen = rng.choice(free, size=wanted, replace=False)
        goal, starts, spots = chosen[0], chosen[1 : 1 + robots], chosen[1 + robots :]
        if not solvable(wall, int(goal), starts.tolist(), spots.tolist()):
            continue
        name = f"generated-{rows}x{cols}-p{pieces}-r{robots}-w{walls:g}-s{seed}"
        # valid by construction (one goal, distinct cells, all reachable): parse_map's
        # checks would only repeat the search above
        layout = Layout.from_cells(wall, int(goal), starts.tolist(), spots.tolist(), name)
        if robots > 1:
            unplanned = _team_plan_error(layout)
            if unplanned is not None:
                refused += 1
                continue
        return layout
    what = (
        f"no solvable {rows}x{cols} map with {count(pieces, 'piece')} and "
        f"{count(robots, 'robot')} in {MAX_TRIES} draws with wall fraction {walls:g}"
    )
    if refused:  # the limit was the team solver, not the walls
        raise GeneratorError(
            f"{what}: the team solver found no plan for {count(refused, 'draw')} that the walls "
            f"allowed ({unplanned}); ask for fewer robots or pieces, or a smaller map"
        )
    raise GeneratorError(f"{what}; lower --walls")


def generated_text(layout: Layout, command: str | None = None) -> str:
    """The map file text of a generated layout, with a comment saying how it was made."""
    return format_layout(layout, command or layout.name)


def _check(rows: int, cols: int, pieces: int, robots: int, walls: float, seed: int) -> None:
    for name, value, low in (("rows", rows, 2), ("cols", cols, 2), ("pieces", pieces, 0),
                             ("robots", robots, 1), ("seed", seed, 0)):  # fmt: skip
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            what = "the size must be at least 2x2" if name in ("rows", "cols") else ""
            raise GeneratorError(what or f"{name} must be an integer >= {low}, got {value!r}")
    if isinstance(walls, bool) or not isinstance(walls, (int, float)) or not 0 <= walls < 1:
        raise GeneratorError(f"walls must be a fraction in [0, 1), got {walls!r}")
    if 1 + robots + pieces > rows * cols:
        raise GeneratorError(
            f"{count(pieces, 'piece')}, {count(robots, 'robot')} and the goal need "
            f"{1 + robots + pieces} cells; a {rows}x{cols} map has {rows * cols}"
        )


def solvable(wall: np.ndarray, goal: int, starts: list[int], pieces: list[int]) -> bool:
    """Every start and piece in the region of start 0 not entering the goal, which the goal
    borders."""
    cols = wall.shape[1]
    seen = _region(wall, goal, starts[0])

    def bit(cell: int) -> int:  # a flat cell index as its bit in _region's mask
        return 1 << (cell + cell // cols)

    if not seen & bit(goal):
        return False
    return all(seen & bit(cell) for cell in (*starts, *pieces))


def _region(wall: np.ndarray, goal: int, start: int) -> int:
    """The cells a robot at ``start`` reaches without passing through the goal (the goal
    itself included when it borders them), as a bit mask: cell (r, c) is bit
    ``r * (N + 1) + c``, a zero column between rows, so that a shift by one never wraps a
    row. The same set as :func:`warehouse.types.grid_layers` from ``start`` with the goal
    not expanding (``tests/world/test_generator.py`` checks them equal), by repeated
    4-neighbour growth on Python integers."""
    cols = wall.shape[1]
    stride = cols + 1
    free = 0
    for cell in np.flatnonzero(~wall).tolist():
        free |= 1 << (cell + cell // cols)
    through = free & ~(1 << (goal + goal // cols))  # the goal is entered, never crossed
    seen = 1 << (start + start // cols)
    while True:
        grow = seen & through
        reach = (seen | grow << 1 | grow >> 1 | grow << stride | grow >> stride) & free
        if reach == seen:
            return seen
        seen = reach


def _team_plan_error(layout: Layout) -> SolverError | None:
    """None when the fleet solver finds a plan that brings every robot home (called as
    ``warehouse.solve`` would call it, so its answer is cached for later), else its error."""
    try:
        solve_fleet(layout, Rewards(), MAX_SOLVER_STATES, BEAM_WIDTH, "step")
    except SolverError as error:
        return error
    return None


#: The name :func:`generate_map` gives a map, e.g. ``generated-7x9-p3-r1-w0.2-s1000``;
#: ``load_map`` regenerates the map from it, so a generated map needs no file.
GENERATED_NAME = re.compile(r"generated-(\d+)x(\d+)-p(\d+)-r(\d+)-w([0-9.]+)-s(\d+)")


def _regenerate(name: str) -> Layout:
    rows, cols, pieces, robots, walls, seed = GENERATED_NAME.fullmatch(name).groups()
    try:
        layout = generate_map(int(rows), int(cols), int(pieces), int(robots), float(walls),
                              int(seed))  # fmt: skip
    except (GeneratorError, ValueError) as error:
        raise MapError(name, f"not a map the generator can make ({error})") from None
    if layout.name != name:  # e.g. "w0.20": the generator writes the fraction as "w0.2"
        raise MapError(name, f"not a generated map's name; the generator calls it {layout.name}")
    return layout


register_name_loader(GENERATED_NAME, _regenerate)


__all__ = [
    "GeneratorError",
    "generate_map",
    "generated_text",
    "parse_size",
    "solvable",
    "MAX_TRIES",
]
