"""Plain data types of the world: the layout, the reward terms, the observation switches, the state.

Everything here is immutable or a bundle of numpy arrays; nothing imports PettingZoo, torch or a
rendering library. Coordinates are ``(row, col)`` with row 0 at the top.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

#: The number of actions: ``Discrete(N_ACTIONS)``.
N_ACTIONS = 4


class Action(enum.IntEnum):
    """The four moves, in the thesis order (docs/RULES.md section 1.3); they are plain ints."""

    UP = 0
    """row - 1"""
    DOWN = 1
    """row + 1"""
    LEFT = 2
    """col - 1"""
    RIGHT = 3
    """col + 1"""


#: Module-level aliases of the :class:`Action` members.
UP, DOWN, LEFT, RIGHT = Action.UP, Action.DOWN, Action.LEFT, Action.RIGHT
#: ``ACTION_NAMES[a]`` is the lower-case name of action ``a``.
ACTION_NAMES = tuple(action.name.lower() for action in Action)
#: ``MOVES[a]`` is the ``(d_row, d_col)`` of action ``a``; shape (N_ACTIONS, 2), int64.
MOVES = np.array([(-1, 0), (1, 0), (0, -1), (0, 1)], dtype=np.int64)
MOVES.setflags(write=False)

WALL, FLOOR, GOAL, PIECE, START = "#", ".", "G", "P", "S"
CELL_CHARS = (WALL, FLOOR, GOAL, PIECE, START)


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Layout:
    """An immutable map: the grid as text rows, one character per cell.

    Two layouts are equal when their rows are equal; ``name`` is a label only. The derived
    arrays below are computed once and read-only.
    """

    rows: tuple[str, ...]  # (M,) strings of length N, characters from CELL_CHARS
    name: str = field(default="<layout>", compare=False)

    @property
    def height(self) -> int:
        """M, the number of rows."""
        return len(self.rows)

    @property
    def width(self) -> int:
        """N, the number of columns."""
        return len(self.rows[0])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @cached_property
    def walls(self) -> np.ndarray:
        """(M, N) bool, True on walls."""
        return _frozen(np.array([[ch == WALL for ch in row] for row in self.rows], dtype=bool))

    def _cells(self, char: str) -> tuple[tuple[int, int], ...]:
        return tuple(
            (r, c) for r, row in enumerate(self.rows) for c, ch in enumerate(row) if ch == char
        )

    @cached_property
    def goal(self) -> tuple[int, int]:
        """(row, col) of the goal."""
        return self._cells(GOAL)[0]

    @cached_property
    def pieces(self) -> tuple[tuple[int, int], ...]:
        """(row, col) of every piece, row-major: piece ``i`` is entry ``i`` of the pieces array."""
        return self._cells(PIECE)

    @cached_property
    def starts(self) -> tuple[tuple[int, int], ...]:
        """(row, col) of every robot start, row-major: robot ``i`` starts at ``starts[i]``."""
        return self._cells(START)

    @property
    def n_pieces(self) -> int:
        return len(self.pieces)

    @property
    def n_robots(self) -> int:
        return len(self.starts)

    @cached_property
    def piece_index(self) -> np.ndarray:
        """(M, N) int64: the index of the piece on each cell, -1 where there is none."""
        index = np.full(self.shape, -1, dtype=np.int64)
        for i, (r, c) in enumerate(self.pieces):
            index[r, c] = i
        return _frozen(index)

    def with_robots(self, n_robots: int) -> Layout:
        """The same map with exactly ``n_robots`` start cells.

        Fewer than the map has: the first ``n_robots`` starts are kept. More: the extra robots
        start on the free floor cells nearest (breadth-first, ties row-major) to the map's
        starts, never on a piece or the goal. Raises ``ValueError`` if the map has too few
        free cells.
        """
        if n_robots < 1:
            raise ValueError(f"n_robots must be at least 1, got {n_robots}")
        starts = list(self.starts)
        if n_robots <= len(starts):
            keep = set(starts[:n_robots])
        else:
            keep = set(starts)
            seen = set(starts)
            frontier = sorted(starts)
            while frontier and len(keep) < n_robots:
                nxt = []
                for r, c in frontier:
                    for dr, dc in MOVES.tolist():
                        rr, cc = r + dr, c + dc
                        if 0 <= rr < self.height and 0 <= cc < self.width and (rr, cc) not in seen:
                            seen.add((rr, cc))
                            if self.rows[rr][cc] != WALL:
                                nxt.append((rr, cc))
                nxt.sort()
                for cell in nxt:
                    if self.rows[cell[0]][cell[1]] == FLOOR and len(keep) < n_robots:
                        keep.add(cell)
                frontier = nxt
            if len(keep) < n_robots:
                raise ValueError(
                    f"map {self.name!r} has room for {len(keep)} robots, not {n_robots}"
                )
        rows = []
        for r, row in enumerate(self.rows):
            chars = [
                (START if (r, c) in keep else FLOOR) if ch in (START, FLOOR) else ch
                for c, ch in enumerate(row)
            ]
            rows.append("".join(chars))
        return Layout(tuple(rows), name=self.name)


@dataclass(frozen=True)
class Rewards:
    """The terms of the thesis's Eq. 3.1; the defaults are the thesis's.

    A step pays ``energy`` plus at most one of: ``delivery * carried`` when the robot reaches
    the goal, ``piece`` when it collects a piece, ``bump`` when its move hits a wall or the
    border, ``robot_block`` when another robot blocks it.
    """

    piece: float = 100.0
    """Paid when a robot enters a cell holding an uncollected piece."""
    delivery: float = 100.0
    """Paid per carried piece when a robot reaches the goal."""
    bump: float = -10.0
    """Added when a move into a wall or the grid border is refused."""
    energy: float = -1.0
    """The energy cost E, paid on every step."""
    robot_block: float | None = None
    """Added when another robot blocks the move; ``None`` means the same as ``bump``."""

    def __post_init__(self) -> None:
        for name in ("piece", "delivery", "bump", "energy", "robot_block"):
            value = getattr(self, name)
            if value is None and name == "robot_block":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"reward {name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"reward {name} must be finite, got {value!r}")

    @property
    def robot_block_cost(self) -> float:
        return self.bump if self.robot_block is None else self.robot_block


@dataclass(frozen=True)
class ObservationConfig:
    """What the preprocessing stage puts in each robot's observation (docs/RULES.md section 3)."""

    vision: int = 3
    """Side k of the square window centred on the robot; odd, or 0 for no vision."""
    pieces_array: bool = True
    """Include the collected-pieces array (one entry per piece)."""
    position: bool = True
    """Include the normalised position (row / (M - 1), col / (N - 1))."""

    def __post_init__(self) -> None:
        k = self.vision
        if isinstance(k, bool) or not isinstance(k, int) or k < 0 or (k > 0 and k % 2 == 0):
            raise ValueError(f"vision must be 0 or a positive odd integer, got {k!r}")

    def layers(self, n_robots: int) -> int:
        """Number of vision layers: walls, goal, pieces, and robots when there are several."""
        return 4 if n_robots > 1 else 3

    def size(self, layout: Layout, n_robots: int | None = None) -> int:
        """Length D of the observation vector for ``layout``."""
        n = layout.n_robots if n_robots is None else n_robots
        return (
            self.layers(n) * self.vision**2
            + (layout.n_pieces if self.pieces_array else 0)
            + (2 if self.position else 0)
        )


@dataclass
class State:
    """The state of B worlds at once; every array has the batch dimension first.

    Pieces are tracked by owner: -1 while a piece lies in the world, else the index of the
    robot that collected it. A robot that reached the goal is inactive and off the grid.
    """

    positions: np.ndarray  # (B, n_robots, 2) int64, (row, col)
    owner: np.ndarray  # (B, n_pieces) int64, -1 = in the world, i = collected by robot i
    active: np.ndarray  # (B, n_robots) bool, False once the robot reached the goal or timed out
    steps: np.ndarray  # (B,) int64, steps taken in the current episode

    @property
    def batch_size(self) -> int:
        return self.positions.shape[0]

    @property
    def n_robots(self) -> int:
        return self.positions.shape[1]

    def carrying(self) -> np.ndarray:
        """(B, n_robots) int64: the number of pieces each robot holds."""
        robots = np.arange(self.n_robots)
        return (self.owner[:, None, :] == robots[None, :, None]).sum(axis=-1)

    def copy(self) -> State:
        return State(
            self.positions.copy(), self.owner.copy(), self.active.copy(), self.steps.copy()
        )


@dataclass
class StepOutcome:
    """What one step of B worlds reports per robot; arrays of shape (B, n_robots)."""

    reward: np.ndarray  # float32
    terminated: np.ndarray  # bool: reached the goal this step
    truncated: np.ndarray  # bool: hit the step limit this step without reaching the goal
    blocked: np.ndarray  # bool: the move was refused (wall, border or robot)
    bumped: np.ndarray  # bool: refused by a wall or the border
    collected: np.ndarray  # bool: collected a piece this step
