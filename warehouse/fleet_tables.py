"""Fleets at PettingZoo speed: one world of several robots, stepped with Python scalars over
lookups compiled from :mod:`warehouse.rules`.

``rules.step`` on a batch of one costs tens of microseconds in numpy calls; a PettingZoo step
of a fleet needs a few. :class:`FleetStepper` keeps one world as Python lists and takes each
rule from ``rules`` itself, compiled once or memoised on first use:

- the own move (target cell, wall and border bump): ``rules._geometry``'s arrays as lists;
- robot-robot blocking: ``rules._block`` depends only on which cells are equal, so it is
  called once per *pattern* (cells relabelled in order of appearance) and remembered;
- the reward: ``rules._reward`` tabulated over its discrete inputs (pieces carried, reached,
  bumped, blocked by a robot, collected);
- each robot's observation: ``rules.observe`` on the current world, remembered under what it
  depends on (the robot's cell, the pieces in the world, the robot's own pieces, the window
  slots of the other robots on the grid, each slot from ``rules._robots_layer``).

What remains in Python is bookkeeping: a piece is taken by the robot that moves onto it while
it lies in the world, a robot that moves into the goal finishes, the step count against the
limit. ``tests/world/test_fleet_tables.py`` checks every transition and observation against
``rules.step`` and ``rules.observe`` on random fleet maps.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from . import rules
from .stepper import IDLE, Stepper, robot_info
from .types import N_ACTIONS, Layout, ObservationConfig, Rewards, State, StepOutcome

#: Memoised observations and blocking patterns kept before a table starts afresh.
MAX_MEMO = 1 << 18


class FleetTables:
    """The lookups of one (layout, rewards, observation settings), shared by every stepper."""

    def __init__(self, layout: Layout, rewards: Rewards, config: ObservationConfig) -> None:
        if config.trail:
            raise ValueError("the fleet lookups show no trail layer; step the rules")
        geo = rules._geometry(layout)
        self.layout, self.config, self.rewards = layout, config, rewards
        self.width = layout.width
        #: cell * N_ACTIONS + action -> target cell id (the same cell when the move bumps)
        self.target: list[int] = geo.target[:, :N_ACTIONS].ravel().tolist()
        #: cell * N_ACTIONS + action -> the move hits a wall or the border
        self.bump: list[bool] = geo.bump[:, :N_ACTIONS].ravel().tolist()
        self.piece_at: list[int] = geo.piece_at.tolist()
        self.goal = int(geo.goal)
        self.rc = [tuple(rc) for rc in geo.rc.tolist()]
        #: cell -> (row, col) as an int64 array (copied into the infos)
        self.positions = [np.array(rc, dtype=np.int64) for rc in self.rc]
        self.n_pieces = layout.n_pieces
        #: Eq. 3.1 of one active robot's step, at
        #: (((carrying * 2 + reached) * 2 + bumped) * 2 + robot_blocked) * 2 + collected
        self.reward = _reward_table(rewards, layout.n_pieces)
        self._block_memo: dict[tuple, tuple[bool, ...]] = {}
        self._slot_memo: dict[int, int] = {}
        self._obs_memo: dict[tuple, np.ndarray] = {}

    def blocked(
        self, here: list[int], target: list[int], moving: list[bool], active: list[bool]
    ) -> tuple[bool, ...]:
        """Which robots another robot blocks this step: ``rules._block`` on the pattern of
        equal cells (it compares cells and nothing else), remembered per pattern."""
        labels: dict[int, int] = {}
        label = labels.setdefault
        key = []
        push = key.append
        for i in range(len(active)):
            if active[i]:
                push(label(here[i], len(labels)))
                push(label(target[i], len(labels)))
                push(moving[i])
            else:
                push(-1)
        pattern = tuple(key)
        found = self._block_memo.get(pattern)
        if found is None:
            found = self._compile_block(pattern, len(active))
        return found

    def _compile_block(self, pattern: tuple, n: int) -> tuple[bool, ...]:
        here, there = np.full((1, n), -1, np.int64), np.full((1, n), -2, np.int64)
        moving, active = np.zeros((1, n), bool), np.zeros((1, n), bool)
        items = iter(pattern)
        for i in range(n):
            first = next(items)
            if first == -1:
                here[0, i], there[0, i] = -3 - 2 * i, -4 - 2 * i  # off the grid: unique
                continue
            here[0, i], there[0, i], moving[0, i], active[0, i] = (
                first,
                next(items),
                next(items),
                True,
            )
        found = tuple(rules._block(here, there, moving, active)[0].tolist())
        if len(self._block_memo) >= MAX_MEMO:
            self._block_memo.clear()
        self._block_memo[pattern] = found
        return found

    def slot(self, cell: int, other: int) -> int:
        """Where a robot on ``other`` shows in the robots layer of a robot on ``cell``; -1
        outside the window (``rules._robots_layer``)."""
        key = cell * len(self.rc) + other
        found = self._slot_memo.get(key)
        if found is None:
            pos = np.array([[self.rc[cell], self.rc[other]]], dtype=np.int64)
            layer = rules._robots_layer(pos, np.ones((1, 2), bool), self.config.vision)[0, 0]
            hits = np.flatnonzero(layer)
            found = int(hits[0]) if len(hits) else -1
            self._slot_memo[key] = found
        return found


@lru_cache(maxsize=32)
def fleet_tables(layout: Layout, rewards: Rewards, config: ObservationConfig) -> FleetTables:
    """The :class:`FleetTables` of these settings, built once per process."""
    return FleetTables(layout, rewards, config)


def _reward_table(rewards: Rewards, n_pieces: int) -> list[float]:
    """``rules._reward`` for one active robot over every (carrying, reached, bumped,
    robot-blocked, collected), flattened in that order."""
    grid = np.array(np.meshgrid(*(range(n_pieces + 1), *[range(2)] * 4), indexing="ij"))
    carrying, reached, bumped, blocked, got = grid.reshape(5, -1)
    owner = np.where(np.arange(n_pieces)[None, :] < carrying[:, None], 0, -1)
    column = [flag.astype(bool)[:, None] for flag in (reached, bumped, blocked, got)]
    active = np.ones((len(carrying), 1), bool)
    return rules._reward(rewards, owner, active, *column).ravel().tolist()


class FleetStepper(Stepper):
    """One fleet world (B = 1) as Python scalars, stepped by :class:`FleetTables`: a
    :class:`~warehouse.stepper.Stepper` whose one-world face is the fast path and whose
    B-world face is derived from it.

    ``cells`` are flat cell ids ``row * N + col``; ``owner`` is -1 for a piece in the world,
    else the robot holding it; ``taken`` and ``mine[i]`` are bit masks of the pieces out of
    the world and held by robot i.
    """

    batch = 1

    def __init__(self, tables: FleetTables, max_steps: int | None = None) -> None:
        self.tables, self.max_steps = tables, max_steps
        self.n = self.n_robots = tables.layout.n_robots
        self.set_state(rules.initial_state(tables.layout))

    def reset(self, worlds=None, layout_id=None) -> None:
        self.set_state(rules.initial_state(self.tables.layout))

    def step(self, actions, draws=None) -> StepOutcome:
        rows = [row or IDLE for row in self.step_one(np.asarray(actions).reshape(-1).tolist())]
        columns = [np.array([[row[k] for row in rows]]) for k in range(5)]
        reward, terminated, truncated, blocked, bumped = columns
        return StepOutcome(
            reward.astype(np.float32), terminated, truncated, blocked, bumped,
            np.zeros_like(terminated),
        )  # fmt: skip

    def observe(self) -> np.ndarray:
        return np.stack(self.observe_one(list(range(self.n))))[None]

    def info_one(self, robot: int, blocked: bool, bumped: bool) -> dict[str, Any]:
        position = self.tables.positions[self.cells[robot]].copy()
        return robot_info(position, self.carrying[robot], int(blocked), int(bumped), self.steps)

    def set_state(self, state: State) -> None:
        """Take over world 0 of ``state``."""
        width = self.tables.width
        self.cells = [int(r * width + c) for r, c in state.positions[0].tolist()]
        self.active = state.active[0].tolist()
        self.owner = state.owner[0].tolist()
        self.steps = int(state.steps[0])
        self.taken = sum(1 << p for p, o in enumerate(self.owner) if o >= 0)
        self.mine = [sum(1 << p for p, o in enumerate(self.owner) if o == i) for i in range(self.n)]
        self.carrying = [bin(m).count("1") for m in self.mine]

    @property
    def state(self) -> State:
        """The world as a :class:`State` (batch of one)."""
        return State(
            positions=np.array([[self.tables.rc[c] for c in self.cells]], dtype=np.int64),
            owner=np.array([self.owner], dtype=np.int64).reshape(1, -1),
            active=np.array([self.active], dtype=bool),
            steps=np.array([self.steps], dtype=np.int64),
        )

    def step_one(self, actions: list[int], draws=None) -> list:
        """Advance one step (:meth:`Stepper.step_one`); ``actions`` (n,) ints, ignored for
        inactive robots; a robot still active when the step count reaches ``max_steps`` is
        truncated. The PettingZoo env's fleet hot path, in Python scalars: the B-world
        :meth:`step` is derived from it, and :func:`robot_info`'s dict is written out (its
        keys checked in tests/world/test_stepper.py)."""
        t = self.tables
        n, cells, active, owner, mine = self.n, self.cells, self.active, self.owner, self.mine
        target_of, bump_of = t.target, t.bump
        targets, bumps, moving = [0] * n, [False] * n, [False] * n
        robots = []  # the robots on the grid before the step
        for i in range(n):
            if active[i]:
                robots.append(i)
                k = cells[i] * N_ACTIONS + actions[i]
                targets[i] = target_of[k]
                moving[i] = not bump_of[k]
                bumps[i] = not moving[i]
        by_robot = t.blocked(cells, targets, moving, active)
        self.steps = steps = self.steps + 1
        out_of_time = steps >= self._limit  # rules.step_limit's threshold
        piece_at, goal, reward_table, carrying = t.piece_at, t.goal, t.reward, self.carrying
        rows = []
        for i in robots:
            bumped, blocked = bumps[i], by_robot[i]
            got = reached = False
            if moving[i] and not blocked:
                cell = cells[i] = targets[i]
                piece = piece_at[cell]
                if piece >= 0 and owner[piece] < 0:
                    owner[piece], got = i, True
                    self.taken |= 1 << piece
                    mine[i] |= 1 << piece
                    carrying[i] += 1
                reached = cell == goal
            truncated = out_of_time and not reached
            # reward_table is indexed (carrying, reached, bumped, blocked, collected)
            reward = reward_table[
                (((carrying[i] * 2 + reached) * 2 + bumped) * 2 + blocked) * 2 + got
            ]
            if reached or truncated:
                active[i] = False
            rows.append((reward, reached, truncated, bumped or blocked, bumped))
        positions = t.positions
        results: list = [None] * n
        for i, row, observation in zip(robots, rows, self.observe_one(robots)):
            reward, terminated, truncated, blocked, bumped = row
            info = {
                "position": positions[cells[i]].copy(),
                "carrying": carrying[i],
                "blocked": 1 if blocked else 0,
                "bumped": 1 if bumped else 0,
                "steps": steps,
            }
            results[i] = (reward, terminated, truncated, blocked, bumped, observation, info)
        return results

    def observe_one(self, robots: list[int]) -> list[np.ndarray]:
        """Fresh (D,) float32 observations of ``robots``, as ``rules.observe`` gives them."""
        t, cells, active, n = self.tables, self.cells, self.active, self.n
        taken, mine, slot = self.taken, self.mine, t.slot
        vision = t.config.vision and n > 1
        memo, slots, n_cells = t._obs_memo, t._slot_memo, len(t.rc)
        rows, keys, missing = [], [], False
        for i in robots:
            cell = cells[i]
            window = 0
            if vision:
                for j in range(n):
                    if j != i and active[j]:
                        where = slots.get(cell * n_cells + cells[j])  # t.slot's memo, inline
                        if where is None:
                            where = slot(cell, cells[j])
                        if where >= 0:
                            window |= 1 << where
            key = (cell, taken, mine[i], window)
            keys.append(key)
            row = memo.get(key)
            if row is None:
                missing = True
            else:
                row = row.copy()
            rows.append(row)
        if missing:
            every = rules.observe(t.layout, self.state, t.config)[0]
            if len(memo) >= MAX_MEMO:
                memo.clear()
            for k, i in enumerate(robots):
                if rows[k] is None:
                    memo[keys[k]] = every[i].copy()
                    rows[k] = every[i].copy()
        return rows
