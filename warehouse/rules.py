"""The rules of the world as pure functions over B worlds at once (docs/RULES.md, 1-3, 6 and 10).

``step``, ``observe`` and ``move_pieces`` take and return plain numpy arrays with a leading
batch dimension; they never mutate their inputs. The PettingZoo env, the vector env and the
compiled transition tables (every single-robot state at once) all call these functions, so
each rule lives here and only here.

The B worlds share one :class:`~warehouse.types.Layout`, or each plays its own layout of a
:class:`~warehouse.types.LayoutSet` (``state.layout_id``): cells are numbered across the set's
layouts (each layout's cells ``row * N + col`` after the cells of the layouts before it), so
one gather steps every world whatever its map, and the one-layout case is the same code with
offset 0.

``step`` is a chain of named stages, one rule each: ``_checked_actions`` (validation),
``_move`` (target cell, wall and border bumps), ``_block`` (robot-robot blocking),
``_collect`` (pieces: on entering a cell, or by the COLLECT action), ``_deliver`` (the goal),
``_reward`` (Eq. 3.1) and ``_truncate`` (the step limit). ``move_pieces`` is the moving-pieces
rule (thesis 6.2.2), applied after a step by whoever owns the random stream.

Fleet moves (docs/RULES.md section 6) resolve order-independently: a move is refused when its
target is a wall or the border, when two robots aim at the same cell, when two robots would
swap cells, or (repeated until nothing changes, which settles chains) when the target holds a
robot that ends the step there. Robots moving round a cycle of three or more all move. A robot
that collects (``collect="action"``) stays where it is and blocks whoever aims at its cell.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from .types import (
    ABSENT,
    COLLECT,
    DELIVERED,
    MOVES,
    Layout,
    LayoutSet,
    LayoutSlots,
    ObservationConfig,
    Rewards,
    State,
    StepOutcome,
    n_actions,
)

#: The moves of ``MOVES`` and a fifth column for COLLECT (the robot stays, no bump).
_ACTION_MOVES = np.concatenate([MOVES, np.zeros((1, 2), dtype=np.int64)])


def initial_state(
    layout: Layout | LayoutSet,
    batch_size: int = 1,
    layout_id: np.ndarray | None = None,
    moving_pieces: bool = False,
    trail: int = 0,
) -> State:
    """B worlds at the start of an episode: robots on their starts, every piece in the world.

    ``layout`` a :class:`Layout`: B copies of it (``moving_pieces`` gives the state its piece
    cells, which :func:`move_pieces` needs). A :class:`LayoutSet`: world ``b`` plays
    ``layout[layout_id[b]]`` (``layout_id`` (B,) ints; ``batch_size`` is then its length),
    with padded piece slots :data:`~warehouse.types.ABSENT` and the piece cells always kept;
    a layout with fewer robots than the set's has the others absent: inactive from the start,
    placed on its goal (docs/RULES.md section 10.7).
    ``trail`` K > 0: the state carries an empty trail of K cells per robot (all -1).
    """
    if isinstance(layout, LayoutSet):
        geo = _geometry(layout)
        ids = np.asarray(layout_id, dtype=np.int64).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= len(layout)):
            raise ValueError(f"layout_id must lie in 0..{len(layout) - 1}")
        return State(
            positions=geo.starts[ids].copy(),
            owner=geo.owner0[ids].copy(),
            active=geo.active0[ids].copy(),
            steps=np.zeros(len(ids), dtype=np.int64),
            pieces=geo.piece_rc[ids].copy(),
            layout_id=ids.copy(),
            trail=_empty_trail(len(ids), layout.n_robots, trail),
        )
    starts = np.array(layout.starts, dtype=np.int64).reshape(1, -1, 2)
    n = starts.shape[1]
    pieces = None
    if moving_pieces:
        cells = np.array(layout.pieces, dtype=np.int64).reshape(1, -1, 2)
        pieces = np.repeat(cells, batch_size, axis=0)
    return State(
        positions=np.repeat(starts, batch_size, axis=0),
        owner=np.full((batch_size, layout.n_pieces), -1, dtype=np.int64),
        active=np.ones((batch_size, n), dtype=bool),
        steps=np.zeros(batch_size, dtype=np.int64),
        pieces=pieces,
        trail=_empty_trail(batch_size, n, trail),
    )


def _empty_trail(batch: int, n: int, length: int) -> np.ndarray | None:
    """(B, n, K, 2) int64 of -1 (no step yet), or None for K = 0."""
    return np.full((batch, n, length, 2), -1, dtype=np.int64) if length else None


def step(
    layout: Layout | LayoutSet,
    state: State,
    actions: np.ndarray,
    rewards: Rewards = Rewards(),
    max_steps: int | None = None,
    collect: str = "step",
    capacity: int | None = None,
) -> tuple[State, StepOutcome]:
    """Advance B worlds by one step (docs/RULES.md sections 1, 6 and 10.5).

    Args:
        layout: the map shared by the B worlds, or the :class:`LayoutSet` that
            ``state.layout_id`` indexes.
        state: the current state; not modified.
        actions: (B, n_robots) integers in ``0..n_actions(collect)-1``
            (:class:`~warehouse.types.Action`); entries of inactive robots are ignored.
        rewards: the Eq. 3.1 reward terms.
        max_steps: the step limit; a robot still active when the world's step count reaches it
            is truncated. ``None`` for no limit.
        collect: ``"step"`` (entering a piece's cell collects it, the thesis's rule) or
            ``"action"`` (only COLLECT on the piece's cell does; docs/RULES.md section 10.3).
        capacity: the most pieces a robot carries (docs/RULES.md section 10.5), or None
            (unlimited, the thesis's rule): a robot collects only while it carries fewer;
            arriving at the goal it delivers what it carries and goes on, unless it arrived
            carrying nothing or no piece is left in the world (then it finishes).

    Returns:
        The next state and the per-robot outcome, all arrays (B, n_robots).
    """
    geo = _geometry(layout)
    active = state.active
    actions = _checked_actions(actions, active, n_actions(collect))
    here = _cells(geo, state.positions, state.layout_id)  # (B, n) cell ids
    target, bumped = _move(geo, here, actions, active)
    moving = active & ~bumped
    if collect == "action":
        collecting = active & (actions == COLLECT)
        moving = moving & ~collecting  # a collecting robot stays: it blocks, it is not blocked
    robot_blocked = _block(here, target, moving, active)
    moved = moving & ~robot_blocked
    there = np.where(moved, target, here)
    takers = moved if collect == "step" else collecting
    if capacity is not None:  # only a robot with room takes a piece
        takers = takers & (state.carrying() < capacity)
    owner, collected = _collect(geo, state, there, takers)
    arrived = _deliver(geo, state, there, moved)
    reward = _reward(rewards, owner, active, arrived, bumped, robot_blocked, collected)
    reached = arrived
    if capacity is not None:
        owner, reached = _drop_off(owner, arrived)
    steps, truncated = _truncate(state.steps, active, reached, max_steps)
    trail = state.trail
    if trail is not None:  # the cell before this step joins the front (section 10.6)
        trail = np.concatenate([state.positions[:, :, None], trail[:, :, :-1]], axis=2)
    next_state = State(
        geo.rc[there],
        owner,
        active & ~reached & ~truncated,
        steps,
        state.pieces,
        state.layout_id,
        trail,
    )
    outcome = StepOutcome(
        reward=reward,
        terminated=reached,
        truncated=truncated,
        blocked=bumped | robot_blocked,
        bumped=bumped,
        collected=collected,
    )
    return next_state, outcome


def _checked_actions(actions: np.ndarray, active: np.ndarray, n: int) -> np.ndarray:
    """(B, n) int64 actions, 0 for inactive robots; raises ``ValueError`` on a bad shape or
    an action outside ``0..n-1`` of an active robot."""
    actions = np.asarray(actions, dtype=np.int64)
    if actions.shape != active.shape:
        raise ValueError(f"actions must have shape {active.shape}, got {actions.shape}")
    checked = np.where(active, actions, 0)
    # One reduction for both bounds: seen as unsigned, a negative action is huge.
    if checked.size and checked.view(np.uint64).max() >= n:
        extra = " or 4 (collect)" if n > 4 else ""
        raise ValueError(f"actions must be 0 (up), 1 (down), 2 (left), 3 (right){extra}")
    return checked


def _cells(geo: _Geometry, positions: np.ndarray, layout_id: np.ndarray | None) -> np.ndarray:
    """Cell ids (B, k) of (row, col) positions (B, k, 2) of each world's layout."""
    if layout_id is None:
        return positions[..., 0] * geo.width + positions[..., 1]
    return (
        geo.offset[layout_id][:, None]
        + positions[..., 0] * geo.widths[layout_id][:, None]
        + positions[..., 1]
    )


def _goal(geo: _Geometry, state: State) -> np.ndarray | int:
    """The goal's cell id: one int for one layout, (B, 1) for a set."""
    return geo.goal if state.layout_id is None else geo.goals[state.layout_id][:, None]


def _move(
    geo: _Geometry, here: np.ndarray, actions: np.ndarray, active: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's own move, ignoring the others (docs/RULES.md section 1.4).

    Returns the target cell ids (B, n), the robot's own cell when the move bumps (and for
    COLLECT), and ``bumped`` (B, n): an active robot's move into a wall or the border is
    refused.
    """
    return geo.target[here, actions], active & geo.bump[here, actions]


def _collect(
    geo: _Geometry, state: State, there: np.ndarray, takers: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pieces taken by ``takers`` (B, n) on their cells ``there`` (docs/RULES.md section 1.5):
    robots that moved onto a piece (``collect="step"``) or that chose COLLECT on one.

    Returns the new ``owner`` (B, P), a copy only when something was collected, and
    ``collected`` (B, n). Two robots never share a cell, so no piece has two takers.
    """
    owner = state.owner
    if not owner.shape[1]:
        return owner, np.zeros_like(takers)
    if state.pieces is None:  # the layout's own cells
        piece = geo.piece_at[there]  # (B, n), -1 where there is none
        world = _world_ids(len(owner))
        collected = takers & (piece >= 0) & (owner[world, np.maximum(piece, 0)] == -1)
        if collected.any():
            owner = owner.copy()
            b_idx, r_idx = np.nonzero(collected)
            owner[b_idx, piece[b_idx, r_idx]] = r_idx
        return owner, collected
    cells = _cells(geo, state.pieces, state.layout_id)  # (B, P)
    hit = (there[:, :, None] == cells[:, None, :]) & (owner == -1)[:, None, :] & takers[..., None]
    collected = hit.any(axis=2)
    if collected.any():
        owner = owner.copy()
        b_idx, r_idx, p_idx = np.nonzero(hit)
        owner[b_idx, p_idx] = r_idx
    return owner, collected


def _deliver(geo: _Geometry, state: State, there: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """(B, n) bool: robots that moved into the goal; they terminate (docs/RULES.md 1.6)."""
    return moved & (there == _goal(geo, state))


def _drop_off(owner: np.ndarray, arrived: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A capacity's goal (docs/RULES.md section 10.5): each robot that ``arrived`` (B, n)
    hands over what it carries (its pieces become ``DELIVERED - r``; ``_reward`` has paid
    them) and finishes only if it carried nothing or no piece lies in the world. Returns the
    new ``owner`` (B, P) and ``finished`` (B, n)."""
    if not arrived.any():
        return owner, arrived
    mine = owner[:, None, :] == _robot_ids(arrived.shape[1])  # (B, n, P)
    carried = mine.sum(-1)
    handing = mine & arrived[..., None]
    owner = np.where(handing.any(1), DELIVERED - handing.argmax(1), owner)
    empty_world = ~(owner == -1).any(axis=1)  # (B,)
    return owner, arrived & ((carried == 0) | empty_world[:, None])


def _reward(
    rewards: Rewards,
    owner: np.ndarray,
    active: np.ndarray,
    reached: np.ndarray,
    bumped: np.ndarray,
    robot_blocked: np.ndarray,
    collected: np.ndarray,
) -> np.ndarray:
    """(B, n) float32: Eq. 3.1 (docs/RULES.md section 2), energy on every active robot's step.

    A robot reaching the goal is paid ``delivery`` per piece it owns (collected earlier, so
    ``owner`` after this step's collection gives the same count).
    """
    carrying = (owner[:, None, :] == _robot_ids(active.shape[1])).sum(axis=-1)
    reward = (
        rewards.energy * active
        + rewards.delivery * carrying * reached
        + rewards.bump * bumped
        + rewards.robot_block_cost * robot_blocked
        + rewards.piece * collected
    )
    return reward.astype(np.float32)


#: The step count a world without a step limit never reaches (``max_steps=None``).
NO_STEP_LIMIT = 2**62


def step_limit(max_steps: int | None) -> int:
    """The step count at which a world is truncated (docs/RULES.md section 1.7): ``max_steps``,
    or :data:`NO_STEP_LIMIT` for a world without a limit. The one statement of the rule:
    :func:`truncates` and the one-world lookups compare against it."""
    return NO_STEP_LIMIT if max_steps is None else max_steps


def truncates(steps, max_steps: int | None):
    """Whether a world whose step count is now ``steps`` (an int or an array) hits the step
    limit (:func:`step_limit`), for every stepper. A robot that reaches the goal on that step
    is terminated, not truncated."""
    return steps >= step_limit(max_steps)


def _truncate(
    steps: np.ndarray, active: np.ndarray, reached: np.ndarray, max_steps: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """The step counts after this step (B,) and ``truncated`` (B, n): robots still active
    when the count reaches ``max_steps`` (:func:`truncates`)."""
    steps = steps + 1
    return steps, active & ~reached & truncates(steps, max_steps)[:, None]


def move_pieces(
    layout: Layout | LayoutSet, state: State, probability: float, draws: np.ndarray
) -> State:
    """Moving pieces (docs/RULES.md section 10.2): after the robots' step, each piece in the
    world moves with ``probability`` to one of its free neighbouring cells, chosen uniformly.

    A cell is free when it is floor inside the grid, not the goal, not a robot on the grid and
    not a piece in the world (all as before the pieces move); two pieces that choose the same
    cell both stay, so the result does not depend on the pieces' order. ``draws`` (B, P, 2)
    floats in [0, 1): ``[..., 0] < probability`` decides that a piece moves, ``[..., 1]``
    picks among its free cells (in the order up, down, left, right). ``state.pieces`` must be
    set (:func:`initial_state` with ``moving_pieces=True``). Returns a new state.
    """
    if state.pieces is None:
        raise ValueError("move_pieces needs a state with piece cells (moving_pieces=True)")
    if not state.owner.shape[1] or probability <= 0:
        return state
    geo = _geometry(layout)
    in_world = state.owner == -1
    cells = _cells(geo, state.pieces, state.layout_id)  # (B, P)
    neighbour = geo.target[cells][..., :4]  # (B, P, 4): a bump leaves the piece on its cell
    robots = np.where(state.active, _cells(geo, state.positions, state.layout_id), -1)
    lying = np.where(in_world, cells, -1)
    goal = _goal(geo, state)
    free = (
        ~geo.bump[cells][..., :4]
        & (neighbour != (goal if np.ndim(goal) == 0 else goal[..., None]))
        & ~(neighbour[..., None] == robots[:, None, None, :]).any(-1)
        & ~(neighbour[..., None] == lying[:, None, None, :]).any(-1)
    )
    count = free.sum(-1)  # (B, P)
    wants = in_world & (draws[..., 0] < probability) & (count > 0)
    pick = np.minimum((draws[..., 1] * count).astype(np.int64), np.maximum(count - 1, 0))
    choice = (np.cumsum(free, axis=-1) > pick[..., None]).argmax(-1)
    target = np.where(wants, np.take_along_axis(neighbour, choice[..., None], -1)[..., 0], cells)
    n_pieces = cells.shape[1]
    clash = (target[:, :, None] == target[:, None, :]) & wants[:, :, None] & wants[:, None, :]
    clash &= ~np.eye(n_pieces, dtype=bool)[None]
    final = np.where(wants & ~clash.any(-1), target, cells)
    moved = state.copy()
    moved.pieces = np.where(in_world[..., None], geo.rc[final], state.pieces)
    return moved


class _Geometry:
    """Lookup arrays over cell ids (C cells in all): for one layout ``row * N + col``; for a
    :class:`LayoutSet` each layout's cells after those of the layouts before it; for
    :class:`LayoutSlots` a block of the slots' largest rows x cols cells per slot (its
    layout's cells first, then padding no position reaches), rewritten by :meth:`put`."""

    def __init__(self, layout: Layout | LayoutSet) -> None:
        layouts = list(layout.layouts) if isinstance(layout, LayoutSet) else [layout]
        self.block = layout.height * layout.width if isinstance(layout, LayoutSlots) else None
        sizes = [self.block or one.height * one.width for one in layouts]
        self.offset = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        cells = int(sum(sizes))
        actions = len(_ACTION_MOVES)
        #: (C, A) bool, A = 5: the move hits the border or a wall, so it is not applied
        #: (never for the fifth column, COLLECT, which stays).
        self.bump = np.ones((cells, actions), dtype=bool)
        self.bump[:, -1] = False
        #: (C, A) int64: the cell a move leads to, the same cell when it bumps.
        self.target = np.repeat(np.arange(cells, dtype=np.int64)[:, None], actions, axis=1)
        self.rc = np.zeros((cells, 2), dtype=np.int64)  # (row, col) of each cell in its layout
        self.piece_at = np.full(cells, -1, dtype=np.int64)  # the layout's piece index, or -1
        # A set: per layout (L,) arrays, and what a world of each layout starts with.
        count = len(layouts)
        self.widths = np.zeros(count, dtype=np.int64)
        self.goals = np.zeros(count, dtype=np.int64)
        self.scale = np.zeros((count, 2), dtype=np.float32)
        self.is_set = isinstance(layout, LayoutSet)
        if self.is_set:
            n, p = layout.n_robots, layout.n_pieces
            self.starts = np.zeros((count, n, 2), dtype=np.int64)
            self.piece_rc = np.zeros((count, p, 2), dtype=np.int64)
            self.owner0 = np.full((count, p), ABSENT, dtype=np.int64)
            #: (L, n) bool: the robots each layout has (an absent robot starts inactive)
            self.active0 = np.ones((count, n), dtype=bool)
            #: how many layouts have fewer robots than n (0: observe has nothing to blank)
            self.partial = 0
        for i, one in enumerate(layouts):
            self.put(i, one)
        self.width = layouts[0].width  # one layout: N
        self.goal = int(self.goals[0])  # one layout: the goal's cell id
        if isinstance(layout, LayoutSlots):
            layout.watch(self)

    def put(self, i: int, one: Layout) -> None:
        """Layout ``i``'s entries (a slot's new layout, or the first filling)."""
        offset = int(self.offset[i])
        height, width = one.shape
        size = height * width
        moves = _moves(one)
        end = offset + (self.block or size)
        if end > offset + size:  # a slot's padding: stays put, bumps
            self.target[offset + size : end] = np.arange(offset + size, end)[:, None]
            self.bump[offset + size : end, :-1] = True
            self.rc[offset + size : end] = 0
            self.piece_at[offset + size : end] = -1
        self.target[offset : offset + size] = moves.target + offset
        self.bump[offset : offset + size] = moves.bump
        self.rc[offset : offset + size] = moves.rc
        self.piece_at[offset : offset + size] = moves.piece_at
        self.widths[i] = width
        self.goals[i] = offset + one.goal[0] * width + one.goal[1]
        self.scale[i] = (height - 1, width - 1)
        if self.is_set:
            k = one.n_robots
            self.starts[i] = one.goal  # where an absent robot is kept, off the grid
            self.starts[i, :k] = np.array(one.starts, dtype=np.int64).reshape(-1, 2)
            self.partial -= not self.active0[i].all()  # the layout it replaces
            self.active0[i] = False
            self.active0[i, :k] = True
            self.partial += k < len(self.active0[i])
            self.piece_rc[i] = 0
            self.owner0[i] = ABSENT
            if one.n_pieces:
                self.piece_rc[i, : one.n_pieces] = one.pieces
            self.owner0[i, : one.n_pieces] = -1


class _Moves:
    """One layout's entries of :class:`_Geometry`, over its own cell ids ``row * N + col``
    (S = M * N cells): ``target`` (S, A) int64, ``bump`` (S, A) bool, ``rc`` (S, 2) int64,
    ``piece_at`` (S,) int64. Kept per layout (:func:`_moves`), so a slot given a layout it
    has played before copies them instead of deriving them again."""

    def __init__(self, one: Layout) -> None:
        clipped, outside, cells = _grid_moves(one.height, one.width)
        hits = outside | one.walls.reshape(-1)[clipped]
        self.target = _readonly(np.where(hits, np.arange(len(cells))[:, None], clipped))
        self.bump = _readonly(hits)
        self.rc = cells
        self.piece_at = _readonly(one.piece_index.ravel().copy())


@lru_cache(maxsize=256)
def _grid_moves(height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What a move does on an empty ``height`` x ``width`` grid, read-only: the cell id each
    action leads to, clipped at the border (S, A) int64, whether it leaves the grid (S, A)
    bool, and each cell's (row, col) (S, 2) int64, row-major."""
    cells = np.argwhere(np.ones((height, width), dtype=bool)).astype(np.int64)
    moved = cells[:, None, :] + _ACTION_MOVES[None, :, :]  # (S, A, 2)
    inside = (moved >= 0).all(-1) & (moved[..., 0] < height) & (moved[..., 1] < width)
    clipped = np.clip(moved, 0, [height - 1, width - 1])
    flat = clipped[..., 0] * width + clipped[..., 1]
    return _readonly(flat), _readonly(~inside), _readonly(cells)


@lru_cache(maxsize=2048)
def _moves(one: Layout) -> _Moves:
    return _Moves(one)


def _geometry(layout: Layout | LayoutSet) -> _Geometry:
    if isinstance(layout, LayoutSlots):  # kept on the slots: see LayoutSlots.derived
        return layout.derived(("geometry",), lambda: _Geometry(layout))
    return _cached_geometry(layout)


@lru_cache(maxsize=64)
def _cached_geometry(layout: Layout | LayoutSet) -> _Geometry:
    return _Geometry(layout)


@lru_cache(maxsize=16)
def _not_self(n: int) -> np.ndarray:
    """(1, n, n) bool, read-only: False on the diagonal (a robot and itself)."""
    return _readonly(~np.eye(n, dtype=bool)[None])


@lru_cache(maxsize=16)
def _robot_ids(n: int) -> np.ndarray:
    """(1, n, 1) int64, read-only: robot indices, to compare against (B, 1, P) owners."""
    return _readonly(np.arange(n)[None, :, None])


@lru_cache(maxsize=64)
def _world_ids(batch: int) -> np.ndarray:
    """(B, 1) int64, read-only: world indices, to gather one entry per world and robot."""
    return _readonly(np.arange(batch)[:, None])


def _readonly(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def _block(
    here: np.ndarray, there: np.ndarray, moving: np.ndarray, active: np.ndarray
) -> np.ndarray:
    """(B, n) bool: moves refused because of another robot (docs/RULES.md section 6.2).

    ``here`` and ``there`` are (B, n) cell ids before and after each robot's own move;
    ``moving`` marks the active robots whose own move did not bump. Order-independent: the
    pairwise conditions (same target, swap) first, then a fixed point for chains.
    """
    n = here.shape[1]
    if n == 1:
        return np.zeros_like(moving)
    others = active[:, :, None] & active[:, None, :] & _not_self(n)
    both_moving = moving[:, :, None] & moving[:, None, :] & others
    same_target = there[:, :, None] == there[:, None, :]
    swap = (there[:, :, None] == here[:, None, :]) & (here[:, :, None] == there[:, None, :])
    blocked = (both_moving & (same_target | swap)).any(axis=2)
    for _ in range(n):
        final = np.where(moving & ~blocked, there, here)
        occupied = (there[:, :, None] == final[:, None, :]) & others
        newly = moving & ~blocked & occupied.any(axis=2)
        if not newly.any():
            break
        blocked = blocked | newly
    return blocked


def observe(layout: Layout | LayoutSet, state: State, config: ObservationConfig) -> np.ndarray:
    """(B, n_robots, D) float32: each robot's observation vector (docs/RULES.md section 3).

    The thesis's kind: vision layers (k x k each, row-major): walls (outside the grid counts
    as wall), goal, uncollected pieces and, with several robots, the other active robots.
    Then the pieces array: 0 = in the world (or a padding slot of a smaller layout of a set),
    1 = collected by this robot, 0.5 = collected by another robot (only in a fleet). Then
    row / (M - 1) and col / (N - 1) of the world's own map.

    The agnostic kind (docs/RULES.md section 10.4): the same layers over the whole-map view
    of ``config.view`` cells centred on the robot, then the robot's carried pieces divided by
    ``config.max_pieces``.

    A robot absent from its world's layout (a set's layout with fewer robots) sees zeros.
    """
    out = (
        _observe_agnostic(layout, state, config)
        if config.agnostic
        else _observe_thesis(layout, state, config)
    )
    if state.layout_id is not None and isinstance(layout, LayoutSet):
        geo = _geometry(layout)
        if geo.partial:
            out[~geo.active0[state.layout_id]] = 0.0
    return out


def _observe_thesis(layout: Layout | LayoutSet, state: State, config: ObservationConfig):
    """(B, n, D) float32: :func:`observe` of the thesis's kind."""
    pos = state.positions
    batch, n = state.active.shape
    n_pieces = state.owner.shape[1]
    k = config.vision
    width = config.size(layout, n, n_pieces)
    out = np.empty((batch, n, width), dtype=np.float32)
    at = 0
    if k:
        geo = _geometry(layout)
        cells = _cells(geo, pos, state.layout_id)
        out[..., : 2 * k * k] = _static_windows(layout, k)[cells]
        pieces = np.zeros((batch, n, k * k + 1), dtype=np.float32)
        if n_pieces and state.pieces is None:
            slots = _piece_slots(layout, k)[cells]  # (B, n, P), k*k when out of sight
            in_world = np.broadcast_to((state.owner == -1)[:, None, :], slots.shape)
            b_idx, r_idx, p_idx = np.nonzero(in_world)
            pieces[b_idx, r_idx, slots[b_idx, r_idx, p_idx]] = 1.0
        elif n_pieces:  # piece cells in the state: one scatter, unseen pieces to slot k*k
            half = k // 2
            rel = state.pieces[:, None, :, :] - pos[:, :, None, :]  # (B, n, P, 2)
            seen = (np.abs(rel) <= half).all(-1) & (state.owner == -1)[:, None, :]
            slot = np.where(seen, (rel[..., 0] + half) * k + rel[..., 1] + half, k * k)
            rows = np.arange(batch * n, dtype=np.int64).reshape(batch, n, 1) * (k * k + 1)
            pieces.reshape(-1)[(rows + slot).ravel()] = 1.0
        out[..., 2 * k * k : 3 * k * k] = pieces[..., : k * k]
        at = 3 * k * k
        if n > 1:
            out[..., at : at + k * k] = _robots_layer(pos, state.active, k)
            at += k * k
    if config.pieces_array:
        mine = state.owner[:, None, :] == _robot_ids(n)
        taken = (state.owner >= 0)[:, None, :]
        other = 0.5 if n > 1 else 1.0
        array = np.where(mine, 1.0, np.where(taken, other, 0.0))
        delivered = (state.owner <= DELIVERED)[:, None, :]  # only with a capacity
        if delivered.any():
            array = np.where(delivered, 0.5, array)
        out[..., at : at + n_pieces] = array
        at += n_pieces
    if config.position:
        if state.layout_id is None:
            scale = np.array([layout.height - 1, layout.width - 1], dtype=np.float32)
        else:
            scale = _geometry(layout).scale[state.layout_id][:, None, :]
        np.divide(pos, scale, out=out[..., at : at + 2], casting="unsafe")
    return out


def _observe_agnostic(
    layout: Layout | LayoutSet, state: State, config: ObservationConfig
) -> np.ndarray:
    """The agnostic observation (see :func:`observe`): V = view rows x cols cells per layer."""
    pos = state.positions
    batch, n = state.active.shape
    rows, cols = config.view
    half_r, half_c = config.max_rows - 1, config.max_cols - 1
    view = rows * cols
    layers = config.layers(n)
    out = np.zeros((batch, n, layers * view + 1), dtype=np.float32)
    canvas = _canvases(layout, config.max_rows, config.max_cols)
    lid = 0 if state.layout_id is None else state.layout_id[:, None]
    base = lid * canvas.stride + pos[..., 0] * canvas.width + pos[..., 1]  # (B, n)
    index = base[..., None] + canvas.window  # (B, n, V): the view's cells on the canvases
    out[..., :view] = canvas.walls[index]
    out[..., view : 2 * view] = canvas.goal[index]
    if state.owner.shape[1]:
        pieces = state.pieces
        if pieces is None:
            pieces = np.broadcast_to(
                np.array(layout.pieces, dtype=np.int64)[None], (batch, layout.n_pieces, 2)
            )
        rel = pieces[:, None, :, :] - pos[:, :, None, :]  # (B, n, P, 2), inside the view
        b_idx, r_idx, p_idx = np.nonzero(
            np.broadcast_to((state.owner == -1)[:, None, :], rel.shape[:3])
        )
        rel = rel[b_idx, r_idx, p_idx]
        out[b_idx, r_idx, 2 * view + (rel[:, 0] + half_r) * cols + rel[:, 1] + half_c] = 1.0
    if n > 1:
        rel = pos[:, None, :, :] - pos[:, :, None, :]  # (B, n, n, 2): robot j from robot i
        seen = state.active[:, None, :] & _not_self(n)
        b_idx, i_idx, j_idx = np.nonzero(np.broadcast_to(seen, rel.shape[:3]))
        rel = rel[b_idx, i_idx, j_idx]
        out[b_idx, i_idx, 3 * view + (rel[:, 0] + half_r) * cols + rel[:, 1] + half_c] = 1.0
    if config.trail:  # the last layer: the cells left in the last K steps, latest brightest
        if state.trail is None or state.trail.shape[2] != config.trail:
            raise ValueError(
                f"the observation shows a trail of {config.trail} steps; the state carries "
                f"{'none' if state.trail is None else state.trail.shape[2]} (make it with "
                "initial_state(..., trail=K))"
            )
        at = (layers - 1) * view
        for j in range(config.trail - 1, -1, -1):  # older first: a later write is brighter
            cell = state.trail[:, :, j]  # (B, n, 2)
            b_idx, r_idx = np.nonzero(cell[..., 0] >= 0)
            rel = cell[b_idx, r_idx] - pos[b_idx, r_idx]
            spot = at + (rel[:, 0] + half_r) * cols + rel[:, 1] + half_c
            out[b_idx, r_idx, spot] = (config.trail - j) / config.trail
    carrying = (state.owner[:, None, :] == _robot_ids(n)).sum(-1)
    out[..., -1] = carrying / config.max_pieces
    return out


class _Canvases:
    """Each layout's walls and goal padded by the view's half-size, flattened and stacked, so
    a robot's view is one gather: ``walls[base + window]`` (a :class:`LayoutSlots` slot's
    canvas rewritten by :meth:`put`)."""

    def __init__(self, layout: Layout | LayoutSet, max_rows: int, max_cols: int) -> None:
        layouts = list(layout.layouts) if isinstance(layout, LayoutSet) else [layout]
        self.max_rows, self.max_cols = max_rows, max_cols
        pad_r, pad_c = max_rows - 1, max_cols - 1
        grid_r = layout.height if isinstance(layout, LayoutSlots) else max(
            one.height for one in layouts)  # fmt: skip
        grid_c = layout.width if isinstance(layout, LayoutSlots) else max(
            one.width for one in layouts)  # fmt: skip
        height = grid_r + 2 * pad_r
        self.width = grid_c + 2 * pad_c
        self._walls = np.ones((len(layouts), height, self.width), dtype=np.float32)
        self._goal = np.zeros_like(self._walls)
        for i, one in enumerate(layouts):
            self.put(i, one)
        self.stride = height * self.width
        self.walls, self.goal = self._walls.reshape(-1), self._goal.reshape(-1)  # views
        rows, cols = 2 * max_rows - 1, 2 * max_cols - 1
        self.window = (np.arange(rows)[:, None] * self.width + np.arange(cols)[None, :]).ravel()
        if isinstance(layout, LayoutSlots):
            layout.watch(self)

    def put(self, i: int, one: Layout) -> None:
        """Layout ``i``'s canvas (a slot's new layout, or the first filling)."""
        if one.height > self.max_rows or one.width > self.max_cols:
            raise ValueError(
                f"map {one.name!r} is {one.height}x{one.width}, larger than the agnostic "
                f"observation's maximum {self.max_rows}x{self.max_cols}"
            )
        pad_r, pad_c = self.max_rows - 1, self.max_cols - 1
        self._walls[i] = 1.0
        self._goal[i] = 0.0
        self._walls[i, pad_r : pad_r + one.height, pad_c : pad_c + one.width] = one.walls
        self._goal[i, pad_r + one.goal[0], pad_c + one.goal[1]] = 1.0


def _canvases(layout: Layout | LayoutSet, max_rows: int, max_cols: int) -> _Canvases:
    if isinstance(layout, LayoutSlots):
        key = ("canvases", max_rows, max_cols)
        return layout.derived(key, lambda: _Canvases(layout, max_rows, max_cols))
    return _cached_canvases(layout, max_rows, max_cols)


@lru_cache(maxsize=64)
def _cached_canvases(layout: Layout | LayoutSet, max_rows: int, max_cols: int) -> _Canvases:
    return _Canvases(layout, max_rows, max_cols)


def _robots_layer(pos: np.ndarray, active: np.ndarray, k: int) -> np.ndarray:
    """(B, n, k*k) float32: the other active robots within each robot's window."""
    batch, n = active.shape
    half = k // 2
    rel = pos[:, None, :, :] - pos[:, :, None, :]  # (B, n, n, 2): robot j relative to robot i
    seen = (np.abs(rel) <= half).all(axis=-1) & active[:, None, :] & _not_self(n)
    layer = np.zeros((batch, n, k * k), dtype=np.float32)
    b_idx, i_idx, j_idx = np.nonzero(seen)
    rel = rel[b_idx, i_idx, j_idx]
    layer[b_idx, i_idx, (rel[:, 0] + half) * k + rel[:, 1] + half] = 1.0
    return layer


@lru_cache(maxsize=64)
def _piece_slots(layout: Layout, k: int) -> np.ndarray:
    """(M * N, P) int64: where piece p shows in the window around each cell; k*k if not."""
    half = k // 2
    rc = _geometry(layout).rc
    pieces = np.array(layout.pieces, dtype=np.int64).reshape(-1, 2)
    rel = pieces[None, :, :] - rc[:, None, :]  # (C, P, 2)
    inside = (np.abs(rel) <= half).all(axis=-1)
    slots = np.where(inside, (rel[..., 0] + half) * k + rel[..., 1] + half, k * k)
    slots.setflags(write=False)
    return slots


def _static_windows(layout: Layout | LayoutSet, k: int) -> np.ndarray:
    """(C, 2 * k * k) float32: the wall and goal windows around every cell id (a
    :class:`LayoutSlots` slot's block rewritten with the slot, :class:`_SlotWindows`)."""
    if isinstance(layout, LayoutSlots):
        return layout.derived(("windows", k), lambda: _SlotWindows(layout, k)).windows
    return _cached_static_windows(layout, k)


@lru_cache(maxsize=64)
def _cached_static_windows(layout: Layout | LayoutSet, k: int) -> np.ndarray:
    if isinstance(layout, LayoutSet):
        out = np.concatenate([_static_windows(one, k) for one in layout.layouts])
        out.setflags(write=False)
        return out
    half = k // 2
    walls = np.pad(layout.walls, half, constant_values=True).astype(np.float32)
    goal = np.zeros(layout.shape, dtype=np.float32)
    goal[layout.goal] = 1.0
    goal = np.pad(goal, half)
    cells = layout.height * layout.width  # the k x k window at each cell, row-major
    out = np.empty((cells, 2 * k * k), dtype=np.float32)
    out[:, : k * k] = sliding_window_view(walls, (k, k)).reshape(cells, k * k)
    out[:, k * k :] = sliding_window_view(goal, (k, k)).reshape(cells, k * k)
    out.setflags(write=False)
    return out


class _SlotWindows:
    """The static windows of :class:`LayoutSlots`: a block of rows x cols cells per slot,
    rewritten with the slot's layout."""

    def __init__(self, slots: LayoutSlots, k: int) -> None:
        self.k, self.block = k, slots.height * slots.width
        self.windows = np.zeros((len(slots) * self.block, 2 * k * k), dtype=np.float32)
        for i, one in enumerate(slots.layouts):
            self.put(i, one)
        slots.watch(self)

    def put(self, i: int, one: Layout) -> None:
        start = i * self.block
        self.windows[start : start + self.block] = 0.0
        self.windows[start : start + one.height * one.width] = _static_windows(one, self.k)
