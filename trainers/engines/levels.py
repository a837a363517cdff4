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
uninterrupted run drew.
"""

from __future__ import annotations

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


def _distinct(rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` distinct training levels in the order ``rng`` first draws them."""
    seen: dict[int, None] = {}
    while len(seen) < count:
        for level in rng.integers(LEVELS_PER_SPLIT, size=count - len(seen)).tolist():
            seen.setdefault(level)
    return np.fromiter(seen, dtype=np.int64, count=count)
