"""Which layout each world of a many-maps run plays, episode after episode.

A many-maps run (``TrainConfig.layouts``) trains one learner on W worlds stepping together;
every episode of every world plays a level of the source's **training** split (the test split's
generator seeds are disjoint: :mod:`warehouse.layouts`). The levels are generated once, before
training, into a pool that the batched rules step as one :class:`~warehouse.types.LayoutSet`:

- a source with a fixed number of training levels (a generator spec with ``:nK``, a list of
  maps): the pool is those K levels, and each episode draws one uniformly;
- a generator spec without ``:n`` ("unlimited"): a new level every episode. The pool holds one
  distinct level per episode the run can start (at most :data:`UNLIMITED_POOL`), drawn from
  the 2^30 training levels, and episodes take them in the order they start; the first levels
  are the same for a longer run of the same seed (an extended ``--resume --episodes``
  continues the same sequence).

Every draw comes from one generator seeded ``seed + LAYOUT_SEED`` (and so do the moving
pieces' draws); its state is part of the checkpoint, so a resumed run draws exactly what the
uninterrupted run drew. S simulations trained as one batch of the batched engine each keep
their own stream (:class:`MemberLevels`), so a member draws what its run alone draws.
"""

from __future__ import annotations

import copy

import numpy as np

from warehouse.layouts import LEVELS_PER_SPLIT, GeneratorSource, LayoutSource
from warehouse.types import Layout

#: The most levels an unlimited pool generates (then episodes cycle through them).
UNLIMITED_POOL = 50_000


class LevelDraws:
    """The level pool of a many-maps run and the stream that picks each episode's level.

    Args:
        source: the layout source (its training split is used).
        worlds: W, worlds stepping together.
        episodes: the most episodes the run can start (sizes an unlimited pool).
        seed: the stream's seed (``run seed + LAYOUT_SEED``).
    """

    def __init__(self, source: LayoutSource, worlds: int, episodes: int, seed: int) -> None:
        self.source = source
        self.unlimited = isinstance(source, GeneratorSource) and source.levels is None
        self.rng = np.random.default_rng(seed)
        if self.unlimited:
            # the pool's levels come from their own stream, so they do not depend on how
            # many episodes the run has (a prefix of a longer run's)
            wanted = min(episodes, UNLIMITED_POOL)
            self.levels = _distinct(np.random.default_rng([seed, 1]), wanted)
        else:
            self.levels = np.arange(source.levels_in("train"), dtype=np.int64)
        self.layouts: list[Layout] = [source.layout(int(i), "train") for i in self.levels]
        self.cursor = 0  # episodes started (unlimited: the next pool index)

    def next(self, count: int, worlds: np.ndarray | None = None) -> np.ndarray:
        """(count,) int64 pool indices: the levels of the next ``count`` episodes (of the
        worlds ``worlds``, which only a curriculum reads)."""
        if self.unlimited:
            index = (self.cursor + np.arange(count)) % len(self.layouts)
        else:
            index = self.rng.integers(len(self.layouts), size=count)
        self.cursor += count
        return index.astype(np.int64)

    def random(self, shape: tuple[int, ...]) -> np.ndarray:
        """Uniform draws ``shape`` (worlds first) from the level stream: the moving pieces'."""
        return self.rng.random(shape)

    def state_dict(self) -> dict:
        return {"rng": self.rng.bit_generator.state, "cursor": self.cursor}

    def load_state_dict(self, state: dict) -> None:
        self.rng.bit_generator.state = state["rng"]
        self.cursor = int(state["cursor"])

    def describe(self) -> str:
        """One line for the summary: how many training levels and how they are drawn."""
        if self.unlimited:
            return f"a new level every episode (a pool of {len(self.layouts)})"
        return f"{len(self.layouts)} training levels, one drawn per episode"


class MemberLevels:
    """The level streams of the members of one batch, each member's :class:`LevelDraws` over
    its own ``worlds`` worlds (member-major: world ``k * worlds + w`` is member ``k``'s), with
    the interface of one: one pool (the pools of every member the batch started with, one after
    the other; one copy where they all have the same levels, a source of K fixed levels), and
    each member's episodes and moving pieces drawn from its own stream, as its run alone draws
    them. ``active``: the indices in ``pool`` of the members still in the batch (None: all),
    so a batch that members left keeps its pool, and with it every world's layout ids and
    cell numbers."""

    def __init__(
        self, pool: list[LevelDraws], worlds: int, active: list[int] | None = None
    ) -> None:
        self.worlds = worlds
        self.source = pool[0].source
        self.unlimited = pool[0].unlimited
        shared = all(np.array_equal(m.levels, pool[0].levels) for m in pool)
        offsets = [0] * len(pool)
        self.layouts: list[Layout] = list(pool[0].layouts)
        if not shared:
            for k, member in enumerate(pool[1:], start=1):
                offsets[k] = len(self.layouts)
                self.layouts += member.layouts
        self._pool, self._pool_offsets = pool, offsets
        active = list(range(len(pool))) if active is None else list(active)
        self.members = [pool[k] for k in active]
        self.offsets = [offsets[k] for k in active]

    def for_members(self, active: list[int]) -> MemberLevels:
        """The same pool (its layouts not generated again) for the members ``active``
        (indices in the pool), each with a copy of its stream (a snapshot loaded next sets
        its state; this batch's streams are left as they are)."""
        kept = copy.copy(self)
        kept.members = []
        for k in active:
            member = copy.copy(self._pool[k])
            member.rng = copy.deepcopy(member.rng)  # its own; the snapshot then sets its state
            kept.members.append(member)
        kept.offsets = [self._pool_offsets[k] for k in active]
        return kept

    def next(self, count: int, worlds: np.ndarray | None = None) -> np.ndarray:
        """(count,) pool indices: the levels of the next episodes of ``worlds`` (ascending
        world indices), each member's from its own stream in its worlds' order."""
        if worlds is None:
            raise ValueError("the members' levels are drawn for named worlds")
        owner = np.asarray(worlds) // self.worlds
        index = np.empty(count, dtype=np.int64)
        for k in np.unique(owner):
            mine = owner == k
            index[mine] = self.members[k].next(int(mine.sum())) + self.offsets[k]
        return index

    def random(self, shape: tuple[int, ...]) -> np.ndarray:
        """Each member's draws for its worlds (``shape[0]`` = S x worlds), from its stream."""
        part = (self.worlds, *shape[1:])
        return np.concatenate([m.random(part) for m in self.members])

    def state_dict(self) -> dict:
        return {"members": [m.state_dict() for m in self.members]}

    def load_state_dict(self, state: dict) -> None:
        for member, own in zip(self.members, state["members"], strict=True):
            member.load_state_dict(own)

    def describe(self) -> str:
        return self.members[0].describe()


def _distinct(rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` distinct training levels in the order ``rng`` first draws them."""
    seen: dict[int, None] = {}
    while len(seen) < count:
        for level in rng.integers(LEVELS_PER_SPLIT, size=count - len(seen)).tolist():
            seen.setdefault(level)
    return np.fromiter(seen, dtype=np.int64, count=count)
