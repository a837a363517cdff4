"""The PettingZoo adapter: a thin stateful shell over :mod:`warehouse.rules`.

| | |
|---|---|
| Agents | ``robot_0 ... robot_{n-1}``, robots numbered row-major by their ``S`` cell |
| Actions | ``Discrete(4)``: 0 up, 1 down, 2 left, 3 right |
| Observations | ``Box(0, 1, (D,), float32)``, ``D = L k^2 + n_pieces + 2`` (L = 3, or 4 in a fleet) |
| Rewards | Eq. 3.1: +100 per piece collected, +100 per piece delivered, -10 bump, -1 per step |
| Terminated | the robot entered the goal |
| Truncated | ``max_steps`` steps without reaching the goal |
| Infos | ``position`` (int64 (2,) row, col), ``carrying`` (int), ``blocked`` (0/1), ``bumped`` (0/1) |

Arguments: ``map`` (bundled name, file path or Layout), ``vision`` (odd k or 0), ``max_steps``,
``render_mode`` (``"ansi"``, ``"rgb_array"``, ``"human"`` or None), ``n_robots`` (default: the
map's ``S`` count; see :meth:`Layout.with_robots`), ``rewards`` (a :class:`Rewards` or a dict of
its fields), ``pieces_array`` and ``position`` (observation switches), ``backend`` (``"auto"``,
``"table"`` or ``"rules"``: a single robot steps through compiled tables when the state space is
small; both give identical transitions).

The world is deterministic: ``reset(seed=s)`` seeds the action spaces' ``sample()`` and nothing
else, and global ``random``, ``numpy`` and ``torch`` seeds have no effect.

Example::

    >>> import warehouse
    >>> env = warehouse.parallel_env(map="simple_3")
    >>> obs, infos = env.reset(seed=0)
    >>> obs["robot_0"].shape
    (32,)
    >>> obs, rewards, terms, truncs, infos = env.step({"robot_0": warehouse.RIGHT})
    >>> float(rewards["robot_0"])
    -1.0
"""

from __future__ import annotations

import operator
from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from . import rules
from .maps import load_map
from .tables import MAX_TABLE_STATES, compile_observations, compile_transitions, n_states
from .types import Layout, ObservationConfig, Rewards, State

RENDER_MODES = ("ansi", "rgb_array", "human")


class WarehouseEnv(ParallelEnv):
    """The piece-collecting warehouse as a PettingZoo ``ParallelEnv`` (see the module doc)."""

    metadata = {
        "name": "warehouse_v0",
        "render_modes": list(RENDER_MODES),
        "render_fps": 4,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        map: str | Layout = "simple_3",  # noqa: A002 - the name users pass
        vision: int = 3,
        max_steps: int = 500,
        render_mode: str | None = None,
        n_robots: int | None = None,
        rewards: Rewards | dict | None = None,
        pieces_array: bool = True,
        position: bool = True,
        backend: str = "auto",
    ) -> None:
        layout = load_map(map)
        if n_robots is not None:
            layout = layout.with_robots(_positive_int("n_robots", n_robots))
        self.layout = layout
        self.max_steps = _positive_int("max_steps", max_steps)
        self.rewards = _rewards(rewards)
        self.obs_config = ObservationConfig(vision, bool(pieces_array), bool(position))
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}")
        self.render_mode = render_mode
        self.possible_agents = [f"robot_{i}" for i in range(layout.n_robots)]
        self._index = {name: i for i, name in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        size = self.obs_config.size(layout)
        # One space object per robot, returned on every call.
        self.observation_spaces = {
            a: spaces.Box(0.0, 1.0, (size,), np.float32) for a in self.possible_agents
        }
        self.action_spaces = {a: spaces.Discrete(4) for a in self.possible_agents}
        self.backend = _choose_backend(backend, layout)
        if self.backend == "table":
            self._table = compile_transitions(layout, self.rewards)
            self._obs_table = compile_observations(layout, self.obs_config)
        self._state: State | None = None
        self._viewer = None

    # -- PettingZoo API ---------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            for i, agent in enumerate(self.possible_agents):
                self.action_spaces[agent].seed(seed + i)
                self.observation_spaces[agent].seed(seed + i)
        self._state = rules.initial_state(self.layout)
        self._blocked = np.zeros(self.layout.n_robots, dtype=bool)
        self._bumped = np.zeros(self.layout.n_robots, dtype=bool)
        self._returns = np.zeros(self.layout.n_robots)
        self.agents = list(self.possible_agents)
        if self.backend == "table":
            self._s = self._table.start
        observations = self._observations()
        infos = {agent: self._info(i) for i, agent in enumerate(self.possible_agents)}
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def step(self, actions: dict[str, Any]):
        if self._state is None:
            raise RuntimeError("call reset() before step()")
        if not self.agents:
            raise RuntimeError("the episode is over; call reset() before step()")
        if self.backend == "table":
            result = self._step_table(actions)
        else:
            result = self._step_rules(actions)
        if self.render_mode == "human":
            self.render()
        return result

    def _step_table(self, actions: dict[str, Any]):
        (agent,) = self.possible_agents
        action = _check_actions(actions, self._index, self.agents)[0]
        table, s = self._table, self._s
        s2 = int(table.next_state[s, action])
        reward = float(table.reward[s, action])
        terminated = bool(table.terminated[s, action])
        steps = int(self._state.steps[0]) + 1
        truncated = not terminated and steps >= self.max_steps
        self._s = s2
        self._state.positions[0, 0] = table.position[s2]
        if table.collected[s, action]:
            piece = self.layout.piece_index[tuple(table.position[s2])]
            self._state.owner[0, piece] = 0
        self._state.steps[0] = steps
        self._state.active[0, 0] = not (terminated or truncated)
        self._blocked[0] = self._bumped[0] = table.blocked[s, action]
        self._returns[0] += reward
        observation = {agent: self._obs_table[s2].copy()}
        if terminated or truncated:
            self.agents = []
        return (
            observation,
            {agent: reward},
            {agent: terminated},
            {agent: truncated},
            {agent: self._info(0)},
        )

    def _step_rules(self, actions: dict[str, Any]):
        chosen = _check_actions(actions, self._index, self.agents)
        before = self._state.active[0].copy()
        self._state, outcome = rules.step(
            self.layout, self._state, chosen[None, :], self.rewards, self.max_steps
        )
        self._blocked = np.where(before, outcome.blocked[0], self._blocked)
        self._bumped = np.where(before, outcome.bumped[0], self._bumped)
        self._returns += outcome.reward[0]
        obs = rules.observe(self.layout, self._state, self.obs_config)[0]
        live = self.agents
        result = tuple({} for _ in range(5))
        for agent in live:
            i = self._index[agent]
            result[0][agent] = obs[i]
            result[1][agent] = float(outcome.reward[0, i])
            result[2][agent] = bool(outcome.terminated[0, i])
            result[3][agent] = bool(outcome.truncated[0, i])
            result[4][agent] = self._info(i)
        self.agents = [a for a in live if self._state.active[0, self._index[a]]]
        return result

    def _observations(self) -> dict[str, np.ndarray]:
        if self.backend == "table":
            return {self.possible_agents[0]: self._obs_table[self._s].copy()}
        obs = rules.observe(self.layout, self._state, self.obs_config)[0]
        return {agent: obs[i] for i, agent in enumerate(self.possible_agents)}

    def _info(self, i: int) -> dict[str, Any]:
        return {
            "position": self._state.positions[0, i].copy(),
            "carrying": int((self._state.owner[0] == i).sum()),
            "blocked": int(self._blocked[i]),
            "bumped": int(self._bumped[i]),
        }

    # -- state access and rendering ---------------------------------------------------------

    @property
    def state_arrays(self) -> State:
        """A copy of the current world state (batch of one)."""
        if self._state is None:
            raise RuntimeError("call reset() first")
        return self._state.copy()

    @property
    def episode_returns(self) -> dict[str, float]:
        """Undiscounted return of each robot so far in this episode."""
        return {a: float(self._returns[i]) for i, a in enumerate(self.possible_agents)}

    def state(self) -> np.ndarray:
        """A global view for centralised critics: every robot's observation, concatenated."""
        obs = rules.observe(self.layout, self._state, self.obs_config)[0]
        return obs.reshape(-1)

    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        from . import render

        if self._state is None:
            raise RuntimeError("call reset() before render()")
        if self.render_mode == "ansi":
            return render.to_ansi(self.layout, self._state)
        frame = render.to_rgb(self.layout, self._state)
        if self.render_mode == "rgb_array":
            return frame
        if self._viewer is None:
            self._viewer = render.Window(self.metadata["name"], self.metadata["render_fps"])
        self._viewer.show(frame)
        return None

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None


def _check_actions(actions: Any, index: dict[str, int], live: list[str]) -> np.ndarray:
    """Validate an action dict; returns (n_robots,) int64 with 0 for robots not acting."""
    if not isinstance(actions, dict):
        raise ValueError(f"actions must be a dict from robot name to action, got {type(actions).__name__}")
    chosen = np.zeros(len(index), dtype=np.int64)
    for agent, action in actions.items():
        i = index.get(agent)
        if i is None:
            raise ValueError(f"unknown robot {agent!r} (robots: {', '.join(index)})")
        value = _action_value(agent, action)
        chosen[i] = value
    for agent in live:
        if agent not in actions:
            raise ValueError(f"no action for {agent}; every live robot needs one")
    return chosen


def _action_value(agent: str, action: Any) -> int:
    if type(action) is int and 0 <= action < 4:
        return action
    try:
        if isinstance(action, (bool, np.bool_)) or np.ndim(action) != 0:
            raise TypeError
        value = operator.index(action.item() if isinstance(action, np.ndarray) else action)
    except TypeError:
        raise ValueError(
            f"invalid action {action!r} for {agent}: expected an integer 0..3"
        ) from None
    if not 0 <= value < 4:
        raise ValueError(f"invalid action {action!r} for {agent}: expected an integer 0..3")
    return value


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def _rewards(rewards: Rewards | dict | None) -> Rewards:
    if rewards is None:
        return Rewards()
    if isinstance(rewards, Rewards):
        return rewards
    if isinstance(rewards, dict):
        try:
            return Rewards(**rewards)
        except TypeError as error:
            raise ValueError(f"bad rewards {rewards!r}: {error}") from None
    raise ValueError(f"rewards must be a Rewards or a dict, got {type(rewards).__name__}")


def _choose_backend(backend: str, layout: Layout) -> str:
    small = layout.n_robots == 1 and n_states(layout) <= MAX_TABLE_STATES
    if backend == "auto":
        return "table" if small else "rules"
    if backend == "table" and not small:
        raise ValueError(
            f"backend 'table' needs one robot and at most {MAX_TABLE_STATES} states; "
            f"map {layout.name!r} has {layout.n_robots} robots and {n_states(layout)} states"
        )
    if backend not in ("table", "rules"):
        raise ValueError(f"backend must be 'auto', 'table' or 'rules', got {backend!r}")
    return backend


def parallel_env(**kwargs: Any) -> WarehouseEnv:
    """A :class:`WarehouseEnv` (PettingZoo Parallel API); keyword arguments as documented."""
    return WarehouseEnv(**kwargs)


def env(**kwargs: Any):
    """The same world under PettingZoo's AEC API (``parallel_to_aec`` of :func:`parallel_env`)."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(WarehouseEnv(**kwargs))
