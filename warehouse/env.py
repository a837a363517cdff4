"""The PettingZoo adapter: a thin stateful shell over :mod:`warehouse.rules`.

The rules, rewards and observation it serves are stated in docs/RULES.md.

| | |
|---|---|
| Agents | ``robot_0 ... robot_{n-1}``, robots numbered row-major by their ``S`` cell |
| Actions | ``Discrete(N_ACTIONS)``, N_ACTIONS = 4: :class:`Action` 0 up, 1 down, 2 left, 3 right |
| Observations | ``Box(0, 1, (D,), float32)``, ``D = L k^2 + n_pieces + 2``, L = 3 (4 in fleets) |
| Rewards | Eq. 3.1: +100 per piece collected, +100 per piece delivered, -10 bump, -1 per step |
| Terminated | the robot entered the goal |
| Truncated | ``max_steps`` steps without reaching the goal |
| Infos | ``position`` (int64 (2,)); ints ``carrying``, ``blocked``, ``bumped``, ``steps`` |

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
from .types import N_ACTIONS, Layout, ObservationConfig, Rewards, State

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
            raise ValueError(
                f"render_mode must be one of {RENDER_MODES} or None, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.possible_agents = [f"robot_{i}" for i in range(layout.n_robots)]
        self._index = {name: i for i, name in enumerate(self.possible_agents)}
        self.agents: list[str] = []
        size = self.obs_config.size(layout)
        # One space object per robot, returned on every call.
        self.observation_spaces = {
            a: spaces.Box(0.0, 1.0, (size,), np.float32) for a in self.possible_agents
        }
        self.action_spaces = {a: spaces.Discrete(N_ACTIONS) for a in self.possible_agents}
        self.backend = _choose_backend(backend, layout)
        if self.backend == "table":
            self._setup_tables()
        self._agent0 = self.possible_agents[0]
        self._state: State | None = None
        self._started = False
        self._pending_snapshot: dict | None = None
        self._viewer = None

    def _setup_tables(self) -> None:
        """Python lists of the compiled tables: scalar lookups in lists beat numpy indexing."""
        table = compile_transitions(self.layout, self.rewards)
        self._table = table
        self._moves = list(
            zip(
                table.next_state.ravel().tolist(),
                table.reward.ravel().tolist(),
                table.terminated.ravel().tolist(),
                table.blocked.ravel().tolist(),
            )
        )
        self._obs_rows = list(compile_observations(self.layout, self.obs_config))
        self._positions = list(table.position)
        self._carrying = table.carrying.tolist()

    # -- PettingZoo API ---------------------------------------------------------------------

    def observation_space(self, agent: str) -> spaces.Box:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Discrete:
        return self.action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``options={"snapshot": s}`` (or a pending
        :meth:`restore_on_next_reset`) continues the episode captured by :meth:`snapshot`."""
        if seed is not None:
            for i, agent in enumerate(self.possible_agents):
                self.action_spaces[agent].seed(seed + i)
                self.observation_spaces[agent].seed(seed + i)
        snapshot = (options or {}).get("snapshot") or self._pending_snapshot
        if snapshot is not None and any(snapshot["active"]):
            return self._restore(snapshot)
        n = self.layout.n_robots
        self._blocked = np.zeros(n, dtype=bool)
        self._bumped = np.zeros(n, dtype=bool)
        self._returns = np.zeros(n)
        self.agents = list(self.possible_agents)
        if self.backend == "table":
            self._s, self._t, self._done = self._table.start, 0, False
            self._state = None
            observations = {self._agent0: self._obs_rows[self._s].copy()}
        else:
            self._state = rules.initial_state(self.layout)
            observations = self._rule_observations(self.possible_agents)
        self._started = True
        infos = {agent: self._info(i) for i, agent in enumerate(self.possible_agents)}
        if self.render_mode == "human":
            self.render()
        return observations, infos

    def snapshot(self) -> dict[str, Any]:
        """The episode in progress as plain data (lists and numbers), e.g. for a checkpoint."""
        if not self._started:
            raise RuntimeError("call reset() first")
        state = self._current_state()
        return {
            "positions": state.positions[0].tolist(),
            "owner": state.owner[0].tolist(),
            "active": state.active[0].tolist(),
            "steps": int(state.steps[0]),
            "blocked": self._blocked.tolist(),
            "bumped": self._bumped.tolist(),
            "returns": self._returns.tolist(),
        }

    def restore_on_next_reset(self, snapshot: dict[str, Any]) -> None:
        """Make ``reset()`` continue ``snapshot`` instead of starting afresh, until the next
        ``step()`` (for callers such as TorchRL collectors, which reset without options and
        may reset more than once before stepping)."""
        self._pending_snapshot = snapshot

    def _restore(self, snap: dict[str, Any]):
        n = self.layout.n_robots
        state = State(
            positions=np.array([snap["positions"]], dtype=np.int64).reshape(1, n, 2),
            owner=np.array([snap["owner"]], dtype=np.int64).reshape(1, self.layout.n_pieces),
            active=np.array([snap["active"]], dtype=bool).reshape(1, n),
            steps=np.array([snap["steps"]], dtype=np.int64),
        )
        self._blocked = np.array(snap["blocked"], dtype=bool)
        self._bumped = np.array(snap["bumped"], dtype=bool)
        self._returns = np.array(snap["returns"], dtype=float)
        self.agents = [a for i, a in enumerate(self.possible_agents) if state.active[0, i]]
        self._started = True
        if self.backend == "table":
            row, col = state.positions[0, 0]
            mask = int(((state.owner[0] != -1) << np.arange(self.layout.n_pieces)).sum())
            self._s = self._table.state_index(int(row), int(col), mask)
            self._t, self._done, self._state = int(state.steps[0]), False, None
            observations = {self._agent0: self._obs_rows[self._s].copy()}
        else:
            self._state = state
            observations = self._rule_observations(self.agents)
        infos = {agent: self._info(self._index[agent]) for agent in self.agents}
        return observations, infos

    def step(self, actions: dict[str, Any]):
        self._pending_snapshot = None
        if not self.agents:
            if not self._started:
                raise RuntimeError("call reset() before step()")
            raise RuntimeError("the episode is over; call reset() before step()")
        if self.backend == "table":
            result = self._step_table(actions)
        else:
            result = self._step_rules(actions)
        if self.render_mode == "human":
            self.render()
        return result

    def _step_table(self, actions: dict[str, Any]):
        """One robot through the compiled tables: a lookup per step, no array arithmetic."""
        agent = self._agent0
        if actions.__class__ is not dict or len(actions) != 1 or agent not in actions:
            _check_actions(actions, self._index, self.agents)  # raises with the reason
        action = actions[agent]
        if action.__class__ is not int or not 0 <= action < N_ACTIONS:
            action = _action_value(agent, action)  # numpy integers, Action members, errors
        s2, reward, terminated, blocked = self._moves[self._s * N_ACTIONS + action]
        self._t += 1
        truncated = not terminated and self._t >= self.max_steps
        self._s = s2
        self._blocked[0] = self._bumped[0] = blocked
        self._returns[0] += reward
        if terminated or truncated:
            self.agents = []
            self._done = True
        info = {
            "position": self._positions[s2].copy(),
            "carrying": self._carrying[s2],
            "blocked": int(blocked),
            "bumped": int(blocked),
            "steps": self._t,
        }
        return (
            {agent: self._obs_rows[s2].copy()},
            {agent: reward},
            {agent: terminated},
            {agent: truncated},
            {agent: info},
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
        live = self.agents
        observations = self._rule_observations(live)
        rewards, terminations, truncations, infos = {}, {}, {}, {}
        for agent in live:
            i = self._index[agent]
            rewards[agent] = float(outcome.reward[0, i])
            terminations[agent] = bool(outcome.terminated[0, i])
            truncations[agent] = bool(outcome.truncated[0, i])
            infos[agent] = self._info(i)
        self.agents = [a for a in live if self._state.active[0, self._index[a]]]
        return observations, rewards, terminations, truncations, infos

    def _rule_observations(self, agents: list[str]) -> dict[str, np.ndarray]:
        obs = rules.observe(self.layout, self._state, self.obs_config)[0]
        return {agent: obs[self._index[agent]] for agent in agents}

    def _info(self, i: int) -> dict[str, Any]:
        state = self._current_state()
        return {
            "position": state.positions[0, i].copy(),
            "carrying": int((state.owner[0] == i).sum()),
            "blocked": int(self._blocked[i]),
            "bumped": int(self._bumped[i]),
            "steps": int(state.steps[0]),
        }

    def _current_state(self) -> State:
        if (
            self.backend == "rules"
            or self._state is not None
            and self._state_key == (self._s, self._t, self._done)
        ):
            return self._state
        table = self._table
        state = table.states_at(np.array([self._s]))
        state.steps[0] = self._t
        state.active[0, 0] = not self._done
        self._state, self._state_key = state, (self._s, self._t, self._done)
        return state

    # -- state access and rendering ---------------------------------------------------------

    @property
    def state_arrays(self) -> State:
        """A copy of the current world state (batch of one)."""
        if not self._started:
            raise RuntimeError("call reset() first")
        return self._current_state().copy()

    @property
    def episode_returns(self) -> dict[str, float]:
        """Undiscounted return of each robot so far in this episode."""
        return {a: float(self._returns[i]) for i, a in enumerate(self.possible_agents)}

    def state(self) -> np.ndarray:
        """A global view for centralised critics: every robot's observation, concatenated."""
        obs = rules.observe(self.layout, self._current_state(), self.obs_config)[0]
        return obs.reshape(-1)

    def render(self):
        if self.render_mode is None:
            import gymnasium

            gymnasium.logger.warn("render() called without a render_mode; pass render_mode=...")
            return None
        from . import render

        if not self._started:
            raise RuntimeError("call reset() before render()")
        state = self._current_state()
        if self.render_mode == "ansi":
            return render.to_ansi(self.layout, state)
        frame = render.to_rgb(self.layout, state)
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
        raise ValueError(
            f"actions must be a dict from robot name to action, got {type(actions).__name__}"
        )
    chosen = np.zeros(len(index), dtype=np.int64)
    for agent in actions:
        if agent not in index:
            raise ValueError(f"unknown robot {agent!r} (robots: {', '.join(index)})")
    for agent in live:  # robots that already finished are not looked at
        if agent not in actions:
            raise ValueError(f"no action for {agent}; every live robot needs one")
        chosen[index[agent]] = _action_value(agent, actions[agent])
    return chosen


def _action_value(agent: str, action: Any) -> int:
    """``action`` as a plain int in ``0..N_ACTIONS-1``: ints, :class:`Action` members, numpy
    integers and 0-d integer arrays are accepted; bools, floats and the rest raise."""
    if type(action) is int and 0 <= action < N_ACTIONS:
        return action
    try:
        if isinstance(action, (bool, np.bool_)) or np.ndim(action) != 0:
            raise TypeError
        value = operator.index(action.item() if isinstance(action, np.ndarray) else action)
    except TypeError:
        raise ValueError(
            f"invalid action {action!r} for {agent}: expected an integer 0..{N_ACTIONS - 1}"
        ) from None
    if not 0 <= value < N_ACTIONS:
        raise ValueError(
            f"invalid action {action!r} for {agent}: expected an integer 0..{N_ACTIONS - 1}"
        )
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
