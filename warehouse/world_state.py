"""The world's state as one vector: PettingZoo's ``state()`` (docs/RULES.md section 6.5).

A centralised critic or a QMIX mixer wants the world, not the robots' views of it. For a grid
of ``H x W`` cells (the map's size, or a stated larger one: cells outside the map count as
walls), ``n`` robots and ``P`` piece slots, the state is a float32 vector of length
``(3 + n) H W + P n``, every entry 0 or 1:

- ``H W`` cells each, row-major, the map anchored at the top-left: the walls, the goal, the
  pieces lying in the world, then one layer per robot with a 1 on its cell (all zeros once
  the robot has left the grid);
- ``P x n``, row-major: a 1 at ``(p, i)`` when robot ``i`` holds piece ``p`` (and keeps it
  once it has delivered it: a held piece of a robot that left was delivered, or is lost at
  the step limit).

It is the same construction for one robot and for any fleet, and it determines the world's
transition (what a robot's observation does not: its view is cut to a window); the step count
is not in it. Pure numpy over :class:`~warehouse.types.State`; every world of a
:class:`~warehouse.types.LayoutSet` batch is drawn on its own layout.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .types import Layout, LayoutSet, State

#: The state's layers before the robots' (one layer per robot follows them).
STATIC_LAYERS = ("walls", "goal", "pieces")


def world_state_size(rows: int, cols: int, n_robots: int, n_pieces: int) -> int:
    """The length of :func:`world_state` for a ``rows x cols`` grid."""
    return (len(STATIC_LAYERS) + n_robots) * rows * cols + n_pieces * n_robots


def world_state(
    layout: Layout | LayoutSet,
    state: State,
    shape: tuple[int, int] | None = None,
    n_pieces: int | None = None,
) -> np.ndarray:
    """(B, D) float32: the state of each of ``state``'s B worlds (module doc).

    ``shape``: the grid ``(rows, cols)`` the layers cover (default: the layout's, for a
    :class:`LayoutSet` its largest); ``n_pieces``: the piece slots (default: the state's).
    Raises ValueError when a map does not fit ``shape`` or its pieces ``n_pieces``."""
    rows, cols = shape or (layout.height, layout.width)
    batch, n = state.active.shape
    slots = state.owner.shape[1] if n_pieces is None else n_pieces
    if state.owner.shape[1] > slots:
        raise ValueError(f"the state has {state.owner.shape[1]} piece slots, more than {slots}")
    cells = rows * cols
    canvas = _canvas(layout, rows, cols)
    lid = np.zeros(batch, np.int64) if state.layout_id is None else state.layout_id
    out = np.zeros((batch, world_state_size(rows, cols, n, slots)), dtype=np.float32)
    out[:, : 2 * cells] = canvas[lid]
    owner = state.owner
    if owner.shape[1]:
        pieces = state.pieces
        if pieces is None:
            pieces = np.broadcast_to(np.array(layout.pieces, np.int64)[None], (*owner.shape, 2))
        b, p = np.nonzero(owner == -1)
        out[b, 2 * cells + pieces[b, p, 0] * cols + pieces[b, p, 1]] = 1.0
        b, p = np.nonzero(owner >= 0)
        out[b, (3 + n) * cells + p * n + owner[b, p]] = 1.0
    b, i = np.nonzero(state.active)
    where = state.positions[b, i]
    out[b, (3 + i) * cells + where[:, 0] * cols + where[:, 1]] = 1.0
    return out


@lru_cache(maxsize=64)
def _canvas(layout: Layout | LayoutSet, rows: int, cols: int) -> np.ndarray:
    """(L, 2 rows cols) float32, read-only: each layout's walls (padding counts as wall) and
    goal layers, flattened."""
    layouts = layout.layouts if isinstance(layout, LayoutSet) else (layout,)
    out = np.zeros((len(layouts), 2, rows, cols), dtype=np.float32)
    for k, one in enumerate(layouts):
        if one.height > rows or one.width > cols:
            raise ValueError(
                f"map {one.name!r} is {one.height}x{one.width}, larger than the state's "
                f"grid {rows}x{cols}"
            )
        out[k, 0] = 1.0
        out[k, 0, : one.height, : one.width] = one.walls
        out[k, 1, one.goal[0], one.goal[1]] = 1.0
    out = out.reshape(len(layouts), -1)
    out.setflags(write=False)
    return out
