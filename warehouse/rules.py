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
    if actions.shape != state.active.shape:
        raise ValueError(f"actions must have shape {state.active.shape}, got {actions.shape}")
    active = state.active
    checked = np.where(active, actions, 0)
    if checked.size and (checked.min() < 0 or checked.max() > 3):
        raise ValueError("actions must be 0 (up), 1 (down), 2 (left) or 3 (right)")
    height, width = layout.shape
    pos = state.positions
    target = pos + MOVES[checked]
    inside = (
        (target[..., 0] >= 0) & (target[..., 0] < height)
        & (target[..., 1] >= 0) & (target[..., 1] < width)
    )
    rows = np.clip(target[..., 0], 0, height - 1)
    cols = np.clip(target[..., 1], 0, width - 1)
    bumped = active & (~inside | layout.walls[rows, cols])
    moving = active & ~bumped
    robot_blocked = _robot_blocks(pos, target, moving, active, width)
    moved = moving & ~robot_blocked
    new_pos = np.where(moved[..., None], target, pos)

    reached = moved & (new_pos[..., 0] == layout.goal[0]) & (new_pos[..., 1] == layout.goal[1])
    owner = state.owner.copy()
    collected = np.zeros_like(moved)
    if layout.n_pieces:
        piece = layout.piece_index[new_pos[..., 0], new_pos[..., 1]]  # (B, n)
        safe = np.maximum(piece, 0)
        free = np.take_along_axis(owner, safe, axis=1) == -1
        collected = moved & (piece >= 0) & free
        b_idx, r_idx = np.nonzero(collected)
        owner[b_idx, piece[b_idx, r_idx]] = r_idx
    carrying = State(new_pos, owner, active, state.steps).carrying()

    reward = np.where(active, rewards.energy, 0.0)
    reward = reward + np.where(reached, rewards.delivery * carrying, 0.0)
    reward = reward + np.where(bumped, rewards.bump, 0.0)
    reward = reward + np.where(robot_blocked, rewards.robot_block_cost, 0.0)
    reward = reward + np.where(collected, rewards.piece, 0.0)

    steps = state.steps + 1
    if max_steps is None:
        truncated = np.zeros_like(active)
    else:
        truncated = active & ~reached & (steps >= max_steps)[:, None]
    next_state = State(new_pos, owner, active & ~reached & ~truncated, steps)
    outcome = StepOutcome(
        reward=reward.astype(np.float32),
        terminated=reached,
        truncated=truncated,
        blocked=bumped | robot_blocked,
        bumped=bumped,
        collected=collected,
    )
    return next_state, outcome


def _robot_blocks(
    pos: np.ndarray, target: np.ndarray, moving: np.ndarray, active: np.ndarray, width: int
) -> np.ndarray:
    """(B, n) bool: moves refused because of another robot (order-independent)."""
    n = pos.shape[1]
    if n == 1:
        return np.zeros_like(moving)
    here = pos[..., 0] * width + pos[..., 1]  # (B, n) cell ids
    there = target[..., 0] * width + target[..., 1]
    others = active[:, :, None] & active[:, None, :] & ~np.eye(n, dtype=bool)[None]
    both_moving = moving[:, :, None] & moving[:, None, :] & others
    same_target = both_moving & (there[:, :, None] == there[:, None, :])
    swap = both_moving & (there[:, :, None] == here[:, None, :]) & (
        here[:, :, None] == there[:, None, :]
    )
    blocked = (same_target | swap).any(axis=2)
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
        pieces = np.array(layout.pieces, dtype=np.int64).reshape(1, -1, 2)
        in_world = (state.owner == -1)[:, None, :]  # (B, 1, P)
        parts.append(_window(pos, np.broadcast_to(pieces, (batch,) + pieces.shape[1:]),
                             np.broadcast_to(in_world, (batch, n, layout.n_pieces)), k))
        if n > 1:
            seen = state.active[:, None, :] & ~np.eye(n, dtype=bool)[None]
            parts.append(_window(pos, pos, seen, k))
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


def _window(pos: np.ndarray, things: np.ndarray, present: np.ndarray, k: int) -> np.ndarray:
    """(B, n, k*k) float32 layer marking ``things`` (B, m, 2) where ``present`` (B, n, m)."""
    batch, n = pos.shape[:2]
    half = k // 2
    rel = things[:, None, :, :] - pos[:, :, None, :]  # (B, n, m, 2)
    inside = (np.abs(rel) <= half).all(axis=-1) & present
    slot = np.where(inside, (rel[..., 0] + half) * k + rel[..., 1] + half, k * k)
    layer = np.zeros((batch, n, k * k + 1), dtype=np.float32)
    b_idx = np.arange(batch)[:, None, None]
    r_idx = np.arange(n)[None, :, None]
    layer[b_idx, r_idx, slot] = 1.0
    return layer[..., : k * k]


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
