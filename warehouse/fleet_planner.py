"""A fleet's plan from prioritised planning: a real joint plan, so a lower bound on the optimum.

Where the exact team search (:mod:`warehouse.fleet_solver`) cannot finish, the team optimum
lies between the return of a plan and a proven upper bound. This module finds the plan in the
way warehouse planners coordinate fleets (Silver's cooperative A*, Erdmann and Lozano-Perez's
prioritised planning):

1. **Who fetches what.** Each robot's *tour cost*: the fewest steps from its start through a
   set of pieces to the goal (breadth-first distances between the start, the pieces and the
   goal, which a robot may not pass before its last piece, then the best visiting order by a
   subset recursion). The pieces are split among the robots to minimise the summed tour cost,
   under the default rewards the split the collision-free relaxation takes (the fleet
   solver's bound ``U``).
2. **One robot at a time.** In a priority order, each robot finds its cheapest path in space
   and time (A* over ``(cell, pieces still to fetch, step)``, its tour cost as the heuristic)
   that keeps out of a *reservation table* of the robots planned before it: a cell at a step
   another robot holds it, and a swap with another robot's move of the same step. Following a
   robot into the cell it leaves is allowed, as the rules allow it (docs/RULES.md section
   6.2). A robot cannot stand still on an open cell (the four moves are its only actions): it
   waits by stepping away and back, or by bumping a wall (``energy + bump``). Pieces another
   robot's path already crosses are struck from a robot's list (they are delivered anyway).
3. **Several orders.** Longest tour first, shortest first, then seeded random orders; each
   joint plan is replayed through :func:`warehouse.rules.step`, and the best replayed return
   of a plan that brings every robot home is kept. The return printed is always the replay's.

The plan is not proven optimal: its return is a lower bound on the team optimum, the bound
of the fleet solver an upper one. It needs the goal reachable from every start and, to be
worth anything, rewards under which every piece is worth fetching; it supports both collect
rules (under ``collect="action"`` a robot stays one step on a piece's cell to collect it) and
no robot capacity.
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from itertools import permutations

import numpy as np

from . import rules
from .types import Layout, Rewards

#: Priority orders tried after the two sorted ones (seeded random permutations).
PLANNER_ORDERS = 48
#: Steps a robot's path may take beyond the last step the reservations cover, per free cell.
_SLACK_PER_CELL = 2
_MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))  # Action.UP, DOWN, LEFT, RIGHT


@dataclass(frozen=True)
class PlannedFleet:
    """A joint plan from prioritised planning, as replayed through the rules."""

    actions: tuple[tuple[int, ...], ...]
    """One joint action per step (0 for robots that have left)."""
    returns: tuple[float, ...]
    """Each robot's return in the replay, robot 0 first."""
    robot_steps: tuple[int, ...]
    """The step on which each robot reached the goal."""
    pieces: int
    """Pieces delivered."""
    order: tuple[int, ...]
    """The priority order that found it (robot indices, first planned first)."""
    tour_cost: int
    """The summed tour cost of the split: the steps of the collision-free relaxation."""

    @property
    def total_return(self) -> float:
        return float(sum(self.returns))


class _Grid:
    """The free cells of a layout, their moves and the distances between the key cells."""

    def __init__(self, layout: Layout) -> None:
        walls = layout.walls
        self.height, self.width = walls.shape
        self.goal = self.cell(layout.goal)
        # move[c, a]: the cell action a leads to from cell c (c itself when it bumps)
        cells = self.height * self.width
        self.move = np.tile(np.arange(cells)[:, None], (1, 4))
        for c in range(cells):
            r, q = divmod(c, self.width)
            for a, (dr, dq) in enumerate(_MOVES):
                rr, qq = r + dr, q + dq
                if 0 <= rr < self.height and 0 <= qq < self.width and not walls[rr, qq]:
                    self.move[c, a] = rr * self.width + qq
        self.free = ~walls.reshape(-1)

    def cell(self, rc) -> int:
        return int(rc[0]) * self.width + int(rc[1])

    def distances(self, source: int) -> np.ndarray:
        """Fewest steps from ``source`` to every cell without passing the goal (the goal
        itself is reached but not left); a large number where unreachable."""
        far = np.full(self.height * self.width, 1 << 30, dtype=np.int64)
        far[source] = 0
        queue = deque([source])
        while queue:
            c = queue.popleft()
            if c == self.goal and c != source:
                continue
            for nxt in self.move[c]:
                if far[nxt] > far[c] + 1:
                    far[nxt] = far[c] + 1
                    queue.append(int(nxt))
        return far


class _Tours:
    """Tour costs through piece sets: ``finish[S][j]``, the fewest steps from piece ``j``
    through the set ``S`` to the goal, for every ``S`` and ``j`` (``collect`` adds the
    collecting steps)."""

    def __init__(self, grid: _Grid, pieces: list[int], stay: int) -> None:
        self.grid, self.pieces, self.stay = grid, pieces, stay
        self.p = len(pieces)
        cells = grid.height * grid.width
        self.from_piece = np.array([grid.distances(c) for c in pieces]).reshape(self.p, cells)
        to_goal = self.from_piece[:, grid.goal] if self.p else np.zeros(0, np.int64)
        between = self.from_piece[:, pieces] if self.p else np.zeros((0, 0), np.int64)
        big = 1 << 30
        finish = np.full((1 << self.p, max(self.p, 1)), big, dtype=np.int64)
        for s in range(1 << self.p):
            for j in range(self.p):
                if s >> j & 1:
                    continue
                if s == 0:
                    finish[s, j] = to_goal[j] + stay
                    continue
                best = big
                for k in range(self.p):
                    if s >> k & 1:
                        best = min(best, stay + between[j, k] + finish[s ^ (1 << k), k])
                finish[s, j] = best
        self.finish = finish
        self._from_cell: dict[int, np.ndarray] = {}

    def from_cell(self, cell: int) -> np.ndarray:
        """(2^P,) the fewest steps from ``cell`` through each piece set to the goal."""
        if cell not in self._from_cell:
            d_goal = int(self.grid.distances(cell)[self.grid.goal])
            d_pieces = self.from_piece[:, cell]  # distances are symmetric off the goal
            out = np.full(1 << self.p, 1 << 30, dtype=np.int64)
            out[0] = d_goal if cell != self.grid.goal else 0
            for s in range(1, 1 << self.p):
                best = 1 << 30
                for k in range(self.p):
                    if s >> k & 1:
                        best = min(best, d_pieces[k] + self.finish[s ^ (1 << k), k])
                out[s] = best
            self._from_cell[cell] = out
        return self._from_cell[cell]


def best_assignment(costs: np.ndarray) -> tuple[int, list[int]]:
    """The split of all pieces among robots with the least summed cost: ``costs`` (n, 2^P),
    robot ``i``'s cost for the set ``S``; returns the total and each robot's set."""
    n, size = costs.shape
    full = size - 1
    acc = costs[0].astype(np.int64)
    choice = []
    for i in range(1, n):
        new = np.full(size, 1 << 40, dtype=np.int64)
        pick = np.zeros(size, dtype=np.int64)
        for a in range(size):
            s = a
            while True:
                value = acc[a ^ s] + costs[i, s]
                if value < new[a]:
                    new[a], pick[a] = value, s
                if s == 0:
                    break
                s = (s - 1) & a
        acc = new
        choice.append(pick)
    sets = [0] * n
    rest = full
    for i in range(n - 1, 0, -1):
        sets[i] = int(choice[i - 1][rest])
        rest ^= sets[i]
    sets[0] = rest
    return int(acc[full]), sets


def plan_fleet(
    layout: Layout,
    rewards: Rewards = Rewards(),
    collect: str = "step",
    orders: int = PLANNER_ORDERS,
    seed: int = 0,
) -> PlannedFleet | None:
    """The best joint plan prioritised planning finds (see the module docstring), or None
    when no order it tried brings every robot home. ``orders``: the random priority orders
    tried after the two sorted ones (every order for up to four robots); ``seed`` draws them."""
    best: PlannedFleet | None = None
    for order, paths, total in candidate_plans(layout, rewards, collect, orders, seed):
        found = _replay(layout, rewards, collect, paths, order, total)
        if found is not None and (best is None or found.total_return > best.total_return):
            best = found
    return best


def candidate_plans(
    layout: Layout,
    rewards: Rewards = Rewards(),
    collect: str = "step",
    orders: int = PLANNER_ORDERS,
    seed: int = 0,
) -> Iterator[tuple[tuple[int, ...], dict[int, list[int]], int]]:
    """Each priority order's plan: ``(order, robot -> its actions, the split's tour cost)``
    for the orders in which every robot found a path (not yet replayed)."""
    grid = _Grid(layout)
    stay = 1 if collect == "action" else 0
    pieces = [grid.cell(rc) for rc in layout.pieces]
    tours = _Tours(grid, pieces, stay)
    starts = [grid.cell(rc) for rc in layout.starts]
    costs = np.array([tours.from_cell(c) for c in starts])
    if (costs[:, -1] >= 1 << 30).all() or (costs[:, 0] >= 1 << 30).any():
        return  # some robot cannot reach the goal, or no robot can fetch the pieces
    total, sets = best_assignment(costs)
    lone = [int(costs[i, sets[i]]) for i in range(len(starts))]
    tried = [tuple(np.argsort(lone)[::-1].tolist()), tuple(np.argsort(lone).tolist())]
    rng = np.random.default_rng(seed)
    n = len(starts)
    if n <= 4:
        tried += [p for p in permutations(range(n)) if p not in tried]
    else:
        tried += [tuple(rng.permutation(n).tolist()) for _ in range(orders)]
    for order in dict.fromkeys(tried):
        paths = _plan_in_order(grid, tours, rewards, starts, sets, list(order), stay)
        if paths is not None:
            yield order, paths, total


def _plan_in_order(grid, tours, rewards, starts, sets, order, stay):
    """Each robot's actions, planned in ``order`` against the robots before it; None when a
    robot finds no path."""
    held: dict[tuple[int, int], int] = {}  # (cell, step) -> robot
    moves: set[tuple[int, int, int]] = set()  # (from, to, step of arrival)
    crossed: set[int] = set()  # cells the planned robots' paths pass
    horizon = 0
    paths: dict[int, list[int]] = {}
    wait_cost = -(rewards.energy + rewards.bump)
    step_cost = -rewards.energy
    for i in order:
        wanted = 0
        for k, cell in enumerate(tours.pieces):
            if sets[i] >> k & 1 and cell not in crossed:
                wanted |= 1 << k
        limit = horizon + _SLACK_PER_CELL * int(grid.free.sum()) + 1
        found = _space_time_astar(
            grid, tours, starts[i], wanted, held, moves, limit, step_cost, wait_cost, stay
        )
        if found is None:
            return None
        cells, actions = found
        for t, c in enumerate(cells):
            held[(c, t)] = i
            if t:
                moves.add((cells[t - 1], c, t))
        crossed.update(cells)
        horizon = max(horizon, len(cells))
        paths[i] = actions
    return paths


def _space_time_astar(grid, tours, start, wanted, held, moves, limit, step_cost, wait_cost, stay):
    """The cheapest ``(cells by step, actions)`` from ``start`` that fetches the pieces of
    ``wanted`` and ends on the goal, out of the reservations; None if there is none within
    ``limit`` steps."""
    index = {cell: k for k, cell in enumerate(tours.pieces)}
    goal = grid.goal
    step_cost = max(step_cost, 0.0)
    heuristic = tours.from_cell

    def h(cell: int, left: int) -> float:
        return step_cost * float(heuristic(cell)[left])

    begin = (start, wanted, 0)
    frontier = [(h(start, wanted), 0, 0.0, begin)]
    parent: dict[tuple[int, int, int], tuple[tuple[int, int, int], int] | None] = {begin: None}
    cost = {begin: 0.0}
    counter = 0
    while frontier:
        _, _, g, state = heapq.heappop(frontier)
        if g > cost[state]:
            continue
        cell, left, t = state
        if cell == goal and t > 0:
            return _unwind(parent, state)
        if t >= limit:
            continue
        options = [(a, int(grid.move[cell, a])) for a in range(4)]
        if stay and cell in index and left >> index[cell] & 1:
            options.append((4, cell))
        for action, nxt in options:
            if (nxt, t + 1) in held or (nxt, cell, t + 1) in moves:
                continue
            new_left = left
            if action == 4:
                new_left = left & ~(1 << index[cell])
            elif not stay and nxt in index:
                new_left = left & ~(1 << index[nxt])
            if nxt == goal and new_left:
                continue  # the goal ends a robot's episode: only with its pieces
            bumped = nxt == cell and action != 4
            child = (nxt, new_left, t + 1)
            g2 = g + (wait_cost if bumped else step_cost)
            if g2 < cost.get(child, float("inf")):
                cost[child] = g2
                parent[child] = (state, action)
                counter += 1
                heapq.heappush(frontier, (g2 + h(nxt, new_left), counter, g2, child))
    return None


def _unwind(parent, state):
    cells, actions = [state[0]], []
    while parent[state] is not None:
        state, action = parent[state]
        cells.append(state[0])
        actions.append(action)
    return cells[::-1], actions[::-1]


def _replay(layout, rewards, collect, paths, order, tour_cost) -> PlannedFleet | None:
    """The joint plan of ``paths`` replayed through the rules; None unless every robot ends
    on the goal."""
    n = layout.n_robots
    length = max(len(p) for p in paths.values())
    joint = np.zeros((length, n), dtype=np.int64)
    for i, actions in paths.items():
        joint[: len(actions), i] = actions
    state = rules.initial_state(layout)
    totals = np.zeros(n)
    finish = np.zeros(n, dtype=np.int64)
    used = 0
    for t in range(length):
        if not state.active[0].any():
            break
        state, out = rules.step(layout, state, joint[t][None], rewards, None, collect)
        totals += out.reward[0]
        finish[out.terminated[0]] = t + 1
        used = t + 1
    if state.active.any():
        return None
    plan = tuple(tuple(int(a) if finish[i] > t else 0 for i, a in enumerate(joint[t]))
                 for t in range(used))  # fmt: skip
    return PlannedFleet(
        actions=plan,
        returns=tuple(float(r) for r in totals),
        robot_steps=tuple(int(s) for s in finish),
        pieces=int((state.owner[0] != -1).sum()),
        order=tuple(int(i) for i in order),
        tour_cost=tour_cost,
    )


__all__ = ["PLANNER_ORDERS", "PlannedFleet", "best_assignment", "candidate_plans", "plan_fleet"]
