"""The stepper protocol: B worlds under the rules, behind every adapter (docs/DESIGN.md).

A :class:`Stepper` owns the state of B worlds and steps them; it never decides when a world
resets or which layout it plays (its callers do), and it has no PettingZoo, Gymnasium or torch
in it. Two faces, one protocol:

- the B-world face, numpy arrays with the batch first: :meth:`Stepper.reset`,
  :meth:`Stepper.step` -> :class:`~warehouse.types.StepOutcome` ``(B, n)``,
  :meth:`Stepper.observe` ``(B, n, D)``, :attr:`Stepper.state` and
  :meth:`Stepper.set_state` (snapshots); the vector env and the trainers' batched envs use it;
- the one-world face for B = 1, Python values: :meth:`Stepper.step_one` (per robot that was
  on the grid ``(reward, terminated, truncated, blocked, bumped, observation, info)``),
  :meth:`Stepper.observe_one` and :meth:`Stepper.info_one`, and :meth:`Stepper.step_solo` for
  one robot on the grid (its tuple alone); the PettingZoo env uses it, one code path for
  every implementation. The base class derives it from the B-world face; the
  fast implementations override it with lookups in Python lists and give the same values
  (tested).

Implementations: :class:`RulesStepper` (here: any B, each world its own layout, moving pieces,
both collect modes), :class:`warehouse.tables.TableStepper` (one robot per world over the
compiled single-robot tables) and :class:`warehouse.fleet_tables.FleetStepper` (one fleet
world in Python scalars). The step limit is :func:`warehouse.rules.truncates` in every one,
and every info dict is built by :func:`robot_info`.
"""

from __future__ import annotations

import abc
from typing import Any

import numpy as np

from . import rules
from .tables import compile_observations, compile_transitions
from .types import (
    ABSENT,
    DELIVERED,
    Layout,
    LayoutSet,
    ObservationConfig,
    Rewards,
    State,
    StepOutcome,
)

#: What the fleet lookups give a robot that was not on the grid (reward, flags).
IDLE = (0.0, False, False, False, False)


def robot_info(position: np.ndarray, carrying: int, blocked: int, bumped: int, steps: int):
    """The per-robot info dict of every adapter: ``position`` int64 (2,) (row, col), the ints
    ``carrying`` (pieces held), ``blocked`` and ``bumped`` (1 when the robot's last move was
    refused: by anything / by a wall or the border; callers pass ints) and ``steps`` (the
    world's step count)."""
    return {
        "position": position,
        "carrying": carrying,
        "blocked": blocked,
        "bumped": bumped,
        "steps": steps,
    }


class Stepper(abc.ABC):
    """B worlds of ``n_robots`` robots (see the module doc)."""

    batch: int
    n_robots: int
    #: The most pieces a robot carries (docs/RULES.md section 10.5), or None: unlimited.
    capacity: int | None = None

    @property
    def max_steps(self) -> int | None:
        """The step limit (truncation), or None. Setting it also sets ``_limit``,
        :func:`rules.step_limit`'s threshold, which the one-world lookups compare against."""
        return self._max_steps

    @max_steps.setter
    def max_steps(self, value: int | None) -> None:
        self._max_steps, self._limit = value, rules.step_limit(value)

    @abc.abstractmethod
    def reset(self, worlds: np.ndarray | None = None, layout_id: np.ndarray | None = None) -> None:
        """Start a new episode in ``worlds`` ((B,) bool; None: all), playing ``layout_id``."""

    @abc.abstractmethod
    def step(self, actions: np.ndarray, draws: np.ndarray | None = None) -> StepOutcome:
        """Step every world: ``actions`` (B, n) ints; inactive robots' entries are ignored."""

    @abc.abstractmethod
    def observe(self) -> np.ndarray:
        """(B, n, D) float32: every robot's observation."""

    @property
    @abc.abstractmethod
    def state(self) -> State:
        """The current state (treat as read-only; :meth:`State.copy` to keep it)."""

    @abc.abstractmethod
    def set_state(self, state: State) -> None:
        """Take over ``state`` (e.g. a snapshot's)."""

    def carrying(self) -> np.ndarray:
        """(B, n) int64: the pieces each robot holds (``state.carrying()``)."""
        return self.state.carrying()

    def motion_draws(self, rng: np.random.Generator) -> np.ndarray | None:
        """One world's draws for moving pieces from ``rng``; None when pieces do not move."""
        return None

    # -- the one-world face (B = 1) -------------------------------------------------------

    def step_one(self, actions: list[int], draws: np.ndarray | None = None) -> list:
        """Step world 0 with ``actions`` (n,) ints. Per robot that was on the grid before the
        step ``(reward, terminated, truncated, blocked, bumped, observation, info)`` as Python
        values (the observation a fresh (D,) float32 array, the info :func:`robot_info`'s);
        None for robots that were not."""
        active = self.state.active[0].tolist()
        out = self.step(np.array([actions], dtype=np.int64), draws)
        acted = [i for i, was in enumerate(active) if was]
        observations = iter(self.observe_one(acted))
        rows = zip(
            out.reward[0].tolist(),
            out.terminated[0].tolist(),
            out.truncated[0].tolist(),
            out.blocked[0].tolist(),
            out.bumped[0].tolist(),
        )
        results: list = []
        for i, (row, was) in enumerate(zip(rows, active)):
            if not was:
                results.append(None)
                continue
            info = self.info_one(i, row[3], row[4])
            results.append((*row, next(observations), info))
        return results

    def step_solo(self, action: int, draws: np.ndarray | None = None) -> tuple:
        """:meth:`step_one` of a one-robot world whose robot is on the grid: the robot's tuple
        alone (the table stepper writes it out; the PettingZoo env's one-robot hot path)."""
        return self.step_one([action], draws)[0]

    def observe_one(self, robots: list[int]) -> list[np.ndarray]:
        """Fresh (D,) float32 observations of world 0's ``robots``."""
        obs = self.observe()[0]
        return [obs[i].copy() for i in robots]

    def info_one(self, robot: int, blocked: bool, bumped: bool) -> dict[str, Any]:
        """:func:`robot_info` of world 0's ``robot`` (``blocked``/``bumped``: its last move)."""
        state = self.state
        carrying = int((state.owner[0] == robot).sum())
        info = robot_info(
            state.positions[0, robot].copy(),
            carrying,
            int(blocked),
            int(bumped),
            int(state.steps[0]),
        )
        if self.capacity is not None:  # what it has handed over already
            info["delivered"] = int((state.owner[0] == DELIVERED - robot).sum())
        return info


class RulesStepper(Stepper):
    """B worlds stepped by :func:`warehouse.rules.step`, each world a layout of a
    :class:`LayoutSet` (a fixed pool, or a set of one its caller replaces each episode);
    pieces padded to ``n_pieces`` slots (:data:`~warehouse.types.ABSENT` where a layout has
    fewer), so the observation's length is the same for every world and episode.

    Args:
        layouts: the layouts the worlds play (a :class:`LayoutSet`, or one :class:`Layout`).
        batch: B, the number of worlds.
        rewards: Eq. 3.1's terms.
        config: the observation settings.
        max_steps: the step limit (truncation), or None.
        collect: ``"step"`` or ``"action"``.
        piece_motion: the probability p that a piece in the world moves after a step.
        n_pieces: piece slots per world (at least the set's largest piece count).
        capacity: the most pieces a robot carries, or None (docs/RULES.md section 10.5).
    """

    def __init__(
        self,
        layouts: LayoutSet | Layout,
        batch: int,
        rewards: Rewards,
        config: ObservationConfig,
        max_steps: int | None,
        collect: str = "step",
        piece_motion: float = 0.0,
        n_pieces: int | None = None,
        capacity: int | None = None,
    ) -> None:
        self.batch, self.rewards, self.config = batch, rewards, config
        self.capacity = capacity
        self.max_steps, self.collect, self.piece_motion = max_steps, collect, piece_motion
        # One layout with its own pieces, lying still: the rules' static path (no piece
        # cells, no layout ids in the state); anything else plays a LayoutSet.
        self._static = (
            isinstance(layouts, Layout)
            and (n_pieces or 0) <= layouts.n_pieces
            and piece_motion <= 0
        )
        self.layouts = layouts if isinstance(layouts, LayoutSet) else LayoutSet([layouts])
        self._rules_layout = layouts if self._static else self.layouts
        self.n_pieces = max(self.layouts.n_pieces, n_pieces or 0)
        self.n_robots = self.layouts.n_robots
        self._state = self._fresh(np.zeros(batch, dtype=np.int64))

    @property
    def state(self) -> State:
        return self._state

    def _fresh(self, layout_id: np.ndarray) -> State:
        trail = self.config.trail
        if self._static:
            return rules.initial_state(self._rules_layout, len(layout_id), trail=trail)
        state = rules.initial_state(self.layouts, layout_id=layout_id, trail=trail)
        pad = self.n_pieces - state.owner.shape[1]
        if pad:
            state.owner = np.pad(state.owner, ((0, 0), (0, pad)), constant_values=ABSENT)
            state.pieces = np.pad(state.pieces, ((0, 0), (0, pad), (0, 0)))
        return state

    def reset(self, worlds: np.ndarray | None = None, layout_id: np.ndarray | None = None) -> None:
        """Start a new episode in the worlds ``worlds`` ((B,) bool; None: all), playing
        ``layout_id`` ((B,) ints into the layouts; None: layout 0)."""
        ids = np.zeros(self.batch, np.int64) if layout_id is None else np.asarray(layout_id)
        if worlds is None:
            self._state = self._fresh(ids.astype(np.int64))
            return
        state, w = self._state, np.flatnonzero(worlds)
        fresh = self._fresh(ids[w].astype(np.int64))
        state.positions[w] = fresh.positions
        state.owner[w] = fresh.owner
        state.active[w] = fresh.active
        state.steps[w] = 0
        if state.trail is not None:
            state.trail[w] = -1
        if not self._static:
            state.pieces[w] = fresh.pieces
            state.layout_id[w] = fresh.layout_id

    def step(self, actions: np.ndarray, draws: np.ndarray | None = None) -> StepOutcome:
        """One step of every world: ``actions`` (B, n) ints, inactive robots' ignored;
        ``draws`` (B, P, 2) floats in [0, 1) for the moving pieces (:func:`rules.move_pieces`;
        needed when ``piece_motion > 0``; ``draws[b, :, 0] = 1`` keeps world b's pieces)."""
        self._state, outcome = rules.step(
            self._rules_layout, self._state, actions, self.rewards, self.max_steps, self.collect,
            self.capacity,
        )  # fmt: skip
        if self.piece_motion > 0:
            self._state = rules.move_pieces(self.layouts, self._state, self.piece_motion, draws)
        return outcome

    def motion_draws(self, rng: np.random.Generator) -> np.ndarray | None:
        """One world's draws for :meth:`step` from ``rng``, (1, P, 2); None without motion."""
        if self.piece_motion <= 0:
            return None
        return rng.random((1, self.n_pieces, 2))

    def observe(self) -> np.ndarray:
        """(B, n, D) float32: every robot's observation."""
        return rules.observe(self._rules_layout, self._state, self.config)

    def layout_of(self, world: int) -> Layout:
        """The layout world ``world`` plays."""
        if self._static:
            return self._rules_layout
        return self.layouts[int(self._state.layout_id[world])]

    def set_state(self, state: State) -> None:
        """Take over ``state`` (a snapshot's), padded to the stepper's piece slots."""
        state = state.copy()
        if self._static:
            self._state = state
            return
        if state.layout_id is None:
            state.layout_id = np.zeros(len(state.steps), dtype=np.int64)
        if state.pieces is None:
            cells = [self.layouts[int(i)].pieces for i in state.layout_id]
            width = state.owner.shape[1]
            state.pieces = np.zeros((len(cells), width, 2), dtype=np.int64)
            for b, one in enumerate(cells):
                if one:
                    state.pieces[b, : len(one)] = one
        pad = self.n_pieces - state.owner.shape[1]
        if pad > 0:
            state.owner = np.pad(state.owner, ((0, 0), (0, pad)), constant_values=ABSENT)
            state.pieces = np.pad(state.pieces, ((0, 0), (0, pad), (0, 0)))
        self._state = state


class TableStepper(Stepper):
    """B one-robot worlds stepped by one gather in the compiled single-robot tables
    (:mod:`warehouse.tables`, tabulated from :func:`warehouse.rules.step`).

    World ``b`` plays ``worlds[b] = (layout, observation settings)``; tables of equal settings
    are shared and concatenated with offsets, observations zero-padded to the widest world.
    A world's state is its table index (:meth:`Transitions.state_index`), its step count and
    whether its robot is still on the grid. For B = 1 the one-world face reads Python lists.
    """

    def __init__(
        self,
        worlds: list[tuple[Layout, ObservationConfig]],
        rewards: Rewards,
        max_steps: int | None,
        collect: str = "step",
    ) -> None:
        self.batch, self.n_robots = len(worlds), 1
        self.max_steps, self.collect = max_steps, collect
        cache: dict = {}
        per_world, total = [], 0
        for layout, config in worlds:
            if layout.n_robots != 1:
                raise ValueError(f"the table stepper steps one robot; {layout.name} has more")
            if config.trail:
                raise ValueError("the compiled tables show no trail layer; step the rules")
            key = (layout, config)
            if key not in cache:
                table = compile_transitions(layout, rewards, collect=collect)
                cache[key] = (table, compile_observations(layout, config), total)
                total += table.n_states
            per_world.append(cache[key])
        unique = sorted({id(v): v for v in cache.values()}.values(), key=lambda v: v[2])
        self.tables = [table for table, _, _ in per_world]
        self.offsets = np.array([offset for _, _, offset in per_world], dtype=np.int64)
        self.obs_widths = [obs.shape[1] for _, obs, _ in per_world]
        self.n_pieces = max(table.layout.n_pieces for table in self.tables)
        self._obs = np.zeros((total, max(self.obs_widths)), dtype=np.float32)
        columns: dict[str, list[np.ndarray]] = {
            k: [] for k in ("next", "rew", "term", "blk", "col")
        }
        position, owner = [], []
        for table, observations, offset in unique:
            self._obs[offset : offset + table.n_states, : observations.shape[1]] = observations
            columns["next"].append(table.next_state + offset)
            columns["rew"].append(table.reward)
            columns["term"].append(table.terminated)
            columns["blk"].append(table.blocked)
            columns["col"].append(table.collected)
            position.append(table.position)
            bits = (table.mask[:, None] >> np.arange(self.n_pieces)) & 1
            held = np.where(bits == 1, 0, -1)
            held[:, table.layout.n_pieces :] = ABSENT
            owner.append(held)
        self._next, self._reward, self._terminated, self._blocked, self._collected = (
            np.concatenate(columns[k]) for k in ("next", "rew", "term", "blk", "col")
        )
        self._position, self._owner = np.concatenate(position), np.concatenate(owner)
        self._carried = (self._owner == 0).sum(axis=1)  # (S,) int64: pieces held per state
        self._start = np.array([t.start for t in self.tables], dtype=np.int64) + self.offsets
        self.index = self._start.copy()  # (B,) table index of each world's state
        self.steps = np.zeros(self.batch, dtype=np.int64)
        self.active = np.ones(self.batch, dtype=bool)
        self._scalars()
        self._n_actions = self._next.shape[1]
        if self.batch == 1:  # the one-world face: scalar lookups in lists beat numpy indexing
            self._moves = list(
                zip(
                    self._next.ravel().tolist(),
                    self._reward.ravel().tolist(),
                    self._terminated.ravel().tolist(),
                    self._blocked.astype(np.int64).ravel().tolist(),  # 0/1: the infos' ints
                )
            )
            self._obs_rows = list(self._obs)
            self._positions = list(self._position)
            self._carrying = self._carried.tolist()
        self._cached: tuple | None = None

    # -- the B-world face -------------------------------------------------------------------

    def reset(self, worlds: np.ndarray | None = None, layout_id: np.ndarray | None = None) -> None:
        if worlds is None:
            self.index, self.steps = self._start.copy(), np.zeros(self.batch, dtype=np.int64)
            self.active = np.ones(self.batch, dtype=bool)
        else:
            self._arrays()
            w = np.asarray(worlds, dtype=bool)
            self.index = np.where(w, self._start, self.index)
            self.steps = np.where(w, 0, self.steps)
            self.active = self.active | w
        self._scalars()

    def step(self, actions: np.ndarray, draws: np.ndarray | None = None) -> StepOutcome:
        self._arrays()
        actions = rules._checked_actions(actions, self.active[:, None], self._n_actions)[:, 0]
        s, on = self.index, self.active
        terminated = self._terminated[s, actions] & on
        truncated = on & ~terminated & rules.truncates(self.steps + 1, self.max_steps)
        blocked = self._blocked[s, actions] & on
        outcome = StepOutcome(
            reward=np.where(on, self._reward[s, actions], 0.0).astype(np.float32)[:, None],
            terminated=terminated[:, None],
            truncated=truncated[:, None],
            blocked=blocked[:, None],
            bumped=blocked[:, None],
            collected=(self._collected[s, actions] & on)[:, None],
        )
        self.index = np.where(on, self._next[s, actions], s)
        self.steps = self.steps + 1
        self.active = on & ~terminated & ~truncated
        self._scalars()
        return outcome

    def observe(self) -> np.ndarray:
        self._arrays()
        return self._obs[self.index][:, None, :]

    def carrying(self) -> np.ndarray:
        """(B, 1) int64: the pieces each world's robot holds (one gather)."""
        self._arrays()
        return self._carried[self.index][:, None]

    def restore_indices(self, index: np.ndarray, steps: np.ndarray) -> None:
        """Take over table indices (B,) and step counts (B,), every robot on the grid (a
        batched engine's checkpoint)."""
        self.index = np.asarray(index, dtype=np.int64).copy()
        self.steps = np.asarray(steps, dtype=np.int64).copy()
        self.active = np.ones(self.batch, dtype=bool)
        self._scalars()

    @property
    def state(self) -> State:
        self._arrays()
        key = (self.index.tobytes(), self.steps.tobytes(), self.active.tobytes())
        if self._cached is None or self._cached[0] != key:
            state = State(
                positions=self._position[self.index][:, None, :].copy(),
                owner=self._owner[self.index].copy(),
                active=self.active[:, None].copy(),
                steps=self.steps.copy(),
            )
            self._cached = (key, state)
        return self._cached[1]

    def set_state(self, state: State) -> None:
        index = []
        for b, table in enumerate(self.tables):
            row, col = state.positions[b, 0].tolist()
            taken = state.owner[b, : table.layout.n_pieces] >= 0
            mask = int((taken.astype(np.int64) << np.arange(len(taken))).sum())
            index.append(table.state_index(row, col, mask) + int(self.offsets[b]))
        self.index = np.array(index, dtype=np.int64)
        self.steps = state.steps.astype(np.int64).copy()
        self.active = state.active[:, 0].copy()
        self._scalars()

    # -- the one-world face ----------------------------------------------------------------
    # For B = 1 world 0's state lives in the Python ints ``_s``, ``_t`` and the bool ``_on``;
    # the arrays ``index``, ``steps``, ``active`` are brought in step by ``_arrays`` and
    # ``_scalars`` around every B-world call.

    def _scalars(self) -> None:
        self._s, self._t, self._on = int(self.index[0]), int(self.steps[0]), bool(self.active[0])

    def _arrays(self) -> None:
        if self.batch == 1:
            self.index[0], self.steps[0], self.active[0] = self._s, self._t, self._on

    def step_one(self, actions: list[int], draws: np.ndarray | None = None) -> list:
        if not self._on:
            return [None]
        return [self.step_solo(actions[0])]

    def step_solo(self, a: int, draws: np.ndarray | None = None) -> tuple:
        # Stepper.step_solo written out: a lookup in Python lists, no arrays
        n_act = self._n_actions
        if a.__class__ is not int or not 0 <= a < n_act:
            rules._checked_actions(np.array([[a]]), np.ones((1, 1), bool), n_act)
        s2, reward, terminated, blocked = self._moves[self._s * n_act + a]
        self._t = steps = self._t + 1
        self._s = s2
        # the step limit is rules.step_limit's threshold (the one home of the rule)
        if terminated:
            truncated = self._on = False
        elif steps >= self._limit:
            truncated, self._on = True, False
        else:
            truncated = False
        # robot_info's dict, written out (the keys are checked against robot_info's in
        # tests/world/test_stepper.py)
        info = {
            "position": self._positions[s2].copy(),
            "carrying": self._carrying[s2],
            "blocked": blocked,
            "bumped": blocked,
            "steps": steps,
        }
        return reward, terminated, truncated, blocked, blocked, self._obs_rows[s2].copy(), info

    def observe_one(self, robots: list[int]) -> list[np.ndarray]:
        row = self._obs_rows[self._s]
        return [row.copy() for _ in robots]

    def info_one(self, robot: int, blocked: bool, bumped: bool) -> dict[str, Any]:
        s = self._s
        return robot_info(
            self._positions[s].copy(), self._carrying[s], int(blocked), int(bumped), self._t
        )
