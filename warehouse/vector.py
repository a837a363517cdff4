"""``warehouse.vector_env``: N worlds as one Gymnasium ``VectorEnv`` over the batched rules.

For PPO-style training with many envs (CleanRL, SB3 or PufferLib habits). The N worlds step
as one numpy computation (:class:`warehouse.stepper.RulesStepper`), with no torch and no
Python loop over the worlds, and follow Gymnasium's ``NEXT_STEP`` autoreset: the step after a
world's episode ends returns its reset observation with reward 0, ``terminated`` and
``truncated`` False, ignoring its action. It equals ``gymnasium.vector.SyncVectorEnv`` over
``PieceCollectEnv`` with the same arguments, step for step, when both are reset with the same
seed (world ``i`` is seeded ``seed + i``, as SyncVectorEnv seeds its envs):
``tests/world/test_vector.py``.

Layouts: with ``layouts=``, the levels a world can draw are generated once at construction,
a seeded pool of at most ``pool`` levels per split (a generator spec without ``:n`` is read as
``:n{pool}``, so a matching ``PieceCollectEnv`` must name that ``n``); every reset draws a
level from the world's own stream, as the single env does. Per-layout optima are computed on
request (:meth:`WarehouseVectorEnv.optimum`, cached), never on reset.

Shapes, one robot: observations ``(N, D)`` float32, rewards ``(N,)`` float32, terminated and
truncated ``(N,)`` bool, actions ``(N,)`` ints. A fleet of n robots: observations
``(N, n, D)``, rewards ``(N, n)``, actions ``(N, n)``; ``terminated[i]`` when every robot of
world i has finished and none was cut by the step limit, ``truncated[i]`` when the limit ended
it; a robot that finished earlier gets reward 0 and keeps its view from the goal. Infos:
``steps`` and ``carrying`` arrays (``(N,)`` / ``(N, n)``) and ``layout_id`` (the pool index).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .env import _probability, _rewards, _step_limit
from .layouts import SPLITS, GeneratorSource, LayoutSpec, layout_source
from .maps import load_map
from .solver import SolverError, solve
from .stepper import RulesStepper
from .types import (
    COLLECT_MODES,
    Layout,
    LayoutSet,
    ObservationConfig,
    Rewards,
    n_actions,
    observation_max_of,
)

#: Levels generated per split when a generator spec sets no ``:n``.
DEFAULT_POOL = 1024


class WarehouseVectorEnv(VectorEnv):
    """N warehouse worlds stepped together (see the module doc for shapes and autoreset)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(
        self,
        num_envs: int,
        map: str | Layout | None = None,
        vision: int = 3,
        max_steps: int | None = None,
        n_robots: int | None = None,
        rewards: Rewards | dict | None = None,
        pieces_array: bool = True,
        position: bool = True,
        layouts: LayoutSpec | None = None,
        split: str = "train",
        observation: str = "thesis",
        observation_max: tuple[int, int, int] | str | None = None,
        piece_motion: float = 0.0,
        collect: str = "step",
        pool: int = DEFAULT_POOL,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if collect not in COLLECT_MODES:
            raise ValueError(f"collect must be 'step' or 'action', got {collect!r}")
        if split not in SPLITS:
            raise ValueError(f"split must be 'train', 'validation' or 'test', got {split!r}")
        self.num_envs, self.split, self.collect = num_envs, split, collect
        self.piece_motion = _probability(piece_motion)
        self.rewards = _rewards(rewards)
        self.max_steps = _step_limit(max_steps, None)
        rows, cols, pieces = observation_max_of(observation_max)
        config = ObservationConfig(
            vision, bool(pieces_array), bool(position), observation, rows, cols, pieces
        )
        if layouts is not None:
            source = layout_source(layouts)
            if isinstance(source, GeneratorSource) and source.levels is None:
                source = replace(source, levels=pool)
            self.source = source
            levels = source.first(source.levels_in(split), split)
            slots = source.max_pieces
        else:
            layout = load_map("simple_3" if map is None else map)
            if n_robots is not None:
                layout = layout.with_robots(n_robots)
            self.source, levels, slots = None, [layout], layout.n_pieces
        for layout in levels:
            config.check(layout)
        self.pool = LayoutSet(levels)
        self.n_robots = self.pool.n_robots
        self._stepper = RulesStepper(
            self.pool, num_envs, self.rewards, config, self.max_steps, collect,
            self.piece_motion, slots,
        )  # fmt: skip
        width = config.size(self.pool, n_pieces=slots)
        shape = (width,) if self.n_robots == 1 else (self.n_robots, width)
        self.single_observation_space = spaces.Box(0.0, 1.0, shape, np.float32)
        self.single_action_space = (
            spaces.Discrete(n_actions(collect))
            if self.n_robots == 1
            else spaces.MultiDiscrete([n_actions(collect)] * self.n_robots)
        )
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rngs = [np.random.default_rng() for _ in range(num_envs)]
        self._autoreset = np.zeros(num_envs, dtype=bool)
        self._last_obs: np.ndarray | None = None

    # -- Gymnasium ------------------------------------------------------------------------

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        """Reset every world; ``seed`` seeds world i with ``seed + i`` (or ``seed[i]``)."""
        if seed is not None:
            seeds = (
                list(seed)
                if isinstance(seed, (list, tuple))
                else [seed + i for i in range(self.num_envs)]
            )
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed needs {self.num_envs} entries, got {len(seeds)}")
            self._rngs = [np.random.default_rng(s) for s in seeds]
            self.action_space.seed(seeds[0])
            self.observation_space.seed(seeds[0])
        everyone = np.ones(self.num_envs, dtype=bool)
        self._stepper.reset(None, self._draw_levels(everyone))
        self._autoreset[:] = False
        obs = self._observations(None)
        return obs, self._infos()

    def step(self, actions: Any):
        stepper = self._stepper
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(
                f"actions must have shape {self.action_space.shape}, got {actions.shape}"
            )
        restart = self._autoreset.copy()
        acting = actions.reshape(self.num_envs, self.n_robots)
        if restart.any():  # the NEXT_STEP autoreset: these worlds only reset
            acting = np.where(restart[:, None], 0, acting)
        before = stepper.state.active.copy()
        draws = self._motion_draws(~restart) if self.piece_motion > 0 else None
        outcome = stepper.step(acting, draws)
        after = stepper.state.active
        reward = np.where(before, outcome.reward, 0.0).astype(np.float32)
        ended = before.any(axis=1) & ~after.any(axis=1)
        truncated = ended & outcome.truncated.any(axis=1)
        terminated = ended & ~truncated
        if restart.any():
            stepper.reset(restart, self._draw_levels(restart))
            reward[restart] = 0.0
        self._autoreset = ended & ~restart
        obs = self._observations(before & ~restart[:, None])
        if self.n_robots == 1:
            reward = reward[:, 0]
        return obs, reward, terminated & ~restart, truncated & ~restart, self._infos()

    # -- the pieces -----------------------------------------------------------------------

    def _draw_levels(self, worlds: np.ndarray) -> np.ndarray:
        """Layout ids: a level from each chosen world's stream (as the single env draws)."""
        ids = self._stepper.state.layout_id.copy()
        count = len(self.pool)
        if self.source is None:
            return np.zeros(self.num_envs, dtype=np.int64)
        for i in np.flatnonzero(worlds):
            ids[i] = int(self._rngs[i].integers(count))
        return ids

    def _motion_draws(self, worlds: np.ndarray) -> np.ndarray:
        draws = np.ones((self.num_envs, self._stepper.n_pieces, 2))
        for i in np.flatnonzero(worlds):
            draws[i] = self._rngs[i].random((self._stepper.n_pieces, 2))
        return draws

    def _observations(self, moved: np.ndarray | None) -> np.ndarray:
        """(N, D) or (N, n, D); a finished robot keeps the view it had when it finished."""
        obs = self._stepper.observe()
        if self.n_robots > 1 and self._last_obs is not None and moved is not None:
            obs = np.where(moved[..., None], obs, self._last_obs)
        self._last_obs = obs
        return obs[:, 0] if self.n_robots == 1 else obs

    def _infos(self) -> dict[str, np.ndarray]:
        state = self._stepper.state
        carrying = state.carrying()
        return {
            "steps": state.steps.copy(),
            "carrying": carrying[:, 0] if self.n_robots == 1 else carrying,
            "layout_id": state.layout_id.copy(),
        }

    # -- layouts and their optima ----------------------------------------------------------

    def layout(self, world: int) -> Layout:
        """The layout world ``world`` plays now."""
        return self._stepper.layout_of(world)

    def optimum(self, world: int) -> float:
        """The exact optimum return of the layout world ``world`` plays (cached per layout;
        NaN where the solver cannot answer)."""
        try:
            return float(solve(self.layout(world), self.rewards, collect=self.collect).total_return)
        except SolverError:
            return float("nan")


def vector_env(num_envs: int, **kwargs: Any) -> WarehouseVectorEnv:
    """N warehouse worlds as one Gymnasium ``VectorEnv`` (:class:`WarehouseVectorEnv`);
    the keyword arguments are :func:`warehouse.parallel_env`'s, plus ``pool``."""
    return WarehouseVectorEnv(num_envs, **kwargs)


__all__ = ["DEFAULT_POOL", "WarehouseVectorEnv", "vector_env"]
