"""``warehouse.vector_env``: N worlds as one Gymnasium ``VectorEnv`` over the batched rules.

For PPO-style training with many envs (CleanRL, SB3 or PufferLib habits). The N worlds step
as one numpy computation (:class:`warehouse.stepper.RulesStepper`), with no torch and no
Python loop over the worlds. It equals ``gymnasium.vector.SyncVectorEnv`` over
``PieceCollectEnv`` with the same arguments and the same ``autoreset_mode``, step for step
(observations, rewards, flags and infos with their ``_key`` masks), when both are reset with
the same seed (world ``i`` is seeded ``seed + i``, as SyncVectorEnv seeds its envs):
``tests/world/test_vector.py``.

Autoreset (``autoreset_mode``, Gymnasium's three):

- ``NEXT_STEP`` (the default, SyncVectorEnv's): the step after a world's episode ends returns
  its reset observation with reward 0, ``terminated`` and ``truncated`` False, ignoring its
  action.
- ``SAME_STEP`` (what TorchRL's ``GymWrapper`` asks for): a world whose episode ends in a step
  is reset in that step; the step returns the reset observation, and the ended episode's last
  observation and info in ``infos["final_obs"]`` (an object array, None elsewhere) and
  ``infos["final_info"]`` (masked by ``infos["_final_obs"]`` / ``["_final_info"]``).
- ``DISABLED``: nothing resets by itself; ``reset(options={"reset_mask": mask})`` resets the
  worlds of ``mask`` ((N,) bool) and leaves the others as they are. Stepping a world whose
  episode is over raises ``RuntimeError``.

Layouts: with ``layouts=``, every reset draws a level from the world's own stream exactly as
the single env does (any layout string: a generator spec with or without ``:n``, a list of
maps), so the vector env equals ``SyncVectorEnv`` over ``PieceCollectEnv`` with the same
layout string. A source of at most ``DEFAULT_POOL`` (1,024) levels is made once, as one
:class:`~warehouse.types.LayoutSet`; a larger one (a spec without ``:n``) plays each world's
level in its own slot of a :class:`~warehouse.types.LayoutSlots`, whose cells and views are
rewritten with the slot. ``pool=K`` instead cuts a generator spec
without ``:n`` to its first K levels per split (read as ``:nK``; a matching
``PieceCollectEnv`` must then name that ``n``).

Shapes, one robot: observations ``(N, D)`` float32, rewards ``(N,)`` float32, terminated and
truncated ``(N,)`` bool, actions ``(N,)`` ints. A fleet of n robots: observations
``(N, n, D)``, rewards ``(N, n)``, actions ``(N, n)``; ``terminated[i]`` when every robot of
world i has finished and none was cut by the step limit, ``truncated[i]`` when the limit ended
it; a robot that finished earlier gets reward 0 and keeps its view from the goal. Where
the source's layouts differ in robot count (``:r2-4``, docs/RULES.md section 10.7), n is the
most, and the robots a world's layout lacks are absent: zero observations, reward 0, actions
ignored; ``infos["robots"]`` ``(N,)`` gives each world's count.

Infos, as SyncVectorEnv batches the single env's, each key with its ``_key`` mask (True for
the worlds that report it: all of them, but for a masked reset): ``position`` int64
``(N, 2)``, ``carrying``, ``blocked``, ``bumped`` (1 when the last move was refused) and
``steps``, int64 ``(N,)`` (a fleet: ``(N, n, 2)`` and ``(N, n)``, ``steps`` ``(N,)``); with a
layout source ``level`` (the pool index); with ``layout_info=True`` ``layout`` (each world's
layout name, an object array) and ``optimum`` (its exact optimum, float64, computed once per
layout). ``level`` is the level of the split the world plays (the single env's ``level``).

Beyond Gymnasium's API: :meth:`WarehouseVectorEnv.layout` (the layout world i plays now),
:meth:`~WarehouseVectorEnv.optimum` (its exact optimum, cached) and ``world`` (the
:class:`warehouse.World` it plays).
"""

from __future__ import annotations

import enum
import inspect
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import VectorEnv
from gymnasium.vector.utils import batch_space

try:
    from gymnasium.vector import AutoresetMode
except ImportError:  # gymnasium < 1.1: ``import warehouse`` works, the vector env does not

    class AutoresetMode(enum.Enum):  # type: ignore[no-redef]
        """Gymnasium 1.1's ``AutoresetMode``, named here so this module imports."""

        NEXT_STEP = "NextStep"
        SAME_STEP = "SameStep"
        DISABLED = "Disabled"

    _OLD_GYMNASIUM = True
else:
    _OLD_GYMNASIUM = False

from .solver import optimum_of
from .stepper import RulesStepper
from .types import Layout, LayoutSet, LayoutSlots
from .world import compose_signature, world_of

#: The pool the vector env cut a generator spec without ``:n`` to before it drew every level
#: as the single env does (``pool=DEFAULT_POOL`` gives that behaviour back).
DEFAULT_POOL = 1024
#: Optima kept per vector env (layouts drawn from an unbounded spec rarely repeat).
_OPTIMA_KEPT = 4096
#: The modes :class:`WarehouseVectorEnv` takes (Gymnasium's ``AutoresetMode``).
AUTORESET_MODES = tuple(mode.value for mode in AutoresetMode)


class WarehouseVectorEnv(VectorEnv):
    """N warehouse worlds stepped together (see the module doc for shapes and autoreset)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        # The signature is VECTOR_SIGNATURE (below): num_envs, the world's arguments and
        # the vector env's own.
        if _OLD_GYMNASIUM:
            raise ImportError(
                f"warehouse.vector_env needs gymnasium >= 1.1 (its VectorEnv API and "
                f"AutoresetMode); this is gymnasium {gymnasium.__version__}. The single env "
                "(warehouse/PieceCollect-v2) and the PettingZoo env work with it"
            )
        bound = VECTOR_SIGNATURE.bind(None, *args, **kwargs).arguments
        own = {name: bound.get(name, VECTOR_OWN[name].default) for name in VECTOR_OWN}
        num_envs, pool = own["num_envs"], own["pool"]
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if pool is not None and (isinstance(pool, bool) or not isinstance(pool, int) or pool < 1):
            raise ValueError(f"pool must be None or a positive integer, got {pool!r}")
        mode = own["autoreset_mode"]
        try:
            mode = _autoreset_mode(mode)
        except (ValueError, TypeError):
            raise ValueError(
                f"autoreset_mode must be one of {', '.join(AUTORESET_MODES)} (or a "
                f"gymnasium.vector.AutoresetMode), got {mode!r}"
            ) from None
        world = world_of(bound, own["world"])
        self.world = world = world if pool is None else world.with_pool(pool)
        self.num_envs, self.split, self.collect = num_envs, world.split, world.collect
        self.autoreset_mode = mode
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.layout_info = bool(own["layout_info"])
        self.piece_motion, self.rewards, self.max_steps = (
            world.piece_motion, world.rewards, world.max_steps,
        )  # fmt: skip
        self.source = world.source
        if world.levels_in() <= DEFAULT_POOL:  # one map, a list, a spec of :n1024 or fewer:
            self.layouts: LayoutSet = LayoutSet(  # made once
                world.pool(world.levels_in()), world.n_robots
            )
        else:  # a slot per world, each episode's level put into it
            self.layouts = LayoutSlots(
                [world.level(0)] * num_envs, self.source.max_shape, world.max_pieces,
                world.n_robots,
            )  # fmt: skip
        self.n_robots = self.layouts.n_robots
        self._levels = np.zeros(num_envs, dtype=np.int64)
        self._stepper = RulesStepper(
            self.layouts, num_envs, self.rewards, world.observation, self.max_steps,
            world.collect, self.piece_motion, world.max_pieces, world.capacity,
        )  # fmt: skip
        width = world.observation.size(self.layouts, n_pieces=world.max_pieces)
        shape = (width,) if self.n_robots == 1 else (self.n_robots, width)
        self.single_observation_space = spaces.Box(0.0, 1.0, shape, np.float32)
        self.single_action_space = (
            spaces.Discrete(world.n_actions)
            if self.n_robots == 1
            else spaces.MultiDiscrete([world.n_actions] * self.n_robots)
        )
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._rngs = [np.random.default_rng() for _ in range(num_envs)]
        self._ended = np.zeros(num_envs, dtype=bool)  # the episode ended in the last step
        self._blocked = np.zeros((num_envs, self.n_robots), dtype=np.int64)
        self._bumped = np.zeros((num_envs, self.n_robots), dtype=np.int64)
        self._last_obs: np.ndarray | None = None
        self._optima: dict[Layout, float] = {}

    # -- Gymnasium ------------------------------------------------------------------------

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        """Reset every world, or those of ``options["reset_mask"]`` ((N,) bool); ``seed``
        seeds world i with ``seed + i`` (or ``seed[i]``; None entries keep their stream)."""
        mask = _reset_mask((options or {}).get("reset_mask"), self.num_envs)
        if seed is not None:
            seeds = (
                list(seed)
                if isinstance(seed, (list, tuple))
                else [seed + i for i in range(self.num_envs)]
            )
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed needs {self.num_envs} entries, got {len(seeds)}")
            for i in np.flatnonzero(mask):
                if seeds[i] is not None:
                    self._rngs[i] = np.random.default_rng(seeds[i])
            if mask.all():
                self.action_space.seed(seeds[0])
                self.observation_space.seed(seeds[0])
        self._reset_worlds(mask)
        self._ended[mask] = False
        obs = self._observations(np.repeat(~mask[:, None], self.n_robots, axis=1))
        return obs, self._infos(mask)

    def step(self, actions: Any):
        stepper = self._stepper
        actions = np.asarray(actions)
        if actions.shape != self.action_space.shape:
            raise ValueError(
                f"actions must have shape {self.action_space.shape}, got {actions.shape}"
            )
        mode = self.autoreset_mode
        restart = self._ended.copy() if mode == AutoresetMode.NEXT_STEP else None
        if mode == AutoresetMode.DISABLED and self._ended.any():
            worlds = ", ".join(map(str, np.flatnonzero(self._ended)[:8]))
            raise RuntimeError(
                f"the episodes of worlds {worlds} are over and autoreset_mode is DISABLED: "
                "reset them first (reset(options={'reset_mask': mask}))"
            )
        acting = actions.reshape(self.num_envs, self.n_robots)
        if restart is not None and restart.any():  # NEXT_STEP: these worlds only reset
            acting = np.where(restart[:, None], 0, acting)
        before = stepper.state.active.copy()
        stepping = ~restart if restart is not None else np.ones(self.num_envs, dtype=bool)
        draws = self._motion_draws(stepping) if self.piece_motion > 0 else None
        outcome = stepper.step(acting, draws)
        after = stepper.state.active
        reward = np.where(before, outcome.reward, 0.0).astype(np.float32)
        self._blocked = np.where(before, outcome.blocked, 0).astype(np.int64)
        self._bumped = np.where(before, outcome.bumped, 0).astype(np.int64)
        ended = before.any(axis=1) & ~after.any(axis=1)
        truncated = ended & outcome.truncated.any(axis=1)
        terminated = ended & ~truncated
        everyone = np.ones(self.num_envs, dtype=bool)
        if restart is not None:  # NEXT_STEP
            if restart.any():
                self._reset_worlds(restart)
                reward[restart] = 0.0
            self._ended = ended & ~restart
            obs = self._observations(~before & ~restart[:, None])
            flat = reward[:, 0] if self.n_robots == 1 else reward
            return obs, flat, terminated & ~restart, truncated & ~restart, self._infos(everyone)
        self._ended = ended.copy()
        obs = self._observations(~before)
        infos = self._infos(everyone)
        if mode == AutoresetMode.SAME_STEP and ended.any():
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(ended):
                final_obs[i] = obs[i].copy()
            final_info = self._infos(ended)
            self._reset_worlds(ended)
            self._ended[:] = False
            obs = self._observations(np.repeat(~ended[:, None], self.n_robots, axis=1))
            infos = self._infos(everyone)
            infos.update(
                final_obs=final_obs, _final_obs=ended.copy(),
                final_info=final_info, _final_info=ended.copy(),
            )  # fmt: skip
        flat = reward[:, 0] if self.n_robots == 1 else reward
        return obs, flat, terminated, truncated, infos

    # -- the pieces -----------------------------------------------------------------------

    def _reset_worlds(self, worlds: np.ndarray) -> None:
        """A new episode in the chosen worlds, each on a level from its own stream, put into
        its own slot."""
        slotted = isinstance(self.layouts, LayoutSlots)
        ids = np.arange(self.num_envs) if slotted else self._stepper.state.layout_id
        ids = np.zeros(self.num_envs, dtype=np.int64) if ids is None else ids.copy()
        if self.source is not None:
            for i in np.flatnonzero(worlds):
                level, layout = self.world.draw(self._rngs[i])
                self._levels[i] = level
                if slotted:
                    self.layouts.put(int(i), layout)
                else:  # the pool holds the split's first levels: level i is pool entry i
                    ids[i] = level
        self._stepper.reset(None if worlds.all() else worlds, ids)
        self._blocked[worlds] = 0
        self._bumped[worlds] = 0

    def _motion_draws(self, worlds: np.ndarray) -> np.ndarray:
        draws = np.ones((self.num_envs, self._stepper.n_pieces, 2))
        for i in np.flatnonzero(worlds):
            draws[i] = self._rngs[i].random((self._stepper.n_pieces, 2))
        return draws

    def _observations(self, keep: np.ndarray | None) -> np.ndarray:
        """(N, D) or (N, n, D): the rules' observations, but where ``keep`` ((N, n) bool)
        the last ones returned (a robot that finished keeps its view from the goal; a world
        a masked reset leaves alone keeps its own)."""
        obs = self._stepper.observe()
        if keep is not None and self._last_obs is not None and keep.any():
            obs = np.where(keep[..., None], self._last_obs, obs)
        self._last_obs = obs
        return obs[:, 0] if self.n_robots == 1 else obs

    def _robot_counts(self) -> np.ndarray | None:
        """(N,) int64: the robots of each world's layout, where the source's robot counts
        differ (the others are absent: zero observations, reward 0); else None."""
        low, high = self.world.robot_range
        if low == high:
            return None
        slotted = isinstance(self.layouts, LayoutSlots)
        ids = np.arange(self.num_envs) if slotted else self._stepper.state.layout_id
        return np.array([self.layouts[int(i)].n_robots for i in ids], dtype=np.int64)

    def _infos(self, worlds: np.ndarray) -> dict[str, np.ndarray]:
        """The worlds' infos as SyncVectorEnv batches them: each key and its ``_key`` mask
        (``worlds``); the other worlds' entries are zero."""
        state = self._stepper.state
        solo = self.n_robots == 1
        values = {
            "position": state.positions[:, 0] if solo else state.positions,
            "carrying": state.carrying()[:, 0] if solo else state.carrying(),
            "blocked": self._blocked[:, 0] if solo else self._blocked,
            "bumped": self._bumped[:, 0] if solo else self._bumped,
            "steps": state.steps,
        }
        if self.world.capacity is not None:  # the single env's key, with a capacity
            values["delivered"] = state.delivered()[:, 0] if solo else state.delivered()
        if self.source is not None:
            values["level"] = self._levels
        robots = self._robot_counts()
        if robots is not None:  # a robot range: each world's robots
            values["robots"] = robots
        infos: dict[str, np.ndarray] = {}
        everyone = bool(worlds.all())
        for key, value in values.items():
            value = np.asarray(value, dtype=np.int64)
            infos[key] = value.copy() if everyone else np.where(_rows(worlds, value), value, 0)
            infos[f"_{key}"] = worlds.copy()
        if self.layout_info:
            names = np.full(self.num_envs, None, dtype=object)
            optima = np.zeros(self.num_envs)
            for i in np.flatnonzero(worlds):
                names[i], optima[i] = self.layout(i).name, self.optimum(i)
            infos.update(layout=names, _layout=worlds.copy(), optimum=optima)
            infos["_optimum"] = worlds.copy()
        return infos

    # -- layouts and their optima ----------------------------------------------------------

    def layout(self, world: int) -> Layout:
        """The layout world ``world`` plays now."""
        return self._stepper.layout_of(world)

    def optimum(self, world: int) -> float:
        """The exact optimum return of the layout world ``world`` plays (cached per layout;
        NaN where the solver cannot answer)."""
        layout = self.layout(world)
        if layout not in self._optima:
            if len(self._optima) >= _OPTIMA_KEPT:
                self._optima.clear()
            self._optima[layout] = optimum_of(self.world, layout)
        return self._optima[layout]


def _autoreset_mode(mode: Any) -> AutoresetMode:
    """An ``AutoresetMode`` from itself, its value (``"SameStep"``) or its name in any case
    (``"same_step"``); raises ``ValueError``."""
    if isinstance(mode, AutoresetMode):
        return mode
    if isinstance(mode, str) and mode.upper() in AutoresetMode.__members__:
        return AutoresetMode[mode.upper()]
    return AutoresetMode(mode)


def _rows(worlds: np.ndarray, value: np.ndarray) -> np.ndarray:
    """``worlds`` (N,) shaped to broadcast over ``value`` (N, ...)."""
    return worlds.reshape(worlds.shape + (1,) * (value.ndim - 1))


def _reset_mask(mask: Any, num_envs: int) -> np.ndarray:
    """Gymnasium's ``reset_mask`` option checked, or every world when None."""
    if mask is None:
        return np.ones(num_envs, dtype=bool)
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (num_envs,):
        raise ValueError(
            f"options['reset_mask'] must be a numpy bool array of shape ({num_envs},), got {mask!r}"
        )
    if not mask.any():
        raise ValueError("options['reset_mask'] must hold at least one True value")
    return mask.copy()


#: The vector env's own arguments, beside the world's.
VECTOR_OWN: dict[str, inspect.Parameter] = {
    name: inspect.Parameter(name, inspect.Parameter.KEYWORD_ONLY, default=default, annotation=kind)
    for name, default, kind in (
        ("num_envs", inspect.Parameter.empty, "int"),
        ("pool", None, "int | None"),
        ("autoreset_mode", AutoresetMode.NEXT_STEP, "AutoresetMode | str"),
        ("layout_info", False, "bool"),
        ("world", None, "World | None"),
    )
}
#: :class:`WarehouseVectorEnv`'s one signature (``num_envs`` first, then the world's
#: arguments in their historic order, then the vector env's own).
VECTOR_SIGNATURE = compose_signature(
    [inspect.Parameter("self", inspect.Parameter.POSITIONAL_ONLY)],
    [
        "num_envs",
        "map",
        "vision",
        "max_steps",
        "n_robots",
        "rewards",
        "pieces_array",
        "position",
        "layouts",
        "split",
        "observation",
        "observation_max",
        "piece_motion",
        "collect",
        "pool",
        "max_cycles",
        "autoreset_mode",
        "layout_info",
        "capacity",
        "trail",
        "world",
    ],  # fmt: skip
    VECTOR_OWN,
)
WarehouseVectorEnv.__init__.__signature__ = VECTOR_SIGNATURE  # type: ignore[attr-defined]


def vector_env(*args: Any, **kwargs: Any) -> WarehouseVectorEnv:
    """N warehouse worlds as one Gymnasium ``VectorEnv`` (:class:`WarehouseVectorEnv`): the
    world's keyword arguments (:func:`warehouse.parallel_env`'s, or ``world=``), plus
    ``pool``, ``autoreset_mode`` and ``layout_info``."""
    return WarehouseVectorEnv(*args, **kwargs)


vector_env.__signature__ = inspect.Signature(  # type: ignore[attr-defined]
    list(VECTOR_SIGNATURE.parameters.values())[1:], return_annotation="WarehouseVectorEnv"
)

__all__ = ["AUTORESET_MODES", "DEFAULT_POOL", "WarehouseVectorEnv", "vector_env"]
