"""``BatchedEnv``: S simulations as one TorchRL env, in the grouped layout for any robot count.

The one TorchRL env of the batched engine: a thin adapter over a
:class:`warehouse.stepper.Stepper` with B = S worlds,
:class:`~warehouse.stepper.TableStepper` (one gather in the compiled tables) when every world has
one robot, each world its own map and observation settings (observations zero-padded to the
widest), and :class:`~warehouse.stepper.RulesStepper` (the batched rules) for S copies of one
fleet world. Whatever the robot count n (n = 1 for one robot), the output is the PettingZoo
wrapper's layout (:mod:`trainers.engines.wrapper`) with a batch dimension ``[S]`` in front,
entry for entry the same numbers, so every engine shares one conversion into stored rows and
episode arrays (:mod:`trainers.engines.rows`) and a batch of one reproduces a run through
PettingZoo exactly:

- ``("robot", "observation")`` float32 ``[S, n, D]`` (zeros for robots that left at an earlier
  step), ``("robot", "action")`` int64 ``[S, n]``, ``("robot", "mask")`` bool ``[S, n]`` (on
  the grid), ``("robot", "reward")`` float32 ``[S, n, 1]``, ``("robot", "done" | "terminated" |
  "truncated")`` bool ``[S, n, 1]`` (True for robots that left earlier),
  ``("robot", "info", "blocked" | "bumped" | "carrying" | "steps")`` float32 ``[S, n]``
  (``carrying`` with a capacity: held and handed over) and
  ``("robot", "info", "position")`` ``[S, n, 2]`` (zeros for robots that left earlier);
- root ``done`` / ``terminated`` / ``truncated`` bool ``[S, 1]``: every robot's flag;
- with ``world_state=True``, root ``"state"`` float32 ``[S, D_state]``: the world's state
  (docs/RULES.md section 6.5).

Worlds reset individually (TorchRL's ``"_reset"`` masks).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from warehouse import Rewards, n_actions
from warehouse.stepper import RulesStepper, Stepper, TableStepper
from warehouse.types import LayoutSet, State
from warehouse.world_state import world_state, world_state_size

from ..keys import GROUP, LAYOUT_SEED, WORLD_STATE_KEY
from ..worlds import ManyMapsSpec, WorldSpec
from .curriculum import LEVEL_KEY, TRAINED_KEY, PrioritisedLevels
from .levels import LevelDraws, MemberLevels

FLAG_KEYS = ("done", "terminated", "truncated")
#: The info entries held as columns of one float array, in this order (and ``position``).
INFO_COLUMNS = ("blocked", "bumped", "carrying", "steps")
#: The fields of a :class:`warehouse.types.State` a snapshot holds (None ones are left out).
STATE_FIELDS = ("positions", "owner", "active", "steps", "pieces", "layout_id", "trail")


def make_stepper(worlds: list[WorldSpec], rewards: Rewards = Rewards()) -> Stepper:
    """The stepper of S simulations: the compiled tables when every world has one robot (each
    its own map and observation settings), else the batched rules over S copies of the one
    fleet world. The worlds share their step limit and collect rule."""
    for key in ("max_steps", "collect", "capacity"):
        values = {getattr(w, key) for w in worlds}
        if len(values) != 1:
            raise ValueError(f"a batch of simulations shares one {key}; got {sorted(values)}")
    max_steps, collect, capacity = worlds[0].max_steps, worlds[0].collect, worlds[0].capacity
    layouts = [w.layout() for w in worlds]
    configs = [w.observation_config() for w in worlds]
    tables = capacity is None and not any(config.trail for config in configs)
    if tables and all(layout.n_robots == 1 for layout in layouts):
        return TableStepper(list(zip(layouts, configs)), rewards, max_steps, collect)
    if any(w != worlds[0] for w in worlds):
        raise ValueError(
            "a batch of simulations on the rules (a fleet, a capacity or a trail) shares one "
            "world (map, robots and observation "
            f"settings); got {sorted({w.map for w in worlds})}"
        )
    # a fleet, a capacity or a trail (the compiled tables serve the thesis's one-robot states
    # and observations only)
    return RulesStepper(
        layouts[0], len(worlds), rewards, configs[0], max_steps, collect, capacity=capacity
    )


def many_maps_stepper(
    spec: ManyMapsSpec, levels: LevelDraws | MemberLevels, rewards: Rewards, worlds: int
) -> RulesStepper:
    """The batched rules over the level pool of a many-maps run: ``worlds`` worlds, piece
    slots for the source's largest piece count (the observation's length is the same for
    every level)."""
    pool = LayoutSet(levels.layouts, levels.source.n_robots)  # a robot range: the most
    return RulesStepper(
        pool, worlds, rewards, spec.observation_config(), spec.max_steps, spec.collect,
        spec.piece_motion, levels.source.max_pieces,
    )  # fmt: skip


def level_draws(
    specs: list[ManyMapsSpec], active: list[int] | None = None
) -> LevelDraws | MemberLevels:
    """The level streams of the members ``specs`` (one many-maps spec each, the same but for
    the seed: the members a batch started with; a curriculum's with one member only), of
    which those ``active`` (indices; None: all) step (:class:`MemberLevels`)."""
    if len({dataclasses.replace(s, seed=0) for s in specs}) > 1:
        raise ValueError("a batch's members on layout sources differ only in their seeds")
    draws = [(s.source(), s.envs, s.episodes_started, s.seed + LAYOUT_SEED) for s in specs]
    if specs[0].curriculum:
        if len(specs) > 1:
            raise ValueError("a curriculum serves one simulation, not a batch of them")
        return PrioritisedLevels(*draws[0], *specs[0].curriculum)
    if len(specs) == 1:
        return LevelDraws(*draws[0])
    return MemberLevels([LevelDraws(*d) for d in draws], specs[0].envs, active)


class BatchedEnv(EnvBase):
    """S simulations of ``worlds`` (one :class:`~trainers.worlds.WorldSpec` each; see the
    module doc for the stepper chosen and the keys), or the ``envs`` worlds of a many-maps
    run (a :class:`~trainers.worlds.ManyMapsSpec`: the batched rules over its level pool, a
    level drawn for each episode by :class:`~trainers.engines.levels.LevelDraws`), or a
    batch's members on a layout source (a list of them, one a member, its ``envs`` worlds
    each; ``levels`` their :class:`~trainers.engines.levels.MemberLevels`, built from them
    if not given: :func:`level_draws`). ``world_state``: also write each world's state at the
    root (``"state"`` float32 ``[S, D_state]``, :func:`warehouse.world_state.world_state` over
    the map's grid), as ``PettingZooWrapper(return_state=True)`` does with ``env.state()``.
    ``width``: pad the observations with zeros to at least this width."""

    def __init__(
        self,
        worlds: list[WorldSpec] | ManyMapsSpec | list[ManyMapsSpec],
        rewards: Rewards = Rewards(),
        world_state: bool = False,
        width: int | None = None,
        levels: LevelDraws | MemberLevels | None = None,
    ) -> None:
        if isinstance(worlds, ManyMapsSpec):
            worlds = [worlds]
        many = isinstance(worlds[0], ManyMapsSpec)
        s = sum(spec.envs for spec in worlds) if many else len(worlds)
        super().__init__(batch_size=torch.Size([s]), device="cpu")
        if many:
            spec = worlds[0]
            self.worlds: list[WorldSpec] = []
            self.levels: LevelDraws | MemberLevels | None = levels or level_draws(worlds)
            self._world: Stepper = many_maps_stepper(spec, self.levels, rewards, s)
            self.layout = self.levels.layouts[0]
            self.config = spec.observation_config()
            self.max_steps = spec.max_steps
            collect = spec.collect
        else:
            self.worlds, self.levels = list(worlds), None
            self._world = make_stepper(self.worlds, rewards)
            self.layout = self.worlds[0].layout()
            self.config = worlds[0].observation_config()
            self.max_steps = worlds[0].max_steps
            collect = worlds[0].collect
        n = self._world.n_robots
        if isinstance(self._world, TableStepper):
            self.obs_widths = list(self._world.obs_widths)
        elif many:
            self.obs_widths = [self._world.observe().shape[-1]] * s
        else:
            self.obs_widths = [self.config.size(self.layout)] * s
        #: the observation width: the widest world's, or ``width`` if larger (the extra
        #: columns are zeros; a batch its widest members left keeps its width)
        self.robots, self.width = n, max(max(self.obs_widths), width or 0)
        self.__dict__["_pad"] = self.width - max(self.obs_widths)
        self.world_state = bool(world_state)
        state_spec = {}
        if self.world_state:
            layout = self.layout
            size = world_state_size(layout.height, layout.width, n, layout.n_pieces)
            state_spec[WORLD_STATE_KEY] = Bounded(0.0, 1.0, (s, size), dtype=torch.float32)
        # Plain attributes, out of nn.Module's __setattr__ path (set at every step).
        self.__dict__["_last"] = self._reset_output(np.ones(s, dtype=bool), None)
        self.__dict__["_pending"] = None
        robot = Composite(
            observation=Bounded(0.0, 1.0, (s, n, self.width), dtype=torch.float32),
            mask=Categorical(2, (s, n), dtype=torch.bool),
            info=Composite(
                blocked=Unbounded((s, n)),
                bumped=Unbounded((s, n)),
                carrying=Unbounded((s, n)),
                position=Unbounded((s, n, 2)),
                steps=Unbounded((s, n)),
                shape=(s, n),
            ),
            shape=(s, n),
        )
        #: a curriculum's run: every step says its episode's level and whether it is trained on
        self.curriculum = isinstance(self.levels, PrioritisedLevels)
        if self.curriculum:
            state_spec[LEVEL_KEY] = Unbounded((s,), dtype=torch.int64)
            state_spec[TRAINED_KEY] = Categorical(2, (s,), dtype=torch.bool)
        self.observation_spec = Composite({GROUP: robot, **state_spec}, shape=(s,))
        actions = n_actions(collect)
        self.action_spec = Composite(
            {GROUP: Composite(action=Categorical(actions, (s, n)), shape=(s, n))},
            shape=(s,),
        )
        self.reward_spec = Composite(
            {GROUP: Composite(reward=Unbounded((s, n, 1)), shape=(s, n))}, shape=(s,)
        )
        flags = {k: Categorical(2, (s, n, 1), dtype=torch.bool) for k in FLAG_KEYS}
        self.done_spec = Composite(
            {GROUP: Composite(flags, shape=(s, n))},
            done=Categorical(2, (s, 1), dtype=torch.bool),
            terminated=Categorical(2, (s, 1), dtype=torch.bool),
            truncated=Categorical(2, (s, 1), dtype=torch.bool),
            shape=(s,),
        )

    # -- TorchRL ---------------------------------------------------------------------------

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None
        if tensordict is not None:
            mask = tensordict.get("_reset", None)
            if mask is None and (GROUP, "_reset") in tensordict.keys(include_nested=True):
                mask = tensordict.get((GROUP, "_reset")).reshape(self._world.batch, -1).any(-1)
        if mask is None and self._pending is not None:
            self._restore(self._pending)
            return self._output(self._last)
        worlds = self._world.batch
        chosen = np.ones(worlds, dtype=bool) if mask is None else mask.reshape(-1).numpy()
        layout_id = None
        if self.levels is not None:  # each new episode plays the next drawn level
            layout_id = np.zeros(worlds, dtype=np.int64)
            layout_id[chosen] = self.levels.next(int(chosen.sum()), np.flatnonzero(chosen))
        self._world.reset(None if mask is None else chosen, layout_id)
        self.__dict__["_last"] = self._reset_output(chosen, self._last)
        return self._output(self._last)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self.__dict__["_pending"] = None
        actions = tensordict.get((GROUP, "action")).numpy()
        acted = self._last.active  # the robots on the grid before the step
        draws = None
        if self.levels is not None and self._world.piece_motion > 0:
            draws = self.levels.random((self._world.batch, self._world.n_pieces, 2))
        out = self._world.step(actions, draws)
        state = self._world.state
        shape = acted.shape
        f32 = np.float32
        last = _Outputs(
            self._observe(),
            state.active.copy(),
            out.terminated,
            out.truncated,
            out.blocked.astype(f32),
            out.bumped.astype(f32),
            self._gathered().astype(f32),
            np.broadcast_to(state.steps[:, None], shape).astype(f32),
            state.positions.astype(f32),
        )
        reward = out.reward.astype(f32)
        if self.curriculum:
            self._score_ended(acted, state, out.terminated)
        if not acted.all():  # robots that left earlier: zeros, and done, as TorchRL's wrapper
            left, on = ~acted, acted[..., None]
            last = last._replace(
                obs=last.obs * on,
                terminated=last.terminated | left,
                truncated=last.truncated | left,
                **{key: getattr(last, key) * acted for key in INFO_COLUMNS},
                position=last.position * on,
            )
            reward = reward * acted
        self.__dict__["_last"] = last
        return self._output(last, reward[..., None])

    def step_and_maybe_reset(
        self, tensordict: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        """TorchRL's step and ``step_mdp``, then the reset of the worlds the step ended, as
        :meth:`EnvBase.step_and_maybe_reset` does (the collectors' one call a step) but with
        the merge written for this env: :meth:`_reset`'s output already holds the step's
        entries in the worlds that go on, so it replaces the env's entries whole where
        TorchRL merges every entry with ``where`` (about 6% of a PPO batch's time at 256
        worlds of one robot, docs/PERFORMANCE.md). The other entries (the policy's outputs,
        which the policy writes again before anything reads them) are kept, where TorchRL
        zeroes them in the reset worlds. The collected batches are TorchRL's, entry for
        entry (tests/trainers/test_batched_env.py)."""
        stepped = self.step(tensordict)
        following = self._step_mdp(stepped)
        # [S, 1]: the worlds whose episodes ended, what TorchRL's any_done reads here (the
        # env's done spec has root done, terminated and truncated: a "simple done")
        done = following.get("done")
        if done.any():
            reset = TensorDict._new_unsafe({"_reset": done}, self.batch_size)
            following.update(self._reset(reset))
        return stepped, following

    def _score_ended(self, acted: np.ndarray, state: State, terminated: np.ndarray) -> None:
        """Tell the curriculum which worlds' episodes this step ended (one robot: it reached
        the goal or the step limit) and whether each delivered every piece of its level."""
        ended = np.flatnonzero(acted.any(-1) & ~state.active.any(-1))
        if not ended.size:
            return
        levels = self.levels
        pieces = np.array([levels.layouts[i].n_pieces for i in levels.playing[ended]])
        delivered = terminated[ended, 0] & (self._gathered()[ended, 0] >= pieces)
        levels.episodes_ended(ended, delivered)

    def _set_seed(self, seed: int | None) -> None:
        """The worlds are deterministic; nothing to seed."""

    def _step_proc_data(self, next_tensordict_out: TensorDictBase) -> TensorDictBase:
        """TorchRL's post-step pass reshapes rewards and completes missing done entries; a
        step here already has every reward and done entry in its spec's shape
        (``check_env_specs`` passes), and the pass cost a fifth of a one-robot step."""
        return next_tensordict_out

    # -- checkpoints -----------------------------------------------------------------------

    def snapshot(self) -> dict:
        """Every world's state (:data:`STATE_FIELDS`) and the last output, for a checkpoint."""
        state = self._world.state
        snapshot = {
            key: torch.from_numpy(getattr(state, key).copy())
            for key in STATE_FIELDS
            if getattr(state, key) is not None
        }
        # plain nested dicts of tensors: a checkpoint loads with weights_only before
        # tensordict is imported
        snapshot["last"] = self._output(self._last).to_dict()
        if self.levels is not None:
            snapshot["levels"] = self.levels.state_dict()
        return snapshot

    def restore_on_next_reset(self, snapshot: dict) -> None:
        """Make full resets continue ``snapshot`` until the next step (collectors reset
        without arguments, possibly more than once, before stepping)."""
        self.__dict__["_pending"] = snapshot

    def _restore(self, snapshot: dict) -> None:
        if "state" in snapshot:  # a one-robot batch of 0.1.0: table indices and steps
            self._world.restore_indices(snapshot["state"].numpy(), snapshot["steps"].numpy())
            everything = np.ones(self._world.batch, dtype=bool)
            self.__dict__["_last"] = self._reset_output(everything, None)
            return
        if self.levels is not None:
            self.levels.load_state_dict(snapshot["levels"])
        fields = {k: snapshot[k].numpy().copy() for k in STATE_FIELDS if k in snapshot}
        self._world.set_state(State(**fields))
        last = snapshot["last"]  # a dict (a TensorDict in older checkpoints)
        group = last[GROUP] if isinstance(last, dict) else last.get(GROUP)
        info = group["info"] if isinstance(group, dict) else group.get("info")
        self.__dict__["_last"] = _Outputs(
            group["observation"].numpy().copy(),
            group["mask"].numpy().copy(),
            group["terminated"].numpy()[..., 0].copy(),
            group["truncated"].numpy()[..., 0].copy(),
            *(info[key].numpy().copy() for key in INFO_COLUMNS),
            info["position"].numpy().copy(),
        )

    # -- outputs ---------------------------------------------------------------------------

    def _observe(self) -> np.ndarray:
        """The worlds' observations ``[S, n, width]`` float32, zero-padded to ``width``."""
        obs = self._world.observe()
        if self._pad:
            obs = np.concatenate([obs, np.zeros((*obs.shape[:-1], self._pad), obs.dtype)], -1)
        return obs

    def _gathered(self) -> np.ndarray:
        """(S, n): the pieces each robot holds and, with a capacity, has handed over (the
        ``carrying`` column: what the episode log counts as delivered at the end)."""
        held = self._world.carrying()
        if self._world.capacity is None:
            return held
        return held + self._world.state.delivered()

    def _reset_output(self, chosen: np.ndarray, last: _Outputs | None) -> _Outputs:
        """The reset output: the worlds' current state where ``chosen`` (fresh worlds, or
        worlds just restored), the last output elsewhere."""
        state = self._world.state
        no = np.zeros((len(state.steps), self.robots), dtype=bool)
        zero = no.astype(np.float32)
        fresh = _Outputs(
            self._observe(), state.active.copy(), no, no, zero, zero,
            self._gathered().astype(np.float32),
            np.broadcast_to(state.steps[:, None], no.shape).astype(np.float32),
            state.positions.astype(np.float32),
        )  # fmt: skip
        if last is None:
            return fresh
        return _Outputs(*(_pick(chosen, new, old) for new, old in zip(fresh, last)))

    def _output(self, last: _Outputs, reward: np.ndarray | None = None) -> TensorDict:
        """The TensorDict of ``last``: a step's (with ``reward`` ``[S, n, 1]`` and the root
        flags: every robot's) or a reset's (no reward; root flags False). No copies: the
        arrays of an output are never written after it is made."""
        s, n = self.batch_size[0], self.robots
        terminated, truncated = last.terminated, last.truncated
        done = terminated | truncated
        columns = {key: torch.from_numpy(getattr(last, key)) for key in INFO_COLUMNS}
        columns["position"] = torch.from_numpy(last.position)
        group = {
            "observation": torch.from_numpy(last.obs),
            "mask": torch.from_numpy(last.active),
            "done": torch.from_numpy(done[..., None]),
            "terminated": torch.from_numpy(terminated[..., None]),
            "truncated": torch.from_numpy(truncated[..., None]),
            "info": TensorDict._new_unsafe(columns, batch_size=torch.Size([s, n])),
        }
        if reward is None:
            zeros = torch.zeros(s, 1, dtype=torch.bool)
            flags = {"done": zeros, "terminated": zeros.clone(), "truncated": zeros.clone()}
        else:
            group["reward"] = torch.from_numpy(reward)
            if n == 1:  # every robot's flag is the one robot's
                flags = {"done": group["done"][:, 0], "terminated": group["terminated"][:, 0]}
                flags["truncated"] = group["truncated"][:, 0]
            else:
                flags = {
                    "done": torch.from_numpy(done.all(-1, keepdims=True)),
                    "terminated": torch.from_numpy(terminated.all(-1, keepdims=True)),
                    "truncated": torch.from_numpy(truncated.all(-1, keepdims=True)),
                }
        robots = TensorDict._new_unsafe(group, batch_size=torch.Size([s, n]))
        if self.world_state:  # the worlds as they are now: the state after ``last``
            state = world_state(self.layout, self._world.state)
            flags[WORLD_STATE_KEY] = torch.from_numpy(state)
        if self.curriculum:
            flags[LEVEL_KEY] = torch.from_numpy(self.levels.playing.copy())
            flags[TRAINED_KEY] = torch.from_numpy(self.levels.trained.copy())
        return TensorDict._new_unsafe({GROUP: robots, **flags}, batch_size=torch.Size([s]))


class _Outputs(NamedTuple):
    """The last output of S worlds as arrays: ``obs`` float32 ``[S, n, D]``, ``active``,
    ``terminated``, ``truncated`` bool ``[S, n]``, the ``INFO_COLUMNS`` float32 ``[S, n]``,
    ``position`` float32 ``[S, n, 2]``."""

    obs: np.ndarray
    active: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    blocked: np.ndarray
    bumped: np.ndarray
    carrying: np.ndarray
    steps: np.ndarray
    position: np.ndarray


def _pick(where: np.ndarray, new: np.ndarray, old: np.ndarray) -> np.ndarray:
    """``new`` in the worlds ``where`` ``[S]`` is True, ``old`` in the others."""
    return np.where(where.reshape(-1, *([1] * (new.ndim - 1))), new, old)
