"""A Gymnasium single-robot view, registered as ``warehouse/PieceCollect-v2`` (and ``-v1``,
``-v0``).

For Stable-Baselines3, CleanRL and other single-agent code. It wraps :class:`WarehouseEnv` with
one robot; every keyword argument passes through (``map``, ``vision``, ``max_steps``,
``rewards``, ``render_mode``, ...)::

    import gymnasium, warehouse
    env = gymnasium.make("warehouse/PieceCollect-v0", map="complex_4", vision=3)

``env.spec.max_episode_steps`` is 500, the world's own step limit (see :func:`register`);
``gymnasium.make(ID, max_episode_steps=N)`` moves the world's limit to N too, unless
``max_steps`` is given (:class:`FollowTimeLimit`).
"""

from __future__ import annotations

from typing import Any

import gymnasium
from gymnasium.envs.registration import WrapperSpec

from .env import DEFAULT_MAX_STEPS, RENDER_MODES, WarehouseEnv
from .maps import bundled_maps

ENV_ID = "warehouse/PieceCollect-v2"
#: The ids registered: the current one, and v0 and v1, whose arguments give their envs
#: unchanged (this one-robot view has no ``state()``, the only change of v2).
ENV_IDS = ("warehouse/PieceCollect-v0", "warehouse/PieceCollect-v1", ENV_ID)


class PieceCollectEnv(gymnasium.Env):
    """One robot in the warehouse, as a ``gymnasium.Env`` (observation ``Box(0, 1, (D,))``,
    action ``Discrete(4)``, ``terminated`` at the goal, ``truncated`` at ``max_steps``)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 4}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if kwargs.get("world") is None:
            kwargs.setdefault("n_robots", 1)
        robots = kwargs["world"].n_robots if kwargs.get("world") else kwargs["n_robots"]
        if robots != 1:
            raise ValueError("PieceCollect has one robot; use warehouse.parallel_env for fleets")
        self._env = WarehouseEnv(render_mode=render_mode, **kwargs)
        #: whether the caller chose the world's step limit (then a TimeLimit leaves it)
        self.max_steps_given = "max_steps" in kwargs
        self.render_mode = render_mode
        self._agent = self._env.possible_agents[0]
        self.observation_space = self._env.observation_space(self._agent)
        self.action_space = self._env.action_space(self._agent)
        self._done = True

    @property
    def layout(self):
        return self._env.layout

    @property
    def world(self):
        """The :class:`warehouse.World` this env plays."""
        return self._env.world

    def optimum(self) -> float:
        """The exact optimum return of this episode's layout (computed on request, cached)."""
        return self._env.optimum()

    @property
    def unwrapped_parallel(self) -> WarehouseEnv:
        """The PettingZoo env underneath."""
        return self._env

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self._env.reset(seed=seed, options=options)
        self._done = False
        return obs[self._agent], infos[self._agent]

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode is over; call reset() before step()")
        obs, rewards, terms, truncs, infos = self._env.step({self._agent: action})
        a = self._agent
        self._done = terms[a] or truncs[a]
        return obs[a], rewards[a], terms[a], truncs[a], infos[a]

    def render(self):
        return self._env.render()

    def close(self) -> None:
        self._env.close()


class FollowTimeLimit(gymnasium.Wrapper, gymnasium.utils.RecordConstructorArgs):
    """Registered as every id's additional wrapper, so ``gymnasium.make`` applies it outside
    its ``TimeLimit``: it sets the world's own step limit to the ``TimeLimit``'s (e.g.
    ``gymnasium.make(ID, max_episode_steps=1000)``), unless ``max_steps`` was given, so the
    world never truncates an episode before the limit the caller asked for."""

    def __init__(self, env: gymnasium.Env) -> None:
        gymnasium.utils.RecordConstructorArgs.__init__(self)
        gymnasium.Wrapper.__init__(self, env)
        layer, limit = env, None
        while isinstance(layer, gymnasium.Wrapper):
            if isinstance(layer, gymnasium.wrappers.TimeLimit):
                limit = layer._max_episode_steps
                break
            layer = layer.env
        world = env.unwrapped
        if limit is not None and isinstance(world, PieceCollectEnv) and not world.max_steps_given:
            world._env.max_steps = int(limit)


#: The additional wrapper of every registered id (see :class:`FollowTimeLimit`).
FOLLOW_TIME_LIMIT = WrapperSpec("FollowTimeLimit", "warehouse.gym_env:FollowTimeLimit", {})


def map_env_id(name: str, version: int = 2) -> str:
    """The Gymnasium id of a bundled map, e.g. ``warehouse/simple_3-v2``."""
    return f"warehouse/{name}-v{version}"


def register() -> None:
    """Register ``warehouse/PieceCollect-v2`` (and ``-v1``, ``-v0``: the one-robot Gymnasium
    view has no ``state()``, the only change of v2, so all three are the same class) with
    Gymnasium, and one id per bundled map, ``warehouse/<map>-v2`` (and ``-v1``, ``-v0``),
    whose ``map`` is that map (one robot: a fleet map's first start), for scripts that take
    only an id (idempotent). Scripts that do not import ``warehouse`` (CleanRL's
    ``--env-id``) reach them as
    ``warehouse:warehouse/simple_3-v2``: Gymnasium imports the module before the id.

    The spec's ``max_episode_steps`` is the world's default step limit, 500, so the
    ``TimeLimit`` that ``gymnasium.make`` adds ends an episode on the same step as the world
    does (``truncated=True`` once). A limit above 500 needs both ``max_steps=N`` and
    ``max_episode_steps=N``; a lower ``max_steps`` alone is enough.
    """
    ids = {env_id: {} for env_id in ENV_IDS}
    for name in bundled_maps():
        for version in (0, 1, 2):
            ids[map_env_id(name, version)] = {"map": name}
    for env_id, kwargs in ids.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                id=env_id,
                entry_point="warehouse.gym_env:PieceCollectEnv",
                max_episode_steps=DEFAULT_MAX_STEPS,
                kwargs=kwargs,
                additional_wrappers=(FOLLOW_TIME_LIMIT,),
            )


__all__ = ["ENV_ID", "PieceCollectEnv", "map_env_id", "register"]
