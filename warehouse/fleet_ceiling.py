"""A fleet's gamma ceiling: the joint plan that maximises the *discounted* team return.

A team learner (VDN, QMIX) maximises ``sum_t gamma^t R_t``, ``R_t`` the sum of the robots'
rewards at step ``t`` (a robot that has left adds 0). The plan that is exactly optimal for that
objective may differ from the team optimum (:mod:`warehouse.fleet_solver`, undiscounted): it
may finish faster at a lower return, or leave a far piece. Its undiscounted team return is the
most a learner at that discount can be asked for; below the team optimum it is the objective's
limit, not the learner's (docs/FLEETS.md, docs/RULES.md section 6.4).

The search is exact under the env's own rules: every expansion calls
:func:`warehouse.rules.step` on a batch of joint states times joint actions. A joint state is
the set of ``(cell, pieces carried)`` of the robots still on the grid and the set of pieces
collected so far (robots are interchangeable, so the pairs are kept sorted). Who carries how
many matters here, unlike in the team search, because a delivery's discount depends on when its
carrier reaches the goal.

Why it is exact
---------------
It is a branch and bound over time layers. Layer ``t`` holds every joint state reachable in
``t`` steps with the best discounted return ``g`` that reaches it (the future of a state at a
given step does not depend on how it was reached, so the best ``g`` per state and step is
enough). ``W(cell, carried, pieces available)`` is a lone robot's exact discounted value (value
iteration over the compiled single-robot table, :mod:`warehouse.tables`); ``U(s)``, the best
split of the remaining pieces among the robots on the grid, each earning its ``W``, bounds from
above what any continuation of ``s`` can still earn, discounted from its own step: each robot's
moves in a joint plan are moves a lone robot could make, except a refusal by another robot,
which keeps it in place at ``energy + robot_block``; that never raises a lone value because
``(1 - gamma) W >= energy + robot_block`` everywhere, which the search checks. A state is
dropped when ``g + gamma^t U(s)`` falls below the best finished plan's return (at the start:
the team optimum's plan, discounted), so what the search drops cannot beat what it keeps, and
the best finished plan when no state is left is the discounted optimum. Ties keep the plan
found first, the team optimum's where it is one of them.

Only plans that bring every robot home within the step limit count: with ``energy < 0`` and
``delivery >= 0`` a plan that never ends earns less than one that goes home.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import rules
from .fleet_solver import MAX_EXACT_ROBOTS, JointActions, check_fleet_rewards, solve_fleet
from .solver import classify
from .tables import StateSpaceTooLarge, compile_transitions
from .types import DELIVERED, Layout, Rewards, State, check_capacity
from .values import (
    SolverError,
    best_split,
    best_values,
    by_held_pieces,
    optimal_action_values,
)

#: Joint states one time layer of the search may hold; beyond it the ceiling is refused with
#: the size it reached.
MAX_CEILING_STATES = 1 << 16
#: Joint moves one step of the search may try (states x joint actions); beyond it the ceiling
#: is refused with the count (a few seconds of ``rules.step`` here at the limit).
MAX_CEILING_MOVES = 1 << 18
#: Value iteration of the lone values stops when no value moves by more than this.
TOLERANCE = 1e-10
#: Slack of the bound test (float rounding of the discounted sums).
_SLACK = 1e-7
#: Worlds per call of ``rules.step`` (memory).
_CHUNK = 1 << 17


@dataclass(frozen=True)
class FleetCeiling:
    """The discounted-optimal joint plan of a fleet, graded in undiscounted terms."""

    gamma: float
    total_return: float
    """The plan's undiscounted team return (the sum of every robot's Eq. 3.1 return)."""
    discounted_return: float
    """``sum_t gamma^t R_t`` of the plan: the objective it maximises."""
    makespan: int
    """Steps until the last robot leaves."""
    pieces: int
    """Pieces the plan delivers."""
    actions: tuple[tuple[int, ...], ...]
    """One joint action per step, robot 0 first; robots that have left get 0."""
    returns: tuple[float, ...]
    """Each robot's undiscounted return."""
    result: object
    """The plan's Table 3.1 class against the team optimum (a ``TaskResult``)."""
    states: int
    """Joint states the search held over all its layers (a measure of its work)."""

    @property
    def steps(self) -> int:
        """The makespan, under the name a single robot's ceiling uses."""
        return self.makespan

    @property
    def reached_goal(self) -> bool:
        return True

    def as_dict(self) -> dict:
        return {
            "gamma": self.gamma,
            "return": self.total_return,
            "steps": self.makespan,
            "makespan": self.makespan,
            "pieces": self.pieces,
            "result": self.result.value,
            "discounted_return": self.discounted_return,
            "actions": [list(a) for a in self.actions],
        }


def fleet_gamma_ceiling(
    layout: Layout,
    gamma: float,
    rewards: Rewards = Rewards(),
    max_steps: int = 500,
    max_states: int = MAX_CEILING_STATES,
    collect: str = "step",
    max_moves: int = MAX_CEILING_MOVES,
    capacity: int | None = None,
) -> FleetCeiling:
    """The gamma ceiling of the fleet of ``layout`` (see the module docstring), under the
    robot ``capacity`` (None: unlimited; docs/RULES.md section 10.5).

    Raises :class:`~warehouse.values.SolverError` when the rewards break the bound's
    conditions, the fleet has more robots than the exact team search takes, or a step of the
    search would hold more than ``max_states`` joint states or try more than ``max_moves``
    joint moves (the message names the size).
    """
    _check_ceiling(gamma, rewards)
    if layout.n_robots > MAX_EXACT_ROBOTS:
        raise SolverError(
            f"map {layout.name!r} has {layout.n_robots} robots; the fleet's gamma ceiling is "
            f"computed for at most {MAX_EXACT_ROBOTS} (4^n joint moves per state)"
        )
    capacity = check_capacity(capacity)
    key = (
        layout, float(gamma), rewards, int(max_steps), int(max_states), collect, int(max_moves),
        capacity,
    )  # fmt: skip
    if key in _REFUSED:  # a refusal costs a few seconds of search: remembered, like answers
        raise SolverError(_REFUSED[key])
    try:
        return _fleet_ceiling(*key)
    except SolverError as error:
        if len(_REFUSED) < 64:
            _REFUSED[key] = str(error)
        raise


_REFUSED: dict[tuple, str] = {}


def _check_ceiling(gamma: float, rewards: Rewards) -> None:
    """Raise :class:`SolverError` for a gamma outside (0, 1] or rewards the bound of lone
    discounted values does not hold for."""
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0 < gamma <= 1:
        raise SolverError(f"gamma must be a number in (0, 1], got {gamma!r}")
    check_fleet_rewards(rewards)
    if rewards.delivery < 0 or rewards.energy > 0:
        raise SolverError("the fleet's gamma ceiling needs delivery >= 0 and energy <= 0")


@dataclass(frozen=True)
class GammaBracket:
    """Where a fleet's gamma ceiling is not computed: an interval for its objective, the
    discounted team return ``sum_t gamma^t R_t`` of the discounted-optimal plan."""

    gamma: float
    lower: float
    """The discounted team return of ``actions``, a real plan: at most the ceiling's."""
    upper: float
    """A proven upper bound on the ceiling's discounted team return: ``U`` of the start, the
    best split of the pieces among lone robots each earning its exact discounted value."""
    total_return: float
    """The undiscounted team return of ``actions`` (the team solver's best plan)."""
    makespan: int
    pieces: int
    actions: tuple[tuple[int, ...], ...]

    def as_dict(self) -> dict:
        return {
            "gamma": self.gamma,
            "exact": False,
            "discounted_return": self.lower,
            "discounted_upper": self.upper,
            "return": self.total_return,
            "makespan": self.makespan,
            "pieces": self.pieces,
            "actions": [list(a) for a in self.actions],
        }


def fleet_gamma_bracket(
    layout: Layout,
    gamma: float,
    rewards: Rewards = Rewards(),
    collect: str = "step",
    capacity: int | None = None,
) -> GammaBracket:
    """An interval for the gamma ceiling's discounted team return, for fleets past the exact
    search (any robot count the team solver takes): the discounted return of the team
    solver's plan (:func:`~warehouse.fleet_solver.solve_fleet`, prioritised planning past six
    robots) and the bound ``U`` of the start (the module docstring says why it holds).
    Raises :class:`~warehouse.values.SolverError` as :func:`fleet_gamma_ceiling` does for the
    rewards and the gamma."""
    _check_ceiling(gamma, rewards)
    capacity = check_capacity(capacity)
    plan = solve_fleet(layout, rewards, collect=collect, capacity=capacity)
    actions = [np.asarray(a) for a in plan.actions]
    played = _replay(layout, actions, rewards, gamma, collect, capacity)
    search = _CeilingSearch(layout, rewards, gamma, collect, capacity)
    starts = search.cell_index[tuple(np.array(layout.starts).T)]
    codes = np.sort(starts * search.slots)[None, :]
    upper = float(search.upper(codes, np.zeros(1, dtype=np.int64))[0])
    return GammaBracket(
        gamma=float(gamma),
        lower=played.discounted,
        upper=max(upper, played.discounted),
        total_return=played.total,
        makespan=played.makespan,
        pieces=played.pieces,
        actions=tuple(tuple(int(x) for x in a) for a in played.actions),
    )


@lru_cache(maxsize=32)
def _fleet_ceiling(
    layout, gamma, rewards, max_steps, max_states, collect, max_moves, capacity=None
) -> FleetCeiling:
    optimum = solve_fleet(layout, rewards, collect=collect, capacity=capacity)
    plan = [np.asarray(a, dtype=np.int64) for a in optimum.actions]
    start = _replay(layout, plan, rewards, gamma, collect, capacity)
    actions, states = None, 0  # gamma 1: the team optimum itself
    if gamma < 1:
        search = _CeilingSearch(layout, rewards, gamma, collect, capacity)
        actions, states = search.run(start.discounted, max_steps, max_states, max_moves)
    found = (
        start if actions is None else _replay(layout, actions, rewards, gamma, collect, capacity)
    )
    result = classify(
        [True] * layout.n_robots,
        found.pieces,
        found.makespan,
        layout.n_pieces,
        team_return=found.total,
        optimum=optimum,
    )
    return FleetCeiling(
        gamma=gamma,
        total_return=found.total,
        discounted_return=found.discounted,
        makespan=found.makespan,
        pieces=found.pieces,
        actions=tuple(tuple(int(x) for x in a) for a in found.actions),
        returns=tuple(float(r) for r in found.returns),
        result=result,
        states=states,
    )


@dataclass(frozen=True)
class _Played:
    actions: list
    total: float
    discounted: float
    makespan: int
    pieces: int
    returns: np.ndarray


def _replay(layout, actions, rewards, gamma, collect, capacity=None) -> _Played:
    """Play joint ``actions`` through the rules; every robot must have left at the end."""
    state = rules.initial_state(layout)
    returns = np.zeros(layout.n_robots)
    discounted = 0.0
    for t, joint in enumerate(actions):
        state, out = rules.step(
            layout, state, np.asarray(joint)[None], rewards, None, collect, capacity
        )
        returns += out.reward[0]
        discounted += gamma**t * float(out.reward[0].sum())
    if state.active.any():
        raise RuntimeError("a ceiling plan leaves robots on the grid (a bug)")
    pieces = int(((state.owner[0] >= 0) | (state.owner[0] <= DELIVERED)).sum())
    return _Played(list(actions), float(returns.sum()), discounted, len(actions), pieces, returns)


class _CeilingSearch:
    def __init__(
        self,
        layout: Layout,
        rewards: Rewards,
        gamma: float,
        collect: str,
        capacity: int | None = None,
    ) -> None:
        self.layout, self.rewards, self.gamma, self.collect = layout, rewards, gamma, collect
        self.capacity = capacity
        self.n, self.p = layout.n_robots, layout.n_pieces
        self.full = (1 << self.p) - 1
        try:
            table = compile_transitions(layout, rewards, max_states=1 << 22, collect=collect)
        except StateSpaceTooLarge as error:
            raise SolverError(f"{error}; the fleet's gamma ceiling is not computed") from None
        free = np.argwhere(~layout.walls)
        self.f = len(free)
        self.rc = free.astype(np.int64)
        self.cell_index = table.cell_index
        # carried counts 0..P (0..min(capacity, P) with a capacity)
        self.slots = self.p + 1 if capacity is None else min(capacity, self.p) + 1
        self.gone = self.f * self.slots  # the code of a robot that has left (sorts last)
        blocked = table.blocked[np.arange(self.f) << self.p]  # (F, A), nothing collected
        first = np.argmax(blocked, axis=1)  # one refused move per cell is enough
        self.useful = ~blocked | (np.arange(table.n_actions)[None, :] == first[:, None])
        self.n_actions = table.n_actions
        self.joint = JointActions(table.n_actions)
        if capacity is None:  # (F, P + 1, 2^P) by pieces available
            self.lone = _lone_values(table, gamma)
        else:
            self.lone = _lone_values_held(layout, rewards, gamma, collect, capacity, self.slots)
        stay = rewards.energy + rewards.robot_block_cost
        finite = np.isfinite(self.lone)
        if ((1 - gamma) * self.lone[finite] < stay - 1e-9).any():
            raise SolverError(
                "these rewards let a robot blocked in place earn more than a lone robot's "
                "value; the fleet's gamma ceiling's bound does not hold for them"
            )

    # -- states ----------------------------------------------------------------------------

    def upper(self, codes: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """(B,) float64: ``U``, the best split of the remaining pieces among the robots on
        the grid, each earning its lone discounted value; 0 once every robot has left."""
        remaining = self.full ^ masks
        out = np.zeros(len(masks))
        k_of = (codes < self.gone).sum(axis=1)
        for k in np.unique(k_of).tolist():
            if k == 0:
                continue
            rows = np.flatnonzero(k_of == k)
            cells, carried = np.divmod(codes[rows, :k], self.slots)
            values = self.lone[cells, carried]  # (B, k, 2^P)
            acc = values[:, 0]
            for i in range(1, k):
                acc = best_split(acc, values[:, i])
            out[rows] = acc[np.arange(len(rows)), remaining[rows]]
        return out

    @staticmethod
    def best_per_state(codes: np.ndarray, masks: np.ndarray, g: np.ndarray) -> np.ndarray:
        """Rows of the distinct states, each the one of highest ``g`` (ties: the first)."""
        order = np.lexsort((-g, masks, *codes.T[::-1]))  # by state, then best g (stable)
        ordered = np.column_stack([codes[order], masks[order]])
        first = np.r_[True, (ordered[1:] != ordered[:-1]).any(axis=1)]
        return order[first]

    def expand(self, codes: np.ndarray, masks: np.ndarray):
        """Every useful joint action of every state: yields (parent row, joint action index,
        child codes, child masks, team reward) per chunk."""
        k_of = (codes < self.gone).sum(axis=1)
        for k in np.unique(k_of).tolist():
            if k == 0:
                continue
            rows = np.flatnonzero(k_of == k)
            joint = self.joint[k]
            cells = codes[rows, :k] // self.slots
            useful = self.useful[cells]  # (B, k, A)
            ok = useful[:, np.arange(k)[None, :], joint].all(axis=-1)  # (B, J)
            parent, action = np.nonzero(ok)
            for lo in range(0, len(parent), _CHUNK):
                b, j = parent[lo : lo + _CHUNK], action[lo : lo + _CHUNK]
                child = self._step(codes[rows[b], :k], masks[rows[b]], joint[j])
                yield (rows[b], j, *child)

    def _step(self, codes: np.ndarray, masks: np.ndarray, actions: np.ndarray):
        size, k = codes.shape
        cells, carried = np.divmod(codes, self.slots)
        collected = (masks[:, None] >> np.arange(self.p)) & 1 == 1  # (B, P)
        rank = np.cumsum(collected, axis=1) - 1  # the i-th collected piece ...
        bounds = np.cumsum(carried, axis=1)  # ... is carried by the first robot whose
        owner = (rank[:, :, None] >= bounds[:, None, :]).sum(axis=2)  # bound passes it
        state = State(
            positions=self.rc[cells],
            owner=np.where(collected, owner, -1),  # owner k: delivered, robot not in the batch
            active=np.ones((size, k), dtype=bool),
            steps=np.zeros(size, dtype=np.int64),
        )
        after, out = rules.step(
            self.layout, state, actions, self.rewards, None, self.collect, self.capacity
        )
        reward = out.reward.astype(np.float64).sum(axis=1)
        here = self.cell_index[after.positions[..., 0], after.positions[..., 1]]
        holds = (after.owner[:, None, :] == np.arange(k)[None, :, None]).sum(axis=2)
        child = np.full((size, self.n), self.gone, dtype=np.int64)
        child[:, :k] = np.where(after.active, here * self.slots + holds, self.gone)
        child.sort(axis=1)
        child_masks = ((after.owner != -1) << np.arange(self.p)).sum(axis=1)
        return child, child_masks, reward

    # -- the search ------------------------------------------------------------------------

    def run(self, lower: float, max_steps: int, max_states: int, max_moves: int):
        """The joint actions (robot order) of the best plan whose discounted return beats
        ``lower``, or None when none does; and the joint states held over all layers."""
        starts = self.cell_index[tuple(np.array(self.layout.starts).T)]
        codes = np.sort(starts * self.slots)[None, :]
        masks = np.zeros(1, dtype=np.int64)
        g = np.zeros(1)
        # Per layer: each child's parent (its row among the layer before's kept states), its
        # joint action index, its codes, and which children were kept.
        layers: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        best, found, held = lower, None, 1
        for t in range(max_steps):
            moves = len(codes) * self.n_actions ** int((codes < self.gone).sum(axis=1).max())
            if moves > max_moves:
                raise SolverError(
                    f"map {self.layout.name!r}: the fleet's gamma ceiling would try {moves:,} "
                    f"joint moves at step {t + 1} (at most {max_moves:,})"
                )
            parts = list(self.expand(codes, masks))
            if not parts:
                break
            parent = np.concatenate([p[0] for p in parts])
            action = np.concatenate([p[1] for p in parts])
            c2 = np.concatenate([p[2] for p in parts])
            m2 = np.concatenate([p[3] for p in parts])
            g2 = g[parent] + self.gamma**t * np.concatenate([p[4] for p in parts])
            pick = self.best_per_state(c2, m2, g2)
            parent, action, c2, m2, g2 = parent[pick], action[pick], c2[pick], m2[pick], g2[pick]
            done = (c2 == self.gone).all(axis=1)
            if done.any():
                row = np.flatnonzero(done)[np.argmax(g2[done])]
                if g2[row] > best + _SLACK:
                    best, found = float(g2[row]), (t, int(row))
            keep = ~done
            keep[keep] = g2[keep] + self.gamma ** (t + 1) * self.upper(c2[keep], m2[keep]) >= (
                best - _SLACK
            )
            rows = np.flatnonzero(keep)
            if rows.size > max_states:
                raise SolverError(
                    f"map {self.layout.name!r}: the fleet's gamma ceiling would hold "
                    f"{rows.size:,} joint states at step {t + 1} (at most {max_states:,})"
                )
            layers.append((parent, action, c2, rows))
            held += rows.size
            codes, masks, g = c2[rows], m2[rows], g2[rows]
            if not rows.size:
                break
        if found is None:
            return None, held
        return self._plan(layers, *found), held

    def _plan(self, layers, t: int, row: int) -> list[np.ndarray]:
        """The joint actions, in robot order, that reach child ``row`` of layer ``t``."""
        canonical = []  # (robots on the grid, joint action index), last step first
        for d in range(t, -1, -1):
            parent, action, _, _ = layers[d]
            if d:
                _, _, before, kept = layers[d - 1]
                row_before = int(kept[parent[row]])
                k = int((before[row_before] < self.gone).sum())
            else:
                row_before, k = 0, self.n
            canonical.append((k, int(action[row])))
            row = row_before
        return self._robot_order(canonical[::-1])

    def _robot_order(self, canonical) -> list[np.ndarray]:
        """Map each step's canonical slots (robots sorted by cell and carried) to robots."""
        layout, n = self.layout, self.n
        state = rules.initial_state(layout)
        plan = []
        for k, j in canonical:
            live = np.flatnonzero(state.active[0])
            here = self.cell_index[state.positions[0, live, 0], state.positions[0, live, 1]]
            holds = (state.owner[0][None, :] == live[:, None]).sum(axis=1)
            slots = live[np.argsort(here * self.slots + holds)]
            joint = np.zeros(n, dtype=np.int64)
            joint[slots] = self.joint[k][j]
            plan.append(joint)
            state, _ = rules.step(
                layout, state, joint[None], self.rewards, None, self.collect, self.capacity
            )
        return plan


def _lone_values(table, gamma: float) -> np.ndarray:
    """(F, P + 1, 2^P) float64: a lone robot's best discounted return from each free cell,
    carrying ``c`` pieces, with the pieces of the set ``A`` still to be had (the others gone);
    value iteration over the compiled table, its delivery paid for what the robot carries."""
    p = table.layout.n_pieces
    full = (1 << p) - 1
    reward = table.reward.astype(np.float64)  # (S, A); at the goal: energy + delivery * |mask|
    carried = np.arange(p + 1, dtype=np.float64)[:, None, None]
    # The table pays the goal for every collected piece; the robot carries c plus those it
    # collects itself: pay (c + collected since) = c + |mask'| - |mask at the start| -- kept
    # Markov by paying c_now for the pieces carried now, whatever the mask.
    carrying = table.carrying.astype(np.float64)[None, :, None]  # (1, S, 1)
    goal = table.terminated[None]
    paid = reward[None] + np.where(goal, table.rewards.delivery * (carried - carrying), 0.0)
    step_up = table.collected.astype(np.int64)  # (S, A): +1 carried when a piece is collected
    nxt = table.next_state
    c_next = np.minimum(np.arange(p + 1)[:, None, None] + step_up[None], p)  # (P+1, S, A)
    value = np.zeros((p + 1, table.n_states))
    for _ in range(100_000):
        q = paid + gamma * np.where(goal, 0.0, value[c_next, nxt[None]])
        new = q.max(axis=2)
        if np.abs(new - value).max() <= TOLERANCE:
            value = new
            break
        value = new
    else:  # gamma = 1 with a paying cycle, or too slow a discount
        raise SolverError("the lone values of the fleet's gamma ceiling did not converge")
    masks = np.arange(1 << p)
    gone = full ^ masks  # the table's collected set for "A still to be had"
    cells = np.arange(table.n_states >> p)
    return value[:, (cells[:, None] << p) + gone[None, :]].transpose(1, 0, 2)


def _lone_values_held(layout, rewards, gamma, collect, capacity, slots) -> np.ndarray:
    """(F, slots, 2^P) float64: under the robot ``capacity``, a lone robot's best discounted
    return from each free cell holding ``c`` pieces with the pieces of the set ``A`` still in
    the world (the others delivered): value iteration over the table compiled with the
    capacity, which pays each drop-off itself; -inf where the state cannot be (fewer than
    ``c`` pieces outside ``A``)."""
    try:
        table = compile_transitions(layout, rewards, 1 << 22, collect, capacity)
    except StateSpaceTooLarge as error:
        raise SolverError(f"{error}; the fleet's gamma ceiling is not computed") from None
    if gamma == 1:  # the undiscounted values (value iteration needs gamma < 1)
        value = best_values(table)[0]
    else:
        value = optimal_action_values(table, gamma).max(axis=1)
    return by_held_pieces(table, value, slots)


__all__ = [
    "MAX_CEILING_MOVES",
    "MAX_CEILING_STATES",
    "FleetCeiling",
    "GammaBracket",
    "fleet_gamma_bracket",
    "fleet_gamma_ceiling",
]
