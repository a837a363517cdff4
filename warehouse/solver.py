"""The exact solver (the thesis's "programmed robot") and the Table 3.1 task evaluation.

For one robot the search runs over the single-robot state space (position x collected set),
compiled from the rules by :mod:`warehouse.tables`, so the solver and the env can never
disagree. For a fleet, :mod:`warehouse.fleet_solver` searches the joint states with
:func:`warehouse.rules.step` for the team optimum (docs/RULES.md section 6.4).
"""

from __future__ import annotations

import enum
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .fleet_solver import BEAM_WIDTH, FleetSolution, solve_fleet
from .maps import load_map
from .tables import StateSpaceTooLarge, Transitions, compile_transitions
from .types import COLLECT_MODES, Layout, Rewards, check_capacity
from .values import MAX_SOLVER_STATES, SolverError, best_values, continuation
from .world import World


@dataclass(frozen=True)
class Solution:
    """An optimal plan for one robot from its start."""

    actions: tuple[int, ...]
    """The plan, actions 0..3 (and 4, COLLECT, under ``collect="action"``); replayed in the env
    it earns ``total_return``."""
    steps: int
    """Length of the plan."""
    total_return: float
    """The undiscounted return of the plan: the maximum possible (ties go to fewer steps)."""
    pieces: int
    """Pieces the plan delivers."""
    n_pieces: int
    """Pieces on the map."""
    min_steps: int
    """Fewest steps that collect every piece and reach the goal (Table 3.1's minimum)."""

    def as_dict(self) -> dict:
        return {
            "steps": self.steps,
            "return": self.total_return,
            "actions": list(self.actions),
            "pieces": self.pieces,
            "min_steps": self.min_steps,
        }


def solve(
    layout: Layout | str | World,
    rewards: Rewards = Rewards(),
    max_states: int = MAX_SOLVER_STATES,
    n_robots: int | None = None,
    collect: str = "step",
    capacity: int | None = None,
) -> Solution | FleetSolution:
    """The optimal plan for the robots of ``layout`` (``n_robots`` of them if given), under
    the collect rule ``collect`` and the robot ``capacity`` (None: unlimited; docs/RULES.md
    section 10.5).

    ``layout`` may be a :class:`~warehouse.World` of one map: its layout, rewards and collect
    rule are then the problem's (``rewards`` and ``collect`` must be left at their defaults).

    One robot: a :class:`Solution`. It maximises the undiscounted return under ``rewards``;
    among plans of equal return it takes the fewest steps, then the lowest actions. Under the
    default rewards on the bundled maps this collects every piece in the fewest steps ``L``,
    for a return of ``200 n - L``.

    Several robots (a map with several ``S``, or ``n_robots > 1``): a
    :class:`~warehouse.fleet_solver.FleetSolution`, the team optimum -- the joint plan of the
    highest total return in which every robot reaches the goal, under the env's fleet rules
    (ties: the shortest makespan). When the joint search would hold more than ``max_states``
    states, it has ``exact=False``, a plan and a proven ``bound``. With a capacity the team
    search takes at most six robots.

    Raises :class:`SolverError` when the layout has more than ``max_states`` single-robot
    states, when the rewards make some cycle pay (positive energy), so no optimum exists, or
    when a fleet is beyond the fleet solver (the message names the limit).
    """
    if isinstance(layout, World):
        layout, rewards, collect, capacity = world_problem(layout, rewards, collect, capacity)
    capacity = check_capacity(capacity)
    layout = load_map(layout)
    if n_robots is not None:
        layout = layout.with_robots(n_robots)
    if rewards.energy > 0 or rewards.energy + rewards.bump > 0:
        raise SolverError(
            f"rewards with energy {rewards.energy} and bump {rewards.bump} let a robot earn "
            "without end by wandering; the solver needs energy <= 0 and energy + bump <= 0"
        )
    if collect not in COLLECT_MODES:
        raise SolverError(f"collect must be 'step' or 'action', got {collect!r}")
    if layout.n_robots > 1:
        return solve_fleet(layout, rewards, max_states, BEAM_WIDTH, collect, capacity)
    return _solve(layout, rewards, max_states, collect, capacity)


def world_problem(
    world: World, rewards: Rewards, collect: str, capacity: int | None = None
) -> tuple[Layout, Rewards, str, int | None]:
    """A one-map world's (layout, rewards, collect, capacity) for the solvers; ``rewards``,
    ``collect`` and ``capacity`` as the caller passed them must be the defaults. Raises
    :class:`SolverError` for a world with a layout source (one optimum per layout: pass
    ``world.level(i)``)."""
    if world.source is not None:
        raise SolverError(
            f"the world draws its layouts from {world.source.spec}: each layout has its own "
            "optimum (solve world.level(i) with the world's rewards)"
        )
    if rewards != Rewards() or collect != "step" or capacity is not None:
        raise SolverError("give a World or rewards=, collect= and capacity=, not both")
    return world.layout, world.rewards, world.collect, world.capacity


def optimum_of(world: World, layout: Layout | None = None) -> float:
    """The exact optimum return of ``layout`` (the world's own when None) under the world's
    rewards and collect rule: one robot's best return, a fleet's team optimum; NaN where the
    solver cannot answer. Cached per layout (:func:`solve`'s cache)."""
    try:
        return float(
            solve(
                layout or world.layout, world.rewards, collect=world.collect,
                capacity=world.capacity,
            ).total_return
        )  # fmt: skip
    except SolverError:
        return float("nan")


@lru_cache(maxsize=4096)
def _solve(
    layout: Layout, rewards: Rewards, max_states: int, collect: str = "step", capacity=None
) -> Solution:
    try:
        table = compile_transitions(
            layout, rewards, max_states=max_states, collect=collect, capacity=capacity
        )
    except StateSpaceTooLarge as error:
        raise SolverError(f"{error}; the exact solver does not search it") from None
    value, length = best_values(table)
    start = table.start
    if not np.isfinite(value[start]):
        raise SolverError(f"map {layout.name!r}: the goal cannot be reached")
    actions, state = [], start
    while True:
        action = _best_action(table, value, length, state)
        actions.append(action)
        if table.terminated[state, action]:
            break
        state = int(table.next_state[state, action])
    return Solution(
        actions=tuple(actions),
        steps=len(actions),
        total_return=float(value[start]),
        pieces=int(table.gathered[state]),
        n_pieces=layout.n_pieces,
        min_steps=min_steps_all_pieces(table),
    )


def _best_action(table: Transitions, value, length, state: int) -> int:
    q, q_len = continuation(table, value, length)
    best = q[state] == value[state]
    return int(np.flatnonzero(best & (q_len[state] == length[state]))[0])


def min_steps_all_pieces(table: Transitions) -> int:
    """Fewest steps from robot 0's start that collect every piece and reach the goal
    (the last time, with a capacity)."""
    full = table.layout.n_pieces
    seen = np.zeros(table.n_states, dtype=bool)
    frontier = np.array([table.start])
    seen[frontier] = True
    depth = 0
    while frontier.size:
        depth += 1
        done = table.terminated[frontier] & (table.gathered[frontier] == full)[:, None]
        if done.any():
            return depth
        nxt = table.next_state[frontier][~table.terminated[frontier]]
        nxt = np.unique(nxt[~seen[nxt]])
        seen[nxt] = True
        frontier = nxt
    raise SolverError(f"map {table.layout.name!r}: no path collects every piece")


class TaskResult(str, enum.Enum):
    """The classes of the thesis's Table 3.1."""

    FAILED = "failed"
    PARTIALLY = "partially performed"
    SUBOPTIMALLY = "suboptimally performed"
    OPTIMALLY = "optimally performed"
    #: Every piece delivered on a map too large for the exact solver: optimally or
    #: suboptimally, nobody can say (not a class of the thesis, whose maps are all solved).
    PERFORMED = "performed, optimum unknown"

    def __str__(self) -> str:
        return self.value


def classify(
    reached_goal: bool | Sequence[bool],
    pieces: int,
    steps: int,
    n_pieces: int,
    min_steps: int | None = None,
    *,
    team_return: float | None = None,
    optimum: float | FleetSolution | None = None,
    optimum_unknown: bool = False,
) -> TaskResult:
    """Table 3.1 for one episode.

    One robot (``reached_goal`` a bool, or a number taken as one): failed if the goal is not
    reached or reached with no piece, partially performed with some but not all pieces,
    suboptimally with all pieces in more than ``min_steps`` steps, optimally with all pieces
    in ``min_steps``. On a map beyond the exact solver (``optimum_unknown``, no
    ``min_steps``), all pieces is :attr:`TaskResult.PERFORMED`.

    A fleet (``reached_goal`` a sequence, one bool per robot; ``pieces`` delivered by the team,
    ``team_return`` the sum of the robots' returns, ``optimum`` the team optimum or its
    :class:`~warehouse.fleet_solver.FleetSolution`; ``steps`` is not used): failed if a robot
    never reaches the goal or no piece is delivered, partially performed with some pieces,
    suboptimally with all pieces and a lower return than the optimum, optimally with all
    pieces and the optimum (docs/RULES.md section 6.4). Against a solution that is not
    exact (a plan and a proven bound), all pieces with a return at the bound is optimally
    performed, below the plan suboptimally, and in between :attr:`TaskResult.PERFORMED`
    (the optimum unknown, as for one robot beyond the solver).
    """
    if np.ndim(reached_goal) == 1:  # one flag per robot
        return _classify_team(list(reached_goal), pieces, n_pieces, team_return, optimum)
    if min_steps is None and not optimum_unknown:
        raise TypeError("classify() of one robot needs min_steps (or optimum_unknown=True)")
    if not reached_goal or (pieces == 0 and n_pieces > 0):
        return TaskResult.FAILED
    if pieces < n_pieces:
        return TaskResult.PARTIALLY
    if min_steps is None:
        return TaskResult.PERFORMED
    return TaskResult.OPTIMALLY if steps <= min_steps else TaskResult.SUBOPTIMALLY


def _classify_team(reached, pieces, n_pieces, team_return, optimum) -> TaskResult:
    if team_return is None or optimum is None:
        raise TypeError("classify() of a fleet needs team_return= and optimum=")
    if not reached or not all(reached) or (pieces == 0 and n_pieces > 0):
        return TaskResult.FAILED
    if pieces < n_pieces:
        return TaskResult.PARTIALLY
    best, bound = (
        float(getattr(optimum, "total_return", optimum)),
        float(getattr(optimum, "bound", optimum)),
    )
    if team_return >= bound - 1e-9:
        return TaskResult.OPTIMALLY
    if team_return < best - 1e-9 or best >= bound - 1e-9:
        return TaskResult.SUBOPTIMALLY
    return TaskResult.PERFORMED  # between a plan and the bound: the optimum is unknown


def classify_episode(
    layout: Layout | str,
    reached_goal: bool | Sequence[bool],
    pieces: int,
    steps: int,
    *,
    team_return: float | None = None,
    n_robots: int | None = None,
    rewards: Rewards = Rewards(),
    collect: str = "step",
    capacity: int | None = None,
) -> TaskResult:
    """Table 3.1 for an episode on ``layout``, against the exact solver: the one grading
    entry of the package (the env's rollouts, the trainers' greedy episodes and evaluation).

    One robot (``reached_goal`` a bool, or a one-element sequence): the minimum is
    :attr:`Solution.min_steps` under ``rewards`` and ``collect``; on a map beyond the exact
    solver an episode with every piece is :attr:`TaskResult.PERFORMED`. A fleet (the map's
    robots, or ``n_robots``): ``reached_goal`` per robot and ``team_return``, graded against
    the team optimum under ``rewards``.
    """
    layout = load_map(layout)
    if n_robots is not None:
        layout = layout.with_robots(n_robots)
    if layout.n_robots == 1:
        reached = bool(reached_goal[0]) if np.ndim(reached_goal) == 1 else bool(reached_goal)
        try:
            min_steps = solve(layout, rewards, collect=collect, capacity=capacity).min_steps
        except SolverError:  # beyond the exact solver: graded without it
            min_steps = None
        return classify(reached, pieces, steps, layout.n_pieces, min_steps, optimum_unknown=True)
    return classify(
        reached_goal,
        pieces,
        steps,
        layout.n_pieces,
        team_return=team_return,
        optimum=solve(layout, rewards, collect=collect, capacity=capacity),
    )
