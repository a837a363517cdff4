"""The discount's ceiling: what the gamma-discounted optimal policy earns, undiscounted.

An agent that maximises the discounted return ``sum_t gamma^t r_t`` cannot do better, in the
undiscounted return of Table 3.1, than the policy that is *exactly* optimal for that discount.
With gamma = 0.95 that policy skips far pieces on larger maps (on ``warehouse_10x12`` it
delivers 4 of 5 pieces), so a shortfall there is the objective's, not the learner's.
``gamma_ceiling`` finds that policy by value iteration over the compiled single-robot table
(:mod:`warehouse.tables`, the rules themselves), plays it from the start and grades the
episode by Table 3.1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fleet_ceiling import FleetCeiling, fleet_gamma_ceiling
from .maps import load_map
from .solver import MAX_SOLVER_STATES, SolverError, TaskResult, classify, solve, world_problem
from .tables import StateSpaceTooLarge, compile_transitions
from .types import Layout, Rewards
from .values import TOLERANCE, optimal_action_values
from .world import World


@dataclass(frozen=True)
class Ceiling:
    """The greedy episode of the gamma-optimal policy, in undiscounted terms."""

    gamma: float
    total_return: float
    steps: int
    pieces: int
    reached_goal: bool
    result: TaskResult

    def as_dict(self) -> dict:
        return {
            "gamma": self.gamma,
            "return": self.total_return,
            "steps": self.steps,
            "pieces": self.pieces,
            "result": self.result.value,
        }


def gamma_ceiling(
    layout: Layout | str | World,
    gamma: float,
    rewards: Rewards = Rewards(),
    max_steps: int = 500,
    max_states: int = MAX_SOLVER_STATES,
    collect: str = "step",
    capacity: int | None = None,
) -> Ceiling | FleetCeiling:
    """The ceiling of discount ``gamma`` (in (0, 1]) for the robots of ``layout`` (a map, or a
    :class:`~warehouse.World` of one map, whose rewards, step limit and collect rule count; under
    the collect mode ``collect``): for one robot a :class:`Ceiling`, for a fleet the joint
    plan best for the discounted team return (:mod:`warehouse.fleet_ceiling`, a
    :class:`~warehouse.fleet_ceiling.FleetCeiling`; ``steps`` is its makespan).

    Ties between actions of equal discounted value go to the lowest action, as an argmax does
    (a fleet's ties keep the team optimum's plan). Raises
    :class:`~warehouse.solver.SolverError` for a state space beyond ``max_states`` (for a
    fleet: joint states in one step of its search), or a gamma outside (0, 1].
    """
    if isinstance(layout, World):  # its layout, rewards, step limit and collect rule
        if max_steps != 500:
            raise SolverError("give a World or max_steps=, not both")
        max_steps = layout.max_steps
        layout, rewards, collect, capacity = world_problem(layout, rewards, collect, capacity)
    layout = load_map(layout)
    if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0 < gamma <= 1:
        raise SolverError(f"gamma must be a number in (0, 1], got {gamma!r}")
    if layout.n_robots != 1:  # the team's: the joint plan best for the discounted team return
        return fleet_gamma_ceiling(
            layout, gamma, rewards, max_steps, max_states, collect, capacity=capacity
        )
    optimum = solve(layout, rewards, max_states, collect=collect, capacity=capacity)
    try:
        table = compile_transitions(
            layout, rewards, max_states=max_states, collect=collect, capacity=capacity
        )
    except StateSpaceTooLarge as error:
        raise SolverError(f"{error}; the ceiling is not computed") from None
    if gamma == 1:  # the undiscounted optimum itself
        return Ceiling(1.0, optimum.total_return, optimum.steps, optimum.pieces, True,
                       classify(True, optimum.pieces, optimum.steps, layout.n_pieces,
                                optimum.min_steps))  # fmt: skip
    q = optimal_action_values(table, float(gamma))
    state, total, steps, reached = table.start, 0.0, 0, False
    while steps < max_steps and not reached:
        action = int(np.argmax(q[state] >= q[state].max() - TOLERANCE))
        total += float(table.reward[state, action])
        reached = bool(table.terminated[state, action])
        state = int(table.next_state[state, action])
        steps += 1
    pieces = int(table.gathered[state])
    result = classify(reached, pieces, steps, layout.n_pieces, optimum.min_steps)
    return Ceiling(float(gamma), total, steps, pieces, reached, result)


__all__ = ["Ceiling", "gamma_ceiling", "optimal_action_values"]
