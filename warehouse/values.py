"""Best returns over the compiled single-robot tables, shared by the solvers (no solver
imports another's internals): the longest-path values of every state, and the error every
solver raises.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .tables import Transitions, load_codes

#: The exact search refuses layouts with more single-robot states than this; a fleet's search
#: holds at most this many joint states before it settles for a plan and a bound.
MAX_SOLVER_STATES = 1 << 20
#: Value iteration stops when no value moves by more than this.
TOLERANCE = 1e-10


class SolverError(ValueError):
    """The solver cannot answer for this layout or these rewards."""


def continuation(table: Transitions, value: np.ndarray, length: np.ndarray):
    q = table.reward.astype(np.float64) + np.where(table.terminated, 0.0, value[table.next_state])
    q_len = 1 + np.where(table.terminated, 0, length[table.next_state])
    return q, q_len


def best_values(table: Transitions) -> tuple[np.ndarray, np.ndarray]:
    """Best return and its fewest steps from every state (Bellman-Ford, longest path)."""
    value = np.full(table.n_states, -np.inf)
    length = np.full(table.n_states, np.iinfo(np.int64).max // 4, dtype=np.int64)
    for _ in range(table.n_states + 1):
        q, q_len = continuation(table, value, length)
        new_value = q.max(axis=1)
        new_length = np.where(q == new_value[:, None], q_len, np.iinfo(np.int64).max).min(axis=1)
        new_length = np.where(np.isfinite(new_value), new_length, length)
        if np.array_equal(new_value, value) and np.array_equal(new_length, length):
            return value, length
        value, length = new_value, new_length
    raise SolverError("the search did not converge (rewards with a paying cycle?)")


def optimal_action_values(table, gamma: float) -> np.ndarray:
    """(S, A) float64: the optimal discounted action values Q* of every state of the compiled
    ``table`` (:func:`~warehouse.tables.compile_transitions`) at discount ``gamma`` in (0, 1),
    by value iteration to :data:`TOLERANCE`; the goal ends a return, the step limit does not (the
    values a learner that bootstraps through the limit estimates)."""
    reward = table.reward.astype(np.float64)
    going_on = ~table.terminated
    value = np.zeros(table.n_states)
    while True:
        q = reward + gamma * np.where(going_on, value[table.next_state], 0.0)
        new = q.max(axis=1)
        if np.abs(new - value).max() <= TOLERANCE:
            return q
        value = new


def by_held_pieces(table: Transitions, value: np.ndarray, loads: int) -> np.ndarray:
    """(F, loads, 2^P) float64: ``value`` (S,) over a table compiled with a robot capacity,
    read at each free cell with the robot holding ``c`` pieces and the set ``A`` still in the
    world (:func:`~warehouse.tables.load_codes`); -inf where no state is such (fewer than
    ``c`` pieces outside ``A``). The team solvers' lone values under a capacity."""
    codes = load_codes(table.layout.n_pieces, loads)  # (loads, 2^P)
    cells = np.arange(table.n_states // table.n_codes)[:, None, None]
    out = value[cells * table.n_codes + np.maximum(codes, 0)[None]].astype(np.float64)
    out[:, codes < 0] = -np.inf
    return out


@lru_cache(maxsize=8)
def _subset_pairs(p: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """All (A, S) with S a subset of A, sorted by A; and where each A's run starts."""
    a_list, s_list = [], []
    for a in range(1 << p):
        s = a
        while True:
            a_list.append(a)
            s_list.append(s)
            if s == 0:
                break
            s = (s - 1) & a
    a_arr, s_arr = np.array(a_list), np.array(s_list)
    order = np.argsort(a_arr, kind="stable")
    a_arr, s_arr = a_arr[order], s_arr[order]
    starts = np.flatnonzero(np.r_[True, np.diff(a_arr) != 0])
    return a_arr, s_arr, starts


#: From this many rows on (or when the gather would pass 2^22 values), :func:`best_split`
#: loops over the 3^P (set, subset) pairs with one whole-row operation each instead of
#: gathering every pair at once (rows x 3^P values): 22 times faster on 16,384 rows and 6
#: pieces, and its memory stays rows x 2^P.
ROWS_FOR_PAIR_LOOP = 128


def best_split(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """(..., 2^P) float64: the best split of each piece set A between two groups of robots,
    ``max over S subset of A of left[A - S] + right[S]`` (left and right (..., 2^P) float64,
    broadcast against each other)."""
    left, right = np.broadcast_arrays(left, right)
    n = left.shape[-1]
    rows, pairs = left.size // max(n, 1), 3 ** (n.bit_length() - 1)
    if rows < ROWS_FOR_PAIR_LOOP and rows * pairs <= 1 << 22:  # a gather of at most 32 MB
        a, s, starts = _subset_pairs(n.bit_length() - 1)
        return np.maximum.reduceat(left[..., a ^ s] + right[..., s], starts, axis=-1)
    by_set_l = np.ascontiguousarray(np.moveaxis(left, -1, 0), dtype=np.float64)  # (2^P, ...)
    by_set_r = np.ascontiguousarray(np.moveaxis(right, -1, 0), dtype=np.float64)
    out = by_set_l + by_set_r[0]  # S = {} for every A
    pair = np.empty_like(out[0])
    for a in range(1, n):
        best, s = out[a], a
        while s:  # every non-empty S within A
            np.add(by_set_l[a ^ s], by_set_r[s], out=pair)
            np.maximum(best, pair, out=best)
            s = (s - 1) & a
    return np.moveaxis(out, 0, -1)


__all__ = [
    "MAX_SOLVER_STATES",
    "TOLERANCE",
    "SolverError",
    "best_split",
    "best_values",
    "by_held_pieces",
    "continuation",
    "optimal_action_values",
]
