"""The rules of the world as pure functions over B worlds at once (SPEC sections 1, 2 and 7).

``step`` and ``observe`` take and return plain numpy arrays with a leading batch dimension;
they never mutate their inputs. The PettingZoo env (one world) and the compiled transition
tables (every single-robot state at once) both call these functions, so each rule lives here
and only here.

Fleet moves (SPEC section 7) resolve order-independently: a move is refused when its target is
a wall or the border, when two robots aim at the same cell, when two robots would swap cells,
or (repeated until nothing changes, which settles chains) when the target holds a robot that
ends the step there. Robots moving round a cycle of three or more all move.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .types import MOVES, Layout, ObservationConfig, Rewards, State, StepOutcome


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
    """Advance B worlds by one step.

    Args:
        layout: the map shared by the B worlds.
        state: the current state; not modified.
        actions: (B, n_robots) integers in 0..3; entries of inactive robots are ignored.
        rewards: the Eq. 3.1 reward terms.
        max_steps: the step limit; a robot still active when the world's step count reaches it
            is truncated. ``None`` for no limit.

    Returns:
        The next state and the per-robot outcome, all arrays (B, n_robots).
    """
    actions = np.asarray(actions, dtype=np.int64)
    active = state.active
    if actions.shape != active.shape:
        raise ValueError(f"actions must have shape {active.shape}, got {actions.shape}")
    checked = np.where(active, actions, 0)
    if checked.size and (checked.min() < 0 or checked.max() > 3):
        raise ValueError("actions must be 0 (up), 1 (down), 2 (left) or 3 (right)")
    geo = _geometry(layout)
    cell = state.positions[..., 0] * layout.width + state.positions[..., 1]  # (B, n) cell ids
    target = geo.target[cell, checked]
    bumped = active & geo.bump[cell, checked]
    moving = active & ~bumped
    robot_blocked = _robot_blocks(cell, target, moving, active)
    moved = moving & ~robot_blocked
    new_cell = np.where(moved, target, cell)

    reached = moved & (new_cell == geo.goal)
    owner = state.owner
    collected = moved
    if layout.n_pieces:
        piece = geo.piece_at[new_cell]  # (B, n), -1 where there is none
        rows = np.arange(len(owner))[:, None]
        collected = moved & (piece >= 0) & (owner[rows, np.maximum(piece, 0)] == -1)
        if collected.any():
            owner = owner.copy()
            b_idx, r_idx = np.nonzero(collected)
            owner[b_idx, piece[b_idx, r_idx]] = r_idx
    else:
        collected = np.zeros_like(moved)
    carrying = (owner[:, None, :] == np.arange(active.shape[1])[None, :, None]).sum(axis=-1)

    reward = (
        rewards.energy * active
        + rewards.delivery * carrying * reached
        + rewards.bump * bumped
        + rewards.robot_block_cost * robot_blocked
        + rewards.piece * collected
    )
    steps = state.steps + 1
    if max_steps is None:
        truncated = np.zeros_like(active)
    else:
        truncated = active & ~reached & (steps >= max_steps)[:, None]
    next_state = State(geo.rc[new_cell], owner, active & ~reached & ~truncated, steps)
    outcome = StepOutcome(
        reward=reward.astype(np.float32),
        terminated=reached,
        truncated=truncated,
        blocked=bumped | robot_blocked,
        bumped=bumped,
        collected=collected,
    )
    return next_state, outcome


class _Geometry:
    """Per-layout lookup arrays over flat cell ids ``row * N + col`` (C = M * N cells)."""

    def __init__(self, layout: Layout) -> None:
        height, width = layout.shape
        rc = np.argwhere(np.ones(layout.shape, dtype=bool)).astype(np.int64)  # (C, 2) row-major
        moved = rc[:, None, :] + MOVES[None, :, :]  # (C, 4, 2): a move, before the wall rule
        inside = (moved >= 0).all(-1) & (moved[..., 0] < height) & (moved[..., 1] < width)
        clipped = np.clip(moved, 0, [height - 1, width - 1])
        #: (C, 4) bool: the move hits the border or a wall, so it is not applied.
        self.bump = ~inside | layout.walls[clipped[..., 0], clipped[..., 1]]
        here = np.arange(height * width)[:, None]
        #: (C, 4) int64: the cell a move leads to, the same cell when it bumps.
        self.target = np.where(self.bump, here, clipped[..., 0] * width + clipped[..., 1])
        self.rc = rc  # (C, 2) int64: (row, col) of each cell id
        self.piece_at = layout.piece_index.ravel()  # (C,) int64
        self.goal = layout.goal[0] * width + layout.goal[1]


@lru_cache(maxsize=64)
def _geometry(layout: Layout) -> _Geometry:
    return _Geometry(layout)


@lru_cache(maxsize=16)
def _not_self(n: int) -> np.ndarray:
    return ~np.eye(n, dtype=bool)[None]


def _robot_blocks(
    here: np.ndarray, there: np.ndarray, moving: np.ndarray, active: np.ndarray
) -> np.ndarray:
    """(B, n) bool: moves refused because of another robot (order-independent).

    ``here`` and ``there`` are (B, n) cell ids before and after each robot's own move.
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
    """(B, n_robots, D) float32: each robot's observation vector, in the SPEC order.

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
        mine = state.owner[:, None, :] == np.arange(n)[None, :, None]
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
