"""The rules of the world as pure functions over B worlds at once (docs/RULES.md, 1-3 and 6).

``step`` and ``observe`` take and return plain numpy arrays with a leading batch dimension;
they never mutate their inputs. The PettingZoo env (one world) and the compiled transition
tables (every single-robot state at once) both call these functions, so each rule lives here
and only here.

``step`` is a chain of named stages, one rule each: ``_checked_actions`` (validation),
``_move`` (target cell, wall and border bumps), ``_block`` (robot-robot blocking),
``_collect`` (pieces), ``_deliver`` (the goal), ``_reward`` (Eq. 3.1) and ``_truncate`` (the
step limit).

Fleet moves (docs/RULES.md section 6) resolve order-independently: a move is refused when its
target is a wall or the border, when two robots aim at the same cell, when two robots would
swap cells, or (repeated until nothing changes, which settles chains) when the target holds a
robot that ends the step there. Robots moving round a cycle of three or more all move.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .types import MOVES, N_ACTIONS, Layout, ObservationConfig, Rewards, State, StepOutcome


def initial_state(layout: Layout, batch_size: int = 1) -> State:
    """B copies of the start of an episode: robots on their starts, every piece in the world."""
    starts = np.array(layout.starts, dtype=np.int64).reshape(1, -1, 2)
    n = starts.shape[1]
    return State(
        positions=np.repeat(starts, batch_size, axis=0),
        owner=np.full((batch_size, layout.n_pieces), -1, dtype=np.int64),
        active=np.ones((batch_size, n), dtype=bool),
        steps=np.zeros(batch_size, dtype=np.int64),
    )


def step(
    layout: Layout,
    state: State,
    actions: np.ndarray,
    rewards: Rewards = Rewards(),
    max_steps: int | None = None,
) -> tuple[State, StepOutcome]:
    """Advance B worlds by one step (docs/RULES.md sections 1 and 6).

    Args:
        layout: the map shared by the B worlds.
        state: the current state; not modified.
        actions: (B, n_robots) integers in ``0..N_ACTIONS-1`` (:class:`~warehouse.types.Action`);
            entries of inactive robots are ignored.
        rewards: the Eq. 3.1 reward terms.
        max_steps: the step limit; a robot still active when the world's step count reaches it
            is truncated. ``None`` for no limit.

    Returns:
        The next state and the per-robot outcome, all arrays (B, n_robots).
    """
    geo = _geometry(layout)
    active = state.active
    actions = _checked_actions(actions, active)
    here = state.positions[..., 0] * layout.width + state.positions[..., 1]  # (B, n) cell ids
    target, bumped = _move(geo, here, actions, active)
    moving = active & ~bumped
    robot_blocked = _block(here, target, moving, active)
    moved = moving & ~robot_blocked
    there = np.where(moved, target, here)
    owner, collected = _collect(geo, state.owner, there, moved)
    reached = _deliver(geo, there, moved)
    reward = _reward(rewards, owner, active, reached, bumped, robot_blocked, collected)
    steps, truncated = _truncate(state.steps, active, reached, max_steps)
    next_state = State(geo.rc[there], owner, active & ~reached & ~truncated, steps)
    outcome = StepOutcome(
        reward=reward,
        terminated=reached,
        truncated=truncated,
        blocked=bumped | robot_blocked,
        bumped=bumped,
        collected=collected,
    )
    return next_state, outcome


def _checked_actions(actions: np.ndarray, active: np.ndarray) -> np.ndarray:
    """(B, n) int64 actions, 0 for inactive robots; raises ``ValueError`` on a bad shape or
    an action outside ``0..N_ACTIONS-1`` of an active robot."""
    actions = np.asarray(actions, dtype=np.int64)
    if actions.shape != active.shape:
        raise ValueError(f"actions must have shape {active.shape}, got {actions.shape}")
    checked = np.where(active, actions, 0)
    # One reduction for both bounds: seen as unsigned, a negative action is huge.
    if checked.size and checked.view(np.uint64).max() >= N_ACTIONS:
        raise ValueError("actions must be 0 (up), 1 (down), 2 (left) or 3 (right)")
    return checked


def _move(
    geo: _Geometry, here: np.ndarray, actions: np.ndarray, active: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Each robot's own move, ignoring the others (docs/RULES.md section 1.4).

    Returns the target cell ids (B, n), the robot's own cell when the move bumps, and
    ``bumped`` (B, n): an active robot's move into a wall or the border is refused.
    """
    return geo.target[here, actions], active & geo.bump[here, actions]


def _collect(
    geo: _Geometry, owner: np.ndarray, there: np.ndarray, moved: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pieces collected by robots that moved onto them (docs/RULES.md section 1.5).

    Returns the new ``owner`` (B, P), a copy only when something was collected, and
    ``collected`` (B, n). Two robots never enter the same cell, so no piece has two takers.
    """
    if not owner.shape[1]:
        return owner, np.zeros_like(moved)
    piece = geo.piece_at[there]  # (B, n), -1 where there is none
    collected = moved & (piece >= 0) & (owner[_world_ids(len(owner)), np.maximum(piece, 0)] == -1)
    if collected.any():
        owner = owner.copy()
        b_idx, r_idx = np.nonzero(collected)
        owner[b_idx, piece[b_idx, r_idx]] = r_idx
    return owner, collected


def _deliver(geo: _Geometry, there: np.ndarray, moved: np.ndarray) -> np.ndarray:
    """(B, n) bool: robots that moved into the goal; they terminate (docs/RULES.md 1.6)."""
    return moved & (there == geo.goal)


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


def _truncate(
    steps: np.ndarray, active: np.ndarray, reached: np.ndarray, max_steps: int | None
) -> tuple[np.ndarray, np.ndarray]:
    """The step counts after this step (B,) and ``truncated`` (B, n): robots still active
    when the count reaches ``max_steps`` (docs/RULES.md section 1.7)."""
    steps = steps + 1
    if max_steps is None:
        return steps, np.zeros_like(active)
    return steps, active & ~reached & (steps >= max_steps)[:, None]


class _Geometry:
    """Per-layout lookup arrays over flat cell ids ``row * N + col`` (C = M * N cells)."""

    def __init__(self, layout: Layout) -> None:
        height, width = layout.shape
        rc = np.argwhere(np.ones(layout.shape, dtype=bool)).astype(np.int64)  # (C, 2) row-major
        moved = rc[:, None, :] + MOVES[None, :, :]  # (C, A, 2): a move, before the wall rule
        inside = (moved >= 0).all(-1) & (moved[..., 0] < height) & (moved[..., 1] < width)
        clipped = np.clip(moved, 0, [height - 1, width - 1])
        #: (C, A) bool, A = N_ACTIONS: the move hits the border or a wall, so it is not applied.
        self.bump = ~inside | layout.walls[clipped[..., 0], clipped[..., 1]]
        here = np.arange(height * width)[:, None]
        #: (C, A) int64: the cell a move leads to, the same cell when it bumps.
        self.target = np.where(self.bump, here, clipped[..., 0] * width + clipped[..., 1])
        self.rc = rc  # (C, 2) int64: (row, col) of each cell id
        self.piece_at = layout.piece_index.ravel()  # (C,) int64
        self.goal = layout.goal[0] * width + layout.goal[1]


@lru_cache(maxsize=64)
def _geometry(layout: Layout) -> _Geometry:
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


def observe(layout: Layout, state: State, config: ObservationConfig) -> np.ndarray:
    """(B, n_robots, D) float32: each robot's observation vector, in the order of
    docs/RULES.md section 3.

    Vision layers (k x k each, row-major): walls (outside the grid counts as wall), goal,
    uncollected pieces and, with several robots, the other active robots. Then the pieces
    array: 0 = in the world, 1 = collected by this robot, 0.5 = collected by another robot
    (only possible in a fleet). Then row / (M - 1) and col / (N - 1).
    """
    pos = state.positions
    batch, n = state.active.shape
    parts = []
    k = config.vision
    if k:
        cells = pos[..., 0] * layout.width + pos[..., 1]
        parts.append(_static_windows(layout, k)[cells])
        pieces = np.zeros((batch, n, k * k + 1), dtype=np.float32)
        if layout.n_pieces:
            slots = _piece_slots(layout, k)[cells]  # (B, n, P), k*k when out of sight
            in_world = np.broadcast_to((state.owner == -1)[:, None, :], slots.shape)
            b_idx, r_idx, p_idx = np.nonzero(in_world)
            pieces[b_idx, r_idx, slots[b_idx, r_idx, p_idx]] = 1.0
        parts.append(pieces[..., : k * k])
        if n > 1:
            parts.append(_robots_layer(pos, state.active, k))
    if config.pieces_array:
        mine = state.owner[:, None, :] == _robot_ids(n)
        taken = (state.owner != -1)[:, None, :]
        other = 0.5 if n > 1 else 1.0
        parts.append(np.where(mine, 1.0, np.where(taken, other, 0.0)).astype(np.float32))
    if config.position:
        scale = np.array([layout.height - 1, layout.width - 1], dtype=np.float32)
        parts.append(pos.astype(np.float32) / scale)
    if not parts:
        return np.zeros((batch, n, 0), dtype=np.float32)
    return np.concatenate(parts, axis=-1).astype(np.float32, copy=False)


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


@lru_cache(maxsize=64)
def _static_windows(layout: Layout, k: int) -> np.ndarray:
    """(M * N, 2 * k * k) float32: the wall and goal windows around every cell."""
    half = k // 2
    walls = np.pad(layout.walls, half, constant_values=True).astype(np.float32)
    goal = np.zeros(layout.shape, dtype=np.float32)
    goal[layout.goal] = 1.0
    goal = np.pad(goal, half)
    out = np.empty((layout.height * layout.width, 2 * k * k), dtype=np.float32)
    for r in range(layout.height):
        for c in range(layout.width):
            out[r * layout.width + c, : k * k] = walls[r : r + k, c : c + k].ravel()
            out[r * layout.width + c, k * k :] = goal[r : r + k, c : c + k].ravel()
    out.setflags(write=False)
    return out
