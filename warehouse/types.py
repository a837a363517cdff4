"""Plain data types of the world: the layout, the reward terms, the observation switches, the state.

Everything here is immutable or a bundle of numpy arrays; nothing imports PettingZoo, torch or a
rendering library. Coordinates are ``(row, col)`` with row 0 at the top.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

#: The number of moves, the thesis's ``Discrete(N_ACTIONS)``; ``collect="action"`` adds
#: :attr:`Action.COLLECT` (``n_actions("action") == 5``).
N_ACTIONS = 4
#: How pieces are collected (docs/RULES.md sections 1.5, 10.3): ``"step"``, the thesis's rule
#: (entering a piece's cell collects it), or ``"action"``, thesis 6.2.3 (only
#: :attr:`Action.COLLECT` does).
COLLECT_MODES = ("step", "action")


def n_actions(collect: str = "step") -> int:
    """The size of the action space under a collect mode: 4, or 5 with ``"action"``."""
    if collect not in COLLECT_MODES:
        raise ValueError(f"collect must be 'step' or 'action', got {collect!r}")
    return N_ACTIONS + (collect == "action")


def check_capacity(capacity) -> int | None:
    """A robot capacity: None (unlimited, the thesis's rule) or a positive int; raises
    ``ValueError`` otherwise."""
    if capacity is None:
        return None
    if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
        raise ValueError(f"capacity must be None or a positive integer, got {capacity!r}")
    return int(capacity)


class Action(enum.IntEnum):
    """The four moves in the thesis order, then COLLECT (docs/RULES.md section 1.3); plain ints.

    COLLECT exists only under ``collect="action"``; the thesis's action space is the four moves.
    """

    UP = 0
    """row - 1"""
    DOWN = 1
    """row + 1"""
    LEFT = 2
    """col - 1"""
    RIGHT = 3
    """col + 1"""
    COLLECT = 4
    """stay and pick up the piece on this cell (``collect="action"`` only)"""


#: Module-level aliases of the :class:`Action` members.
UP, DOWN, LEFT, RIGHT, COLLECT = Action.UP, Action.DOWN, Action.LEFT, Action.RIGHT, Action.COLLECT
#: ``ACTION_NAMES[a]`` is the lower-case name of action ``a`` (the four moves, then collect).
ACTION_NAMES = tuple(action.name.lower() for action in Action)
#: ``MOVES[a]`` is the ``(d_row, d_col)`` of action ``a``; shape (N_ACTIONS, 2), int64.
MOVES = np.array([(-1, 0), (1, 0), (0, -1), (0, 1)], dtype=np.int64)
MOVES.setflags(write=False)

WALL, FLOOR, GOAL, PIECE, START = "#", ".", "G", "P", "S"


def grid_layers(
    height: int,
    width: int,
    sources: Sequence[tuple[int, int]],
    passable: Callable[[int, int], bool],
    expands: Callable[[int, int], bool] = lambda r, c: True,
) -> list[list[tuple[int, int]]]:
    """Breadth-first layers over a grid, the one search of the map checks, the generator and
    the robot placement: layer 0 is ``sources`` (sorted), layer k + 1 the cells not seen
    before that are ``passable`` and next (up, down, left, right) to a cell of layer k that
    ``expands``, sorted row-major (row, col)."""
    layer = sorted(set(sources))
    seen, layers = set(layer), []
    while layer:
        layers.append(layer)
        nxt = set()
        for r, c in layer:
            if not expands(r, c):
                continue
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                cell = (r + dr, c + dc)
                if (
                    0 <= cell[0] < height
                    and 0 <= cell[1] < width
                    and cell not in seen
                    and passable(*cell)
                ):
                    nxt.add(cell)
        seen |= nxt
        layer = sorted(nxt)
    return layers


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

    @classmethod
    def from_cells(
        cls, walls: np.ndarray, goal: int, starts: Sequence[int], pieces: Sequence[int],
        name: str = "<layout>",
    ) -> Layout:  # fmt: skip
        """The layout with ``walls`` ((M, N) bool) and the goal, starts and pieces on the
        given flat cell ids (``row * N + col``, distinct free cells), its derived fields
        filled from them rather than parsed back from its rows (a generator's fast path;
        ``tests/world/test_generator.py`` checks them equal to the parsed ones)."""
        height, width = walls.shape
        chars = [WALL if wall else FLOOR for wall in walls.ravel().tolist()]
        chars[goal] = GOAL
        for cell in starts:
            chars[cell] = START
        for cell in pieces:
            chars[cell] = PIECE
        rows = tuple("".join(chars[r * width : (r + 1) * width]) for r in range(height))
        layout = cls(rows, name=name)
        known = layout.__dict__  # what the cached properties would compute
        known["walls"] = _frozen(walls.astype(bool, copy=True))
        known["goal"] = divmod(int(goal), width)
        known["starts"] = tuple(divmod(int(cell), width) for cell in sorted(starts))
        known["pieces"] = tuple(divmod(int(cell), width) for cell in sorted(pieces))
        return layout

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
            rows = self.rows
            layers = grid_layers(self.height, self.width, starts, lambda r, c: rows[r][c] != WALL)
            for layer in layers[1:]:
                for r, c in layer:
                    if rows[r][c] == FLOOR and len(keep) < n_robots:
                        keep.add((r, c))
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


#: The observation kinds (docs/RULES.md section 3): the thesis's, tied to one map, and the
#: map-agnostic one, the same length for every map up to a stated maximum.
OBSERVATION_KINDS = ("thesis", "agnostic")


#: The agnostic observation's default maximum: maps up to 10x10 with up to 5 pieces.
DEFAULT_OBSERVATION_MAX = (10, 10, 5)


def observation_max_of(value: Any) -> tuple[int, int, int]:
    """``(rows, cols, pieces)`` of the agnostic observation's maximum from a tuple or
    ``"RxC:pP"`` (``"10x10:p5"``); None gives the default. Raises ``ValueError``."""
    if value is None:
        return DEFAULT_OBSERVATION_MAX
    if isinstance(value, str):
        try:
            size, pieces = value.lower().split(":p")
            rows, cols = size.split("x")
            return (int(rows), int(cols), int(pieces))
        except ValueError:
            raise ValueError(
                f"observation_max must be ROWSxCOLS:pPIECES like 10x10:p5, got {value!r}"
            ) from None
    if isinstance(value, (tuple, list)) and len(value) == 3:
        return tuple(value)  # ObservationConfig checks each number
    raise ValueError(f"observation_max must be (rows, cols, pieces) or 'RxC:pP', got {value!r}")


@dataclass(frozen=True)
class ObservationConfig:
    """What the preprocessing stage puts in each robot's observation (docs/RULES.md section 3)."""

    vision: int = 3
    """Side k of the square window centred on the robot; odd, or 0 for no vision."""
    pieces_array: bool = True
    """Include the collected-pieces array (one entry per piece)."""
    position: bool = True
    """Include the normalised position (row / (M - 1), col / (N - 1))."""
    kind: str = "thesis"
    """``"thesis"`` (the three parts above) or ``"agnostic"``: a whole-map egocentric view of
    ``(2 max_rows - 1) x (2 max_cols - 1)`` cells centred on the robot and the pieces it
    carries; ``vision``, ``pieces_array`` and ``position`` are then not used."""
    max_rows: int = 10
    """The agnostic observation's largest map height M."""
    max_cols: int = 10
    """The agnostic observation's largest map width N."""
    max_pieces: int = 5
    """The agnostic observation's largest piece count (it scales the carried count)."""
    trail: int = 0
    """The agnostic observation only: K > 0 adds a layer of the cells the robot stood on
    before each of its last K steps, the latest brightest (docs/RULES.md section 10.6); the
    state then carries them (:attr:`State.trail`). 0: no trail layer."""

    def __post_init__(self) -> None:
        k = self.vision
        if isinstance(k, bool) or not isinstance(k, int) or k < 0 or (k > 0 and k % 2 == 0):
            raise ValueError(f"vision must be 0 or a positive odd integer, got {k!r}")
        if self.kind not in OBSERVATION_KINDS:
            raise ValueError(f"observation must be 'thesis' or 'agnostic', got {self.kind!r}")
        for name, low in (("max_rows", 2), ("max_cols", 2), ("max_pieces", 1), ("trail", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if self.trail and not self.agnostic:
            raise ValueError(
                f"trail={self.trail} is a layer of the agnostic view; set observation='agnostic'"
            )

    @property
    def agnostic(self) -> bool:
        return self.kind == "agnostic"

    @property
    def view(self) -> tuple[int, int]:
        """The agnostic view's (rows, cols): ``(2 max_rows - 1, 2 max_cols - 1)``."""
        return (2 * self.max_rows - 1, 2 * self.max_cols - 1)

    def layers(self, n_robots: int) -> int:
        """Number of vision layers: walls, goal, pieces, robots when there are several, and
        the trail when ``trail`` > 0."""
        return (4 if n_robots > 1 else 3) + (1 if self.trail else 0)

    def size(
        self, layout: Layout | LayoutSet, n_robots: int | None = None, n_pieces: int | None = None
    ) -> int:
        """Length D of the observation vector for ``layout`` (a set: its largest piece count;
        ``n_pieces``: the piece slots, when more)."""
        n = layout.n_robots if n_robots is None else n_robots
        if self.agnostic:
            rows, cols = self.view
            return self.layers(n) * rows * cols + 1
        return (
            self.layers(n) * self.vision**2
            + (max(layout.n_pieces, n_pieces or 0) if self.pieces_array else 0)
            + (2 if self.position else 0)
        )

    def check(self, layout: Layout) -> None:
        """Raise ``ValueError`` when ``layout`` exceeds the agnostic observation's maximum."""
        if not self.agnostic:
            return
        if layout.height > self.max_rows or layout.width > self.max_cols:
            raise ValueError(
                f"map {layout.name!r} is {layout.height}x{layout.width}, larger than the "
                f"agnostic observation's maximum {self.max_rows}x{self.max_cols} "
                "(raise observation_max)"
            )
        if layout.n_pieces > self.max_pieces:
            raise ValueError(
                f"map {layout.name!r} has {layout.n_pieces} pieces, more than the agnostic "
                f"observation's maximum {self.max_pieces} (raise observation_max)"
            )


class LayoutSet:
    """Several layouts stepped as one batch: world ``b`` plays ``layouts[state.layout_id[b]]``.

    Robots are padded to the largest count (``n_robots``: a world of a layout with k robots
    has robots k.. absent, inactive from the start, docs/RULES.md section 10.7), pieces to
    the largest count (``n_pieces``), the grid to the largest height and width. Compared by
    identity, so the rules can cache what they compile from it (docs/RULES.md section 10.1).
    """

    def __init__(self, layouts: Sequence[Layout], n_robots: int | None = None) -> None:
        self.layouts = tuple(layouts)
        if not self.layouts:
            raise ValueError("a LayoutSet needs at least one layout")
        most = max(layout.n_robots for layout in self.layouts)
        if n_robots is not None and n_robots < most:
            raise ValueError(f"n_robots={n_robots} is fewer than a layout's {most} robots")
        self.n_robots = most if n_robots is None else int(n_robots)
        self.n_pieces = max(layout.n_pieces for layout in self.layouts)
        self.height = max(layout.height for layout in self.layouts)
        self.width = max(layout.width for layout in self.layouts)

    def __len__(self) -> int:
        return len(self.layouts)

    def __getitem__(self, index: int) -> Layout:
        return self.layouts[index]

    def __repr__(self) -> str:
        return f"LayoutSet({len(self.layouts)} layouts)"


class LayoutSlots(LayoutSet):
    """A :class:`LayoutSet` of B slots whose layouts are replaced between episodes: world b
    plays slot b, and :meth:`put` gives a slot its next layout (the vector env: each world a
    new level of its source every episode, as the single env draws it).

    Sized once by the largest layout it will hold: ``max_shape`` (rows, cols) and
    ``max_pieces``, and the robot slots ``max_robots`` (None: the first layouts' most); every
    layout must fit them. What the rules derive from a set (its cells, views and windows) is
    kept per slot and rewritten with the slot (:meth:`watch`).
    """

    def __init__(
        self,
        layouts: Sequence[Layout],
        max_shape: tuple[int, int],
        max_pieces: int,
        max_robots: int | None = None,
    ) -> None:
        super().__init__(layouts, max_robots)
        self.layouts = list(self.layouts)  # type: ignore[assignment]
        self.height, self.width = int(max_shape[0]), int(max_shape[1])
        self.n_pieces = int(max_pieces)
        self._watchers: list[Any] = []
        self._derived: dict[tuple, Any] = {}
        for layout in self.layouts:
            self._check(layout)

    def _check(self, layout: Layout) -> None:
        if layout.n_robots > self.n_robots:
            raise ValueError(
                f"map {layout.name!r} has {layout.n_robots} robot(s); the slots hold "
                f"{self.n_robots}"
            )
        if (
            layout.height > self.height
            or layout.width > self.width
            or layout.n_pieces > self.n_pieces
        ):
            raise ValueError(
                f"map {layout.name!r} is {layout.height}x{layout.width} with "
                f"{layout.n_pieces} pieces, beyond the slots' {self.height}x{self.width} "
                f"with {self.n_pieces}"
            )

    def put(self, slot: int, layout: Layout) -> None:
        """Slot ``slot`` plays ``layout`` from now on (a world's next episode)."""
        self._check(layout)
        self.layouts[slot] = layout
        for watcher in self._watchers:
            watcher.put(slot, layout)

    def watch(self, watcher: Any) -> None:
        """Call ``watcher.put(slot, layout)`` on every :meth:`put` (the rules' caches)."""
        self._watchers.append(watcher)

    def derived(self, key: tuple, make: Callable[[], Any]) -> Any:
        """What the rules derive from these slots under ``key``, made once by ``make`` and
        kept here for the slots' lifetime. Not in the rules' LRU caches: with more slot sets
        alive than those hold (a ``SyncVectorEnv`` of 128 single envs) each step would
        rebuild the arrays, and each rebuilt one would watch the slots again."""
        if key not in self._derived:
            self._derived[key] = make()
        return self._derived[key]

    def __repr__(self) -> str:
        return f"LayoutSlots({len(self.layouts)} slots of {self.height}x{self.width})"


#: ``State.owner`` of a piece slot that the world's layout does not have (worlds of a
#: :class:`LayoutSet` with fewer pieces than the set's largest).
ABSENT = -2
#: ``State.owner`` of a piece robot ``r`` has delivered, in a world with a robot capacity:
#: ``DELIVERED - r`` (-3 for robot 0). Without a capacity a robot's delivered pieces keep its
#: index, as it leaves with them.
DELIVERED = -3


@dataclass
class State:
    """The state of B worlds at once; every array has the batch dimension first.

    Pieces are tracked by owner: -1 while a piece lies in the world, else the index of the
    robot that collected it (:data:`ABSENT`, -2, for a padding slot; in a world with a robot
    capacity ``DELIVERED - r``, -3 - r, once robot r has delivered it). A robot that reached
    the goal is inactive and off the grid. ``pieces`` is ``None`` while the pieces lie where
    the layout puts them; moving pieces (and worlds of a :class:`LayoutSet`) carry their
    cells. ``layout_id`` is ``None`` for worlds of one :class:`Layout`, else each world's
    index into the :class:`LayoutSet`.
    """

    positions: np.ndarray  # (B, n_robots, 2) int64, (row, col)
    owner: np.ndarray  # (B, P) int64, -1 = in the world, i = collected by robot i, -2 = absent
    active: np.ndarray  # (B, n_robots) bool, False once the robot reached the goal or timed out
    steps: np.ndarray  # (B,) int64, steps taken in the current episode
    pieces: np.ndarray | None = None  # (B, P, 2) int64 (row, col) of each piece, or None
    layout_id: np.ndarray | None = None  # (B,) int64 index into a LayoutSet, or None
    #: (B, n_robots, K, 2) int64: each robot's cell before each of its last K steps, the
    #: latest first, -1 where the episode had no such step yet; None without a trail layer
    #: (ObservationConfig.trail).
    trail: np.ndarray | None = None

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

    def delivered(self) -> np.ndarray:
        """(B, n_robots) int64: the pieces each robot has delivered and no longer holds (a
        world with a robot capacity; 0 without one, where delivering ends a robot)."""
        robots = DELIVERED - np.arange(self.n_robots)
        return (self.owner[:, None, :] == robots[None, :, None]).sum(axis=-1)

    def copy(self) -> State:
        return State(
            self.positions.copy(),
            self.owner.copy(),
            self.active.copy(),
            self.steps.copy(),
            None if self.pieces is None else self.pieces.copy(),
            None if self.layout_id is None else self.layout_id.copy(),
            None if self.trail is None else self.trail.copy(),
        )

    def take(self, worlds: np.ndarray) -> State:
        """The worlds ``worlds`` (an index or a bool mask over B), as a new state."""
        return State(
            self.positions[worlds],
            self.owner[worlds],
            self.active[worlds],
            self.steps[worlds],
            None if self.pieces is None else self.pieces[worlds],
            None if self.layout_id is None else self.layout_id[worlds],
            None if self.trail is None else self.trail[worlds],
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
