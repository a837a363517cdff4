"""Transition tables compiled once from the rules, for one robot.

A single-robot world's state is (free cell, set of collected pieces): ``S = F * 2**P`` states,
784 at most on the thesis maps. Calling :func:`warehouse.rules.step` on all of them for each
action yields the whole dynamics as arrays, which then serve both speeds: the PettingZoo env
(one lookup per step) and batched training (one gather for thousands of worlds). The step limit
is not in the table; the caller counts steps.

State index: ``s = free_cell_index * 2**P + mask``, bit ``i`` of ``mask`` set when piece ``i``
(row-major) has been collected. With a robot capacity (docs/RULES.md section 10.5) a piece is
in the world, carried or delivered: ``s = free_cell_index * 3**P + code``, digit ``i`` of the
base-3 ``code`` that state of piece ``i`` (0, 1, 2).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import rules
from .types import DELIVERED, Layout, ObservationConfig, Rewards, State, n_actions

#: The largest state space the env compiles into tables; larger maps step through the rules.
MAX_TABLE_STATES = 1 << 16


class StateSpaceTooLarge(ValueError):
    """The layout has more single-robot states than a table or a search allows."""


def n_states(layout: Layout, capacity: int | None = None) -> int:
    """Number of single-robot states (free cells x collected sets; with a capacity free
    cells x 3^pieces: each piece in the world, carried or delivered)."""
    return int((~layout.walls).sum()) * _base(capacity) ** layout.n_pieces


def _base(capacity: int | None) -> int:
    """States of one piece: in the world or collected; with a capacity also delivered."""
    return 2 if capacity is None else 3


@dataclass(frozen=True)
class Transitions:
    """The single-robot dynamics; arrays (S, A) are indexed by [state, action], A = 4 actions
    (5 under ``collect="action"``)."""

    layout: Layout
    rewards: Rewards
    next_state: np.ndarray  # (S, A) int64
    reward: np.ndarray  # (S, A) float32
    terminated: np.ndarray  # (S, A) bool: the move enters the goal
    blocked: np.ndarray  # (S, A) bool: the move is refused (wall or border)
    collected: np.ndarray  # (S, A) bool: the move collects a piece
    position: np.ndarray  # (S, 2) int64: (row, col) of each state
    mask: np.ndarray  # (S,) int64: collected-set bit mask (with a capacity: base-3 code)
    carrying: np.ndarray  # (S,) int64: number of pieces the robot holds in each state
    cell_index: np.ndarray  # (M, N) int64: free-cell index of each cell, -1 on walls
    collect: str = "step"  # the collect mode the table was compiled under
    capacity: int | None = None  # the robot capacity it was compiled under
    gathered: np.ndarray | None = None  # (S,) int64: pieces out of the world (held or handed over)

    @property
    def n_actions(self) -> int:
        return self.next_state.shape[1]

    @property
    def n_states(self) -> int:
        return self.next_state.shape[0]

    @property
    def n_codes(self) -> int:
        """Piece states per cell: ``2**P`` (``3**P`` with a capacity)."""
        return _base(self.capacity) ** self.layout.n_pieces

    def state_index(self, row: int, col: int, mask: int = 0) -> int:
        """The index of the state with the robot at (row, col) and collected set ``mask``
        (with a capacity, the base-3 code of the pieces' states)."""
        return int(self.cell_index[row, col]) * self.n_codes + mask

    @property
    def start(self) -> int:
        """The state index of robot 0's start with nothing collected."""
        return self.state_index(*self.layout.starts[0])

    def states(self) -> State:
        """All S states as a batch of one-robot worlds, in index order."""
        return _single_robot_states(self.position, self.mask, self.layout.n_pieces, self.capacity)

    def reachable(self) -> np.ndarray:
        """(R,) int64, ascending: the states the robot can reach from :attr:`start`; a move
        into the goal ends the episode, so the states after it are not reached through it."""
        seen = np.zeros(self.n_states, dtype=bool)
        seen[self.start] = True
        frontier = np.array([self.start])
        while len(frontier):
            going_on = ~self.terminated[frontier]
            nxt = np.unique(self.next_state[frontier][going_on])
            frontier = nxt[~seen[nxt]]
            seen[frontier] = True
        return np.flatnonzero(seen)

    def states_at(self, index: np.ndarray) -> State:
        """The states with indices ``index`` (B,) as a batch of one-robot worlds."""
        return _single_robot_states(
            self.position[index], self.mask[index], self.layout.n_pieces, self.capacity
        )


def _digits(mask: np.ndarray, n_pieces: int, capacity: int | None) -> np.ndarray:
    """(S, P) int64: each piece's state in each state's mask or code (0 in the world, 1
    held, 2 delivered)."""
    base = _base(capacity)
    return (mask[:, None] // base ** np.arange(n_pieces)[None, :]) % base


def load_codes(n_pieces: int, loads: int) -> np.ndarray:
    """(loads, 2^P) int64: the base-3 piece code (a table compiled with a capacity) of "the
    robot holds ``c`` pieces and the pieces of the set ``A`` lie in the world": the pieces of
    ``A`` in the world (digit 0), the ``c`` lowest of the others held (1), the rest delivered
    (2); -1 where fewer than ``c`` pieces lie outside ``A``. Which pieces are held does not
    change what the robot can still earn, so one code stands for all of them (the team
    solvers' lone values, :mod:`warehouse.fleet_solver`, :mod:`warehouse.fleet_ceiling`)."""
    sets = np.arange(1 << n_pieces, dtype=np.int64)
    outside = ((sets[:, None] >> np.arange(n_pieces)) & 1) == 0  # (2^P, P)
    rank = np.cumsum(outside, axis=1)  # the i-th piece outside A is the rank-th (1-based)
    weights = 3 ** np.arange(n_pieces, dtype=np.int64)
    codes = np.full((loads, len(sets)), -1, dtype=np.int64)
    for held in range(loads):
        digits = np.where(outside, np.where(rank <= held, 1, 2), 0)
        feasible = outside.sum(axis=1) >= held
        codes[held] = np.where(feasible, (digits * weights).sum(axis=1), -1)
    return codes


def _single_robot_states(
    position: np.ndarray, mask: np.ndarray, n_pieces: int, capacity: int | None = None
) -> State:
    digits = _digits(mask, n_pieces, capacity)
    size = len(mask)
    return State(
        positions=position[:, None, :].copy(),
        owner=np.select([digits == 1, digits == 2], [0, DELIVERED], -1).astype(np.int64),
        active=np.ones((size, 1), dtype=bool),
        steps=np.zeros(size, dtype=np.int64),
    )


def _readonly(**arrays: np.ndarray) -> dict[str, np.ndarray]:
    for array in arrays.values():
        array.setflags(write=False)
    return arrays


@lru_cache(maxsize=32)
def compile_transitions(
    layout: Layout,
    rewards: Rewards = Rewards(),
    max_states: int = MAX_TABLE_STATES,
    collect: str = "step",
    capacity: int | None = None,
) -> Transitions:
    """Tabulate :func:`rules.step` for every single-robot state and action (the four moves,
    and COLLECT under ``collect="action"``), under the robot ``capacity`` (None: unlimited).

    Raises :class:`StateSpaceTooLarge` when the layout has more than ``max_states`` states.
    """
    size = n_states(layout, capacity)
    if size > max_states:
        kinds = "2^pieces" if capacity is None else "3^pieces"
        raise StateSpaceTooLarge(
            f"map {layout.name!r} has {size:,} single-robot states (free cells x {kinds}), "
            f"more than the {max_states:,} allowed"
        )
    base, n_pieces = _base(capacity), layout.n_pieces
    n_masks = base**n_pieces
    free = np.argwhere(~layout.walls)  # (F, 2), row-major
    cell_index = np.full(layout.shape, -1, dtype=np.int64)
    cell_index[free[:, 0], free[:, 1]] = np.arange(len(free))
    position = np.repeat(free, n_masks, axis=0).astype(np.int64)
    mask = np.tile(np.arange(n_masks, dtype=np.int64), len(free))
    digits = _digits(np.arange(n_masks, dtype=np.int64), n_pieces, capacity)
    carrying = (digits == 1).sum(axis=1)[mask]
    gathered = (digits != 0).sum(axis=1)[mask]
    batch = _single_robot_states(position, mask, n_pieces, capacity)
    columns: dict[str, list[np.ndarray]] = {k: [] for k in ("next", "rew", "term", "blk", "col")}
    weights = base ** np.arange(n_pieces, dtype=np.int64)
    for action in range(n_actions(collect)):
        after, out = rules.step(
            layout, batch, np.full((size, 1), action), rewards, None, collect, capacity
        )
        new_pos = after.positions[:, 0]
        state_of = np.select([after.owner == 0, after.owner == DELIVERED], [1, 2], 0)
        new_mask = (state_of * weights).sum(axis=1)
        columns["next"].append(cell_index[new_pos[:, 0], new_pos[:, 1]] * n_masks + new_mask)
        columns["rew"].append(out.reward[:, 0])
        columns["term"].append(out.terminated[:, 0])
        columns["blk"].append(out.blocked[:, 0])
        columns["col"].append(out.collected[:, 0])
    stack = {k: np.stack(v, axis=1) for k, v in columns.items()}
    return Transitions(
        layout=layout,
        rewards=rewards,
        collect=collect,
        capacity=capacity,
        **_readonly(
            next_state=stack["next"].astype(np.int64),
            reward=stack["rew"].astype(np.float32),
            terminated=stack["term"],
            blocked=stack["blk"],
            collected=stack["col"],
            position=position,
            mask=mask,
            carrying=carrying,
            cell_index=cell_index,
            gathered=gathered,
        ),
    )


@lru_cache(maxsize=32)
def compile_observations(layout: Layout, config: ObservationConfig) -> np.ndarray:
    """(S, D) float32, read-only: the observation of every single-robot state."""
    table = compile_transitions(layout)
    obs = rules.observe(layout, table.states(), config)[:, 0, :]
    obs.setflags(write=False)
    return obs
