"""The team optimum of a fleet (docs/RULES.md section 6.4): an exact search over joint states.

A joint state is the set of cells of the robots still on the grid and the set of pieces
collected so far. Robots are interchangeable (the rules resolve moves order-independently
and pay every robot alike), so the robots' cells are kept sorted: one state stands for every
numbering of the same robots. Which robot carries which piece is not kept either: a plan
counts here only when every robot reaches the goal, and then every collected piece is
delivered, whoever carries it. The search books a piece's delivery at its collection and
is otherwise paid exactly what :func:`warehouse.rules.step` pays.

With a robot capacity (docs/RULES.md section 10.5) a robot's slot holds its cell and the
number of pieces it carries (``cell * loads + held``), since a loaded robot at the goal hands
over and goes on while pieces are left; which pieces it carries still does not matter, and a
plan still counts only when every robot has left, so every collected piece was handed over.

The dynamics are the env's: every expansion calls :func:`warehouse.rules.step` on a batch
of joint states times joint actions (all of a search round at once). Collected pieces are
handed to a robot index the batch does not have, so the rules treat them as collected and
pay their delivery to no one; the rules' piece, energy, bump and robot-block terms are
used as they come.

Why the search is exact
-----------------------
It is an A* search that maximises the team return, with ties going to the shorter makespan.
``g`` is the return so far; ``U(s)`` bounds from above what any continuation from ``s`` can
still earn: the best way to share the remaining pieces among the robots on the grid, each
robot earning what it could earn alone on the map with its share (the exact single-robot
values over the tables of :mod:`warehouse.tables`, pieces outside its share counted as
gone). ``U`` is *consistent*: one joint step pays at most ``U(s) - U(s')``, because each
robot's own move, bump or refusal is a move a lone robot could make (a refusal keeps it in
place at ``energy + robot_block <= 0``, which never raises a value) and the pieces it
collects join its share. ``U`` is 0 once every robot has left. States are taken in order of
``(g + U, steps)`` -- highest bound first, then fewest steps -- all states of the best key
at once; every step adds one to ``steps`` so every key taken is final, as in Dijkstra. The
first finished state taken is therefore a best plan, and among the best ones a plan of the
fewest steps. Rewards must make every step cost something or nothing (``energy <= 0``,
``energy + bump <= 0``, ``energy + robot_block <= 0``); with integer rewards the keys are
compared exactly, otherwise up to rounding at 1e-9.

When the search would hold more than ``max_states`` joint states it stops. The highest key
still open is then a proven upper bound on the team return (every unexplored plan passes
an open state, and keys only fall along a plan), and a beam search over the same rules
(the ``beam_width`` best states by ``g + U`` at each step) supplies a plan, and so does
prioritised planning (:mod:`warehouse.fleet_planner`); the better one is kept. The solution
then says ``exact=False`` and gives the interval: ``lower``, the plan's return, and ``upper``,
the bound.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache
from itertools import product
from math import comb

import numpy as np

from . import rules
from .fleet_planner import plan_fleet
from .tables import StateSpaceTooLarge, compile_transitions
from .types import DELIVERED, Layout, Rewards, State, check_capacity
from .values import SolverError, best_split, best_values, by_held_pieces

#: Joint states the exact fleet search may hold before it settles for a plan and a bound.
MAX_FLEET_STATES = 1 << 20
#: States per step kept by the beam search that finds a plan when the exact search stops
#: (fewer for large fleets: at most ``BEAM_WORLDS`` joint moves per step).
BEAM_WIDTH = 512
BEAM_WORLDS = 1 << 18
#: The most robots the fleet solver takes: past ``MAX_BEAM_ROBOTS`` its plan is prioritised
#: planning's alone (:mod:`warehouse.fleet_planner`), with the bound ``U`` of the start.
MAX_FLEET_ROBOTS = 16
#: The most robots the greedy beam is tried for (2**n joint moves per state).
MAX_BEAM_ROBOTS = 8
#: The most robots the exact search is tried for; a larger fleet gets a plan and a bound at
#: once: the bound ``U`` of the start (lone robots sharing the pieces, collisions ignored) and
#: a beam search in which each robot tries only its ``GREEDY_ACTIONS`` best lone moves.
MAX_EXACT_ROBOTS = 6
GREEDY_ACTIONS = 2
#: States per step of that greedy beam (``fleet_8``: a plan of 1,482 against the bound 1,502
#: in about 3 s here; the full beam of width 4 finds 1,500 in 200 s, and prioritised planning,
#: tried beside it, 1,500 in under 1 s: :mod:`warehouse.fleet_planner`).
GREEDY_BEAM_WIDTH = 8
#: The bound's table of robot pairs: at most this many entries (free cells^2 x 2^pieces) and
#: this much work to build (free cells^2 x 3^pieces).
MAX_PAIR_ENTRIES = 1 << 24
MAX_PAIR_WORK = 3 * 10**8
#: Worlds per call of ``rules.step`` (memory).
_CHUNK = 1 << 18
_DIGITS = 9  # keys are compared after rounding to this many decimals


@dataclass(frozen=True)
class FleetSolution:
    """The team's best joint plan (or, with ``exact=False``, a plan and a bound)."""

    actions: tuple[tuple[int, ...], ...]
    """One joint action per step, ``(a_robot_0, ..., a_robot_{n-1})``; robots that have left
    get 0 (ignored). Replayed in the env it earns ``total_return``."""
    total_return: float
    """The team's return: the sum of every robot's Eq. 3.1 return."""
    makespan: int
    """Steps until the last robot leaves (the length of ``actions``)."""
    sum_of_steps: int
    """Steps taken by all robots together."""
    pieces: int
    """Pieces the plan delivers."""
    n_pieces: int
    """Pieces on the map."""
    returns: tuple[float, ...]
    """Each robot's return, robot 0 first."""
    robot_steps: tuple[int, ...]
    """The step on which each robot reaches the goal."""
    exact: bool
    """True when ``total_return`` is proven the team optimum."""
    bound: float
    """A proven upper bound on the team optimum; ``total_return`` when ``exact``."""
    states: int
    """Joint states the exact search held (a measure of its work)."""
    method: str = "search"
    """What found the plan: ``"search"`` (the exact search), ``"beam"`` (its beam search,
    when the exact one stops) or ``"prioritised"`` (:mod:`warehouse.fleet_planner`)."""

    @property
    def lower(self) -> float:
        """A proven lower bound on the team optimum: the return of the plan in ``actions``."""
        return self.total_return

    @property
    def upper(self) -> float:
        """A proven upper bound on the team optimum (``bound``); equal to ``lower`` when
        ``exact``."""
        return self.bound

    @property
    def gap(self) -> float:
        """``upper - lower``: how far the plan may be from the optimum (0 when exact)."""
        return self.bound - self.total_return

    @property
    def steps(self) -> int:
        """The makespan, under the name a single robot's :class:`~warehouse.Solution` uses."""
        return self.makespan

    @property
    def n_robots(self) -> int:
        return len(self.returns)

    def as_dict(self) -> dict:
        return {
            "steps": self.makespan,
            "return": self.total_return,
            "actions": [list(a) for a in self.actions],
            "makespan": self.makespan,
            "sum_of_steps": self.sum_of_steps,
            "exact": self.exact,
            "bound": self.bound,
            "lower": self.total_return,
            "upper": self.bound,
            "method": self.method,
            "pieces": self.pieces,
            "returns": list(self.returns),
        }


def check_fleet_rewards(rewards: Rewards) -> None:
    """Raise :class:`SolverError` unless every robot-step costs something or nothing."""
    for name, value in (
        ("energy", rewards.energy),
        ("energy + bump", rewards.energy + rewards.bump),
        ("energy + robot_block", rewards.energy + rewards.robot_block_cost),
    ):
        if value > 0:
            raise SolverError(
                f"rewards with {name} = {value:g} > 0 let robots earn without end; the fleet "
                "solver needs energy <= 0, energy + bump <= 0 and energy + robot_block <= 0"
            )


def solve_fleet(
    layout: Layout,
    rewards: Rewards = Rewards(),
    max_states: int = MAX_FLEET_STATES,
    beam_width: int = BEAM_WIDTH,
    collect: str = "step",
    capacity: int | None = None,
) -> FleetSolution:
    """The team optimum of every robot of ``layout`` (see the module docstring), under the
    collect mode ``collect`` (with ``"action"`` COLLECT is a fifth action: 5^n joint ones)
    and the robot ``capacity`` (None: unlimited; docs/RULES.md section 10.5). With a
    capacity the search takes at most ``MAX_EXACT_ROBOTS`` robots, and its plan when the
    exact search stops is the beam's (prioritised planning takes no capacity)."""
    check_fleet_rewards(rewards)
    capacity = check_capacity(capacity)
    if layout.n_robots > MAX_FLEET_ROBOTS:
        raise SolverError(
            f"map {layout.name!r} has {layout.n_robots} robots; the fleet solver takes at most "
            f"{MAX_FLEET_ROBOTS} (past {MAX_BEAM_ROBOTS}, prioritised planning's plan and a bound)"
        )
    if capacity is not None and layout.n_robots > MAX_EXACT_ROBOTS:
        raise SolverError(
            f"map {layout.name!r} has {layout.n_robots} robots; with a robot capacity the "
            f"fleet solver takes at most {MAX_EXACT_ROBOTS}"
        )
    return _solve_fleet(layout, rewards, int(max_states), int(beam_width), collect, capacity)


@lru_cache(maxsize=32)
def _solve_fleet(
    layout: Layout,
    rewards: Rewards,
    max_states: int,
    beam_width: int,
    collect: str,
    capacity: int | None = None,
):
    search = _FleetSearch(layout, rewards, collect, capacity)
    if layout.n_robots > MAX_EXACT_ROBOTS:  # 4^n joint moves per state: bound and plans
        bound = float(search.upper(search.start()[0], search.start()[1])[0])
        if layout.n_robots > MAX_BEAM_ROBOTS:  # 2^n greedy moves too: the planner alone
            return _best_plan(None, layout, rewards, collect, bound)
        path, value = search.beam(min(beam_width, GREEDY_BEAM_WIDTH), greedy=True)
        plan = search.solution(path, value, exact=False, bound=bound)
        return _best_plan(plan, layout, rewards, collect)
    found = search.astar(max_states)
    if found is not None:
        path, value = found
        return search.solution(path, value, exact=True, bound=value)
    bound = search.open_bound
    path, value = search.beam(max(32, min(beam_width, BEAM_WORLDS >> 2 * layout.n_robots)))
    plan = search.solution(path, value, exact=False, bound=bound)
    if capacity is not None:  # prioritised planning takes no capacity: the beam's plan
        return replace(plan, exact=plan.total_return >= bound)
    return _best_plan(plan, layout, rewards, collect)


def _best_plan(
    beam: FleetSolution | None,
    layout: Layout,
    rewards: Rewards,
    collect: str,
    bound: float | None = None,
) -> FleetSolution:
    """The better of the beam's plan and prioritised planning's
    (:func:`warehouse.fleet_planner.plan_fleet`), with the bound (the beam's, or ``bound``
    without a beam); ``exact`` where the plan meets the bound."""
    planned = plan_fleet(layout, rewards, collect)
    if beam is None and planned is None:
        raise SolverError(
            f"map {layout.name!r}: prioritised planning found no joint plan that brings every "
            f"robot home, and {layout.n_robots} robots are past the beam search "
            f"(at most {MAX_BEAM_ROBOTS})"
        )
    best = beam
    if planned is not None and (beam is None or planned.total_return > beam.total_return):
        best = FleetSolution(
            actions=planned.actions,
            total_return=planned.total_return,
            makespan=len(planned.actions),
            sum_of_steps=int(sum(planned.robot_steps)),
            pieces=planned.pieces,
            n_pieces=layout.n_pieces,
            returns=planned.returns,
            robot_steps=planned.robot_steps,
            exact=False,
            bound=beam.bound if beam is not None else float(bound),
            states=beam.states if beam is not None else 0,
            method="prioritised",
        )
    bound = max(best.bound, best.total_return)
    return replace(best, exact=best.total_return >= bound, bound=bound)


class _FleetSearch:
    """The search's states hold one code per robot slot: ``cell * loads + held``, ``held``
    the pieces the robot carries with a capacity (``loads = min(capacity, P) + 1``; without
    one ``loads = 1`` and the code is the cell), and ``gone = F * loads`` for a robot that
    has left; the codes are kept sorted."""

    def __init__(
        self, layout: Layout, rewards: Rewards, collect: str = "step", capacity: int | None = None
    ) -> None:
        self.layout, self.rewards, self.collect = layout, rewards, collect
        self.capacity = capacity
        self.n = layout.n_robots
        self.p = layout.n_pieces
        self.full = (1 << self.p) - 1
        free = np.argwhere(~layout.walls)
        self.f = len(free)  # free cells
        self.loads = 1 if capacity is None else min(capacity, self.p) + 1
        self.gone = self.f * self.loads  # the code of a robot that has left (sorts last)
        pair_entries, pair_work = self.gone**2 << self.p, self.gone**2 * 3**self.p
        if self.n >= 2 and (pair_entries > MAX_PAIR_ENTRIES or pair_work > MAX_PAIR_WORK):
            raise SolverError(
                f"map {layout.name!r} has {self.f} free cells and {self.p} pieces: the fleet "
                f"solver's bound for robot pairs would need {pair_entries:,} entries "
                f"(at most {MAX_PAIR_ENTRIES:,}) and {pair_work:,} steps of work "
                f"(at most {MAX_PAIR_WORK:,})"
            )
        try:  # free cells x piece sets, for the bound; the search is bounded by max_states
            table = compile_transitions(layout, rewards, max_states=1 << 22, collect=collect)
        except StateSpaceTooLarge as error:
            raise SolverError(f"{error}; the fleet solver does not search it") from None
        self.rc = free.astype(np.int64)
        self.cell_index = table.cell_index
        # A state's key: the rank of its sorted cells among all multisets of n cells from
        # F + 1 values (combinatorial number system: b_i = cell_i + i is strictly increasing,
        # rank = sum_i C(b_i, i + 1)), times 2^P, plus the collected set.
        self.searchable = self.n <= MAX_BEAM_ROBOTS  # the searches' keys fit in 62 bits
        if self.searchable and comb(self.gone + self.n, self.n) << self.p >= 1 << 62:
            raise SolverError(f"map {layout.name!r} is too large for the fleet solver's keys")
        self.binomial = np.array(
            [[comb(b, i + 1) for i in range(self.n)] for b in range(self.gone + self.n)]
            if self.searchable
            else np.zeros((0, self.n)),
            dtype=np.int64,
        )  # (gone + n, n): C(b, i + 1)
        self.weights = 1 << np.arange(self.p, dtype=np.int64)
        # A move that bumps leaves a robot in place: one bumping action per cell is enough.
        blocked = table.blocked[np.arange(self.f) << self.p]  # (F, A), mask 0
        first = np.argmax(blocked, axis=1)
        actions = table.n_actions
        useful = ~blocked | (np.arange(actions)[None, :] == first[:, None])
        self.useful = np.repeat(useful, self.loads, axis=0)  # (codes, A)
        self.joint = JointActions(actions)  # k robots' joint actions, made when asked
        self.table = table
        if capacity is None:  # (F, 2^P): best lone return with these pieces left
            self.alone = _alonebest_values(table)
        else:  # (F * loads, 2^P): the same, by cell and pieces held
            self.alone = _alone_values_held(layout, rewards, collect, capacity, self.loads)
        self.pairs = _pair_values(self.alone) if self.n >= 2 else None
        starts = self.cell_index[tuple(np.array(layout.starts).T)] * self.loads
        stuck = np.flatnonzero(~np.isfinite(self.alone[starts, self.full]))
        if stuck.size:
            raise SolverError(f"map {layout.name!r}: robot_{stuck[0]} cannot reach the goal")
        self.start_cells = np.sort(starts)
        self.states = 0
        self.open_bound = -np.inf

    # -- states ----------------------------------------------------------------------------

    def key(self, cells: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """(B,) int64 keys of states: sorted codes (B, n), ``gone`` for robots gone; masks
        (B,)."""
        slots = np.arange(self.n)
        rank = self.binomial[cells + slots, slots].sum(axis=1)
        return (rank << self.p) + masks

    def upper(self, cells: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """(B,) float64: ``U``, the most the robots on the grid can still earn together."""
        remaining = self.full ^ masks
        k = (cells < self.gone).sum(axis=1)
        out = np.zeros(len(masks))
        for kk in np.unique(k).tolist():
            sel = np.flatnonzero(k == kk)
            for lo in range(0, len(sel), 1 << 14):
                part = sel[lo : lo + (1 << 14)]
                out[part] = self._upper_k(cells[part, :kk], remaining[part])
        return out

    def _upper_k(self, cells: np.ndarray, remaining: np.ndarray) -> np.ndarray:
        k = cells.shape[1]
        if k == 0:
            return np.zeros(len(remaining))
        if k == 1:
            return self.alone[cells[:, 0], remaining]
        if k == 2:
            return self.pairs[cells[:, 0], cells[:, 1], remaining]
        groups = [self.pairs[cells[:, i], cells[:, i + 1]] for i in range(0, k - 1, 2)]
        if k % 2:
            groups.append(self.alone[cells[:, -1]])
        acc = groups[0]
        for group in groups[1:-1]:
            acc = best_split(acc, group)
        subsets = np.arange(1 << self.p)
        mine = remaining[:, None] & subsets[None, :]
        rest = remaining[:, None] & ~subsets[None, :]
        rows = np.arange(len(remaining))[:, None]
        return (acc[rows, rest] + groups[-1][rows, mine]).max(axis=1)

    def start(self) -> tuple[np.ndarray, np.ndarray]:
        """The start state: (1, n) sorted cells, (1,) collected set."""
        cells = np.full((1, self.n), self.gone, dtype=np.int64)
        cells[0, : len(self.start_cells)] = self.start_cells
        return cells, np.zeros(1, dtype=np.int64)

    def expand_greedy(self, cells: np.ndarray, masks: np.ndarray, top: int = GREEDY_ACTIONS):
        """As :meth:`expand`, but each robot tries only its ``top`` best moves by what a lone
        robot would earn with that move (the move's reward, delivery booked at collection, plus
        the lone value of where it leads): ``top^k`` joint actions per state, a plan and not a
        proof."""
        table, p, actions = self.table, self.p, self.table.n_actions
        k_of = (cells < self.gone).sum(axis=1)
        for k in np.unique(k_of).tolist():
            if k == 0:
                continue
            rows = np.flatnonzero(k_of == k)
            here = cells[rows, :k]  # (B, k): cells (no capacity: codes are cells)
            s = (here << p) + masks[rows, None]  # each robot's lone table state
            nxt = table.next_state[s]  # (B, k, A)
            gain = table.reward[s].astype(np.float64)
            gain -= table.terminated[s] * self.rewards.delivery * table.carrying[s][..., None]
            gain += table.collected[s] * self.rewards.delivery
            lone = self.alone[nxt >> p, self.full ^ (nxt & self.full)]
            score = gain + np.where(table.terminated[s], 0.0, lone)
            best = np.argsort(-score, axis=-1, kind="stable")[..., :top]  # (B, k, top)
            combos = np.array(list(product(range(top), repeat=k)), dtype=np.int64)  # (C, k)
            picked = np.take_along_axis(best[:, None, :, :], combos[None, :, :, None], axis=-1)[
                ..., 0
            ]  # (B, C, k)
            joint = (picked * actions ** np.arange(k - 1, -1, -1)).sum(axis=-1)  # (B, C)
            parent = np.repeat(np.arange(len(rows)), len(combos))
            flat = picked.reshape(-1, k)
            j = joint.reshape(-1)
            for lo in range(0, len(parent), _CHUNK):
                b = parent[lo : lo + _CHUNK]
                step = self._step(here[b], masks[rows[b]], flat[lo : lo + _CHUNK])
                yield (rows[b], j[lo : lo + _CHUNK], *step)

    def expand(self, cells: np.ndarray, masks: np.ndarray):
        """Every useful joint action from every state (B): yields (parent row, joint action
        index, child cells, child masks, team reward) per batch of worlds."""
        k_of = (cells < self.gone).sum(axis=1)
        for k in np.unique(k_of).tolist():
            if k == 0:
                continue
            rows = np.flatnonzero(k_of == k)
            joint = self.joint[k]
            useful = self.useful[cells[rows, :k]]  # (B, k, A)
            ok = useful[:, np.arange(k)[None, :], joint].all(axis=-1)  # (B, J)
            parent, action = np.nonzero(ok)
            for lo in range(0, len(parent), _CHUNK):
                b, j = parent[lo : lo + _CHUNK], action[lo : lo + _CHUNK]
                yield (rows[b], j, *self._step(cells[rows[b], :k], masks[rows[b]], joint[j]))

    def _step(self, codes: np.ndarray, masks: np.ndarray, actions: np.ndarray):
        size, k = codes.shape
        cells, held = np.divmod(codes, self.loads)
        collected = (masks[:, None] >> np.arange(self.p)) & 1 == 1
        rank = np.cumsum(collected, axis=1) - 1  # the i-th collected piece is held by the
        bounds = np.cumsum(held, axis=1)  # first robot whose running count passes it; robot
        owner = (rank[:, :, None] >= bounds[:, None, :]).sum(axis=2)  # k (not in the batch):
        state = State(  # delivered, or (no capacity) booked at collection: no one's delivery
            positions=self.rc[cells],
            owner=np.where(collected, owner, -1),
            active=np.ones((size, k), dtype=bool),
            steps=np.zeros(size, dtype=np.int64),
        )
        after, out = rules.step(
            self.layout, state, actions, self.rewards, None, self.collect, self.capacity
        )
        reward = out.reward.astype(np.float64).sum(axis=1)
        reward += self.rewards.delivery * out.collected.sum(axis=1)  # booked at collection,
        reward -= self.rewards.delivery * (after.owner <= DELIVERED).sum(axis=1)  # not again
        here = self.cell_index[after.positions[..., 0], after.positions[..., 1]]
        holds = np.minimum(after.carrying(), self.loads - 1)  # 0 without a capacity
        child = np.full((size, self.n), self.gone, dtype=np.int64)
        child[:, :k] = np.where(after.active, here * self.loads + holds, self.gone)
        child.sort(axis=1)
        child_masks = ((after.owner != -1) * self.weights).sum(axis=1)
        return child, child_masks, reward

    # -- the exact search ------------------------------------------------------------------

    def astar(self, max_states: int):
        """The best plan as (path of (state id, joint action)), its return; None when the
        search outgrew ``max_states`` (``open_bound`` then holds the proven bound)."""
        store = _Store(self.n)
        start_cells, start_mask = self.start()
        ids, _ = store.index.get_or_add(self.key(start_cells, start_mask))
        store.add(ids, start_cells, start_mask, np.zeros(1), np.zeros(1, np.int64))
        store.upper[ids] = self.upper(start_cells, start_mask)
        buckets: dict[tuple[float, int], list[np.ndarray]] = {}
        _push(buckets, store, ids)
        while buckets:
            best = max(buckets, key=lambda kt: (kt[0], -kt[1]))
            ids = np.unique(np.concatenate(buckets.pop(best)))
            ids = ids[~store.closed[ids]]
            ids = ids[(store.t[ids] == best[1]) & (_rounded(store.priority(ids)) == best[0])]
            if not ids.size:
                continue
            store.closed[ids] = True
            self.states = store.index.size
            done = ids[(store.cells[ids] == self.gone).all(axis=1)]
            if done.size:
                end = int(done[0])
                return store.path(end), float(store.g[end])
            if store.index.size > max_states:
                self.open_bound = best[0]
                return None
            self._relax(store, buckets, ids)
        raise SolverError(f"map {self.layout.name!r}: no joint plan brings every robot home")

    def _relax(self, store: _Store, buckets, ids: np.ndarray) -> None:
        parts = list(self.expand(store.cells[ids], store.masks[ids]))
        if not parts:
            return
        parent = ids[np.concatenate([p[0] for p in parts])]
        action = np.concatenate([p[1] for p in parts])
        cells = np.concatenate([p[2] for p in parts])
        masks = np.concatenate([p[3] for p in parts])
        g = store.g[parent] + np.concatenate([p[4] for p in parts])
        keys = self.key(cells, masks)
        order = np.lexsort((-g, keys))  # per child the best return first (stable: ties keep
        keys, first = np.unique(keys[order], return_index=True)  # the lowest parent, action)
        pick = order[first]
        child, new = store.index.get_or_add(keys)
        t = store.t[ids[0]] + 1
        store.grow(store.index.size)
        if new.any():
            fresh = child[new]
            store.add(fresh, cells[pick[new]], masks[pick[new]], np.full(new.sum(), -np.inf), 0)
            store.upper[fresh] = self.upper(cells[pick[new]], masks[pick[new]])
        better = ~store.closed[child] & (
            (g[pick] > store.g[child]) | ((g[pick] == store.g[child]) & (t < store.t[child]))
        )
        better &= np.isfinite(store.upper[child])
        chosen = child[better]
        store.g[chosen] = g[pick[better]]
        store.t[chosen] = t
        store.parent[chosen] = parent[pick[better]]
        store.action[chosen] = action[pick[better]]
        _push(buckets, store, chosen)

    # -- the plan when the exact search stops ----------------------------------------------

    def beam(self, width: int, greedy: bool = False):
        """A plan by beam search: the ``width`` best states by ``g + U`` at each step (each
        robot's best lone moves only with ``greedy``); the joint action indices from the start
        and the plan's return."""
        cells, masks = self.start()
        grow = self.expand_greedy if greedy else self.expand
        g = np.zeros(1)
        layers: list[tuple[np.ndarray, np.ndarray]] = []  # kept rows: parent row, action
        best = None  # (return, depth, parent row, action) of the best finished plan
        for depth in range(4 * (self.gone + 1) * self.n):
            parts = list(grow(cells, masks))
            parent = np.concatenate([p[0] for p in parts])
            action = np.concatenate([p[1] for p in parts])
            c2 = np.concatenate([p[2] for p in parts])
            m2 = np.concatenate([p[3] for p in parts])
            g2 = g[parent] + np.concatenate([p[4] for p in parts])
            keys = self.key(c2, m2)
            order = np.lexsort((-g2, keys))
            _, first = np.unique(keys[order], return_index=True)
            pick = order[first]
            parent, action, c2, m2, g2 = parent[pick], action[pick], c2[pick], m2[pick], g2[pick]
            prio = g2 + self.upper(c2, m2)
            alive = np.isfinite(prio)
            finished = alive & (c2 == self.gone).all(axis=1)
            if finished.any():
                row = np.flatnonzero(finished)[np.argmax(g2[finished])]
                if best is None or g2[row] > best[0]:
                    best = (float(g2[row]), depth, int(parent[row]), int(action[row]))
            keep = np.flatnonzero(alive & ~finished)
            if not keep.size or (best is not None and prio[keep].max() <= best[0]):
                break
            keep = keep[np.lexsort((-g2[keep], -prio[keep]))[:width]]
            layers.append((parent[keep], action[keep]))
            cells, masks, g = c2[keep], m2[keep], g2[keep]
        if best is None:
            raise SolverError(
                f"map {self.layout.name!r}: the exact search outgrew its limit and the beam "
                "search found no joint plan that brings every robot home"
            )
        value, depth, row, last = best
        actions = [last]
        for d in range(depth - 1, -1, -1):
            parent, action = layers[d]
            actions.append(int(action[row]))
            row = int(parent[row])
        return [(-1, a) for a in reversed(actions)], value

    # -- the plan in the env's numbering ---------------------------------------------------

    def solution(self, path, value: float, exact: bool, bound: float) -> FleetSolution:
        """Replay the canonical plan through the rules with the real robots and owners."""
        layout, n = self.layout, self.n
        state = rules.initial_state(layout)
        totals = np.zeros(n)
        finish = np.zeros(n, dtype=np.int64)
        plan = []
        for step, (_, j) in enumerate(path, start=1):
            live = np.flatnonzero(state.active[0])
            here = self.cell_index[state.positions[0, live, 0], state.positions[0, live, 1]]
            holds = np.minimum(state.carrying()[0, live], self.loads - 1)
            slots = live[np.argsort(here * self.loads + holds, kind="stable")]  # slot i: robot
            joint = np.zeros(n, dtype=np.int64)  # slots[i]
            joint[slots] = self.joint[len(live)][j]
            plan.append(tuple(int(a) for a in joint))
            state, out = rules.step(
                layout, state, joint[None], self.rewards, None, self.collect, self.capacity
            )
            totals += out.reward[0]
            finish[out.terminated[0]] = step
        total = float(totals.sum())
        if state.active.any() or not np.isclose(total, value, rtol=0, atol=1e-6):
            raise RuntimeError(
                f"fleet solver: the plan replays to {total} (robots left {state.active[0]}), "
                f"the search expected {value}"
            )
        return FleetSolution(
            actions=tuple(plan),
            total_return=total,
            makespan=len(plan),
            sum_of_steps=int(finish.sum()),
            pieces=int(((state.owner[0] >= 0) | (state.owner[0] <= DELIVERED)).sum()),
            n_pieces=layout.n_pieces,
            returns=tuple(float(r) for r in totals),
            robot_steps=tuple(int(s) for s in finish),
            exact=exact,
            bound=float(bound),
            states=self.states,
            method="search" if exact else "beam",
        )


class JointActions(dict):
    """``joint[k]``: every joint action of k robots, ``(A^k, k)`` int64 in the order of
    ``itertools.product`` (joint index j), made the first time k is asked for (4^k rows: a
    large fleet never asks for its own)."""

    def __init__(self, actions: int) -> None:
        super().__init__()
        self.actions = actions

    def __missing__(self, k: int) -> np.ndarray:
        rows = np.array(list(product(range(self.actions), repeat=k)), dtype=np.int64)
        self[k] = rows.reshape(-1, k)
        return self[k]


def _rounded(values: np.ndarray) -> np.ndarray:
    return np.round(values, _DIGITS)


def _push(buckets, store: _Store, ids: np.ndarray) -> None:
    """File ``ids`` under their keys (rounded g + U, steps)."""
    if not ids.size:
        return
    prio = _rounded(store.priority(ids))
    t = store.t[ids]
    for (p, tt), group in _group(prio, t, ids):
        buckets.setdefault((p, tt), []).append(group)


def _group(prio: np.ndarray, t: np.ndarray, ids: np.ndarray):
    order = np.lexsort((t, prio))
    prio, t, ids = prio[order], t[order], ids[order]
    cut = np.flatnonzero((np.diff(prio) != 0) | (np.diff(t) != 0)) + 1
    for lo, hi in zip(np.r_[0, cut], np.r_[cut, len(ids)]):
        yield (float(prio[lo]), int(t[lo])), ids[lo:hi]


class _Store:
    """Per-state arrays of the exact search, indexed by dense state ids."""

    def __init__(self, n: int, capacity: int = 1 << 12) -> None:
        self.index = _Index()
        self.n = n
        self.cells = np.zeros((capacity, n), dtype=np.int64)
        self.masks = np.zeros(capacity, dtype=np.int64)
        self.g = np.full(capacity, -np.inf)
        self.upper = np.zeros(capacity)
        self.t = np.zeros(capacity, dtype=np.int64)
        self.parent = np.full(capacity, -1, dtype=np.int64)
        self.action = np.zeros(capacity, dtype=np.int64)
        self.closed = np.zeros(capacity, dtype=bool)

    def grow(self, size: int) -> None:
        capacity = len(self.masks)
        if size <= capacity:
            return
        while capacity < size:
            capacity *= 2
        for name in ("cells", "masks", "g", "upper", "t", "parent", "action", "closed"):
            old = getattr(self, name)
            fill = {"g": -np.inf, "parent": -1}.get(name, 0)
            new = np.full((capacity, *old.shape[1:]), fill, dtype=old.dtype)
            new[: len(old)] = old
            setattr(self, name, new)

    def add(self, ids, cells, masks, g, t) -> None:
        self.grow(int(ids.max()) + 1)
        self.cells[ids], self.masks[ids], self.g[ids], self.t[ids] = cells, masks, g, t

    def priority(self, ids: np.ndarray) -> np.ndarray:
        return self.g[ids] + self.upper[ids]

    def path(self, end: int) -> list[tuple[int, int]]:
        steps = []
        while self.parent[end] >= 0:
            steps.append((end, int(self.action[end])))
            end = int(self.parent[end])
        return steps[::-1]


class _Index:
    """int64 keys -> dense ids 0, 1, ...: a hash table with linear probing, vectorised."""

    def __init__(self, capacity: int = 1 << 12) -> None:
        self.keys = np.full(capacity, -1, dtype=np.int64)
        self.ids = np.full(capacity, -1, dtype=np.int64)
        self.size = 0

    def _slots(self, keys: np.ndarray) -> np.ndarray:
        mixed = keys.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
        return (mixed >> np.uint64(20)).astype(np.int64) & (len(self.keys) - 1)

    def get_or_add(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ids of ``keys`` (distinct), adding the new ones; and which were new."""
        while 2 * (self.size + len(keys)) > len(self.keys):
            self._rehash(2 * len(self.keys))
        ids = np.full(len(keys), -1, dtype=np.int64)
        new = np.zeros(len(keys), dtype=bool)
        slot = self._slots(keys)
        todo = np.arange(len(keys))
        while todo.size:
            s = slot[todo]
            there = self.keys[s]
            hit = there == keys[todo]
            ids[todo[hit]] = self.ids[s[hit]]
            empty = there == -1
            claim, claim_slot = todo[empty], s[empty]
            won_slot, first = np.unique(claim_slot, return_index=True)
            winners = claim[first]
            self.keys[won_slot] = keys[winners]
            fresh = self.size + np.arange(len(winners))
            self.ids[won_slot] = fresh
            ids[winners] = fresh
            new[winners] = True
            self.size += len(winners)
            lost = np.setdiff1d(claim, winners, assume_unique=True)
            occupied = todo[~hit & ~empty]
            slot[occupied] = (slot[occupied] + 1) & (len(self.keys) - 1)
            todo = np.concatenate([occupied, lost])
        return ids, new

    def _rehash(self, capacity: int) -> None:
        used = self.keys != -1
        keys, ids = self.keys[used], self.ids[used]
        self.keys = np.full(capacity, -1, dtype=np.int64)
        self.ids = np.full(capacity, -1, dtype=np.int64)
        slot = self._slots(keys)
        todo = np.arange(len(keys))
        while todo.size:
            s = slot[todo]
            empty = self.keys[s] == -1
            won_slot, first = np.unique(s[empty], return_index=True)
            winners = todo[empty][first]
            self.keys[won_slot], self.ids[won_slot] = keys[winners], ids[winners]
            rest = np.setdiff1d(todo, winners, assume_unique=True)
            blocked = rest[self.keys[slot[rest]] != -1]
            slot[blocked] = (slot[blocked] + 1) & (capacity - 1)
            todo = rest


# -- the bound U: lone robots sharing the pieces ---------------------------------------------


def _alonebest_values(table) -> np.ndarray:
    """(F, 2^P) float64: the best return of a robot alone from each free cell when exactly
    the pieces of the set ``A`` are still to be had, delivery booked at collection (as the
    fleet search books it); -inf where the goal cannot be reached."""
    value, _ = best_values(table)
    p = table.layout.n_pieces
    full = (1 << p) - 1
    masks = np.arange(1 << p)
    gone = full ^ masks  # the table's collected set for "A still to be had"
    cells = np.arange(len(value) >> p)
    lone = value[(cells[:, None] << p) + gone[None, :]]
    counts = np.array([bin(m).count("1") for m in gone])
    return lone - table.rewards.delivery * counts[None, :]  # the table pays them at the goal


def _alone_values_held(
    layout: Layout, rewards: Rewards, collect: str, capacity: int, loads: int
) -> np.ndarray:
    """(F * loads, 2^P) float64, row ``cell * loads + held``: the best return of a robot
    alone, under the robot ``capacity``, from each free cell holding ``held`` pieces when the
    pieces of the set ``A`` still lie in the world (the others delivered), the delivery of
    what it holds booked already (as the search books it at collection); -inf where the goal
    cannot be reached or the state cannot be (fewer than ``held`` pieces outside ``A``)."""
    try:
        table = compile_transitions(layout, rewards, 1 << 22, collect, capacity)
    except StateSpaceTooLarge as error:
        raise SolverError(f"{error}; the fleet solver does not search it") from None
    lone = by_held_pieces(table, best_values(table)[0], loads)  # (F, loads, 2^P)
    lone -= rewards.delivery * np.arange(loads)[None, :, None]  # -inf stays -inf
    return lone.reshape(-1, lone.shape[-1])


def _pair_values(alone: np.ndarray) -> np.ndarray:
    """(F, F, 2^P): the best split of each piece set between two lone robots."""
    f, size = alone.shape
    out = np.empty((f, f, size))
    step = max(1, (1 << 22) // max(1, f * size))  # rows of at most 2^22 values each
    for lo in range(0, f, step):
        out[lo : lo + step] = best_split(alone[lo : lo + step, None, :], alone[None, :, :])
    return out
