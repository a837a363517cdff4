"""Layout sources: where an env's episodes take their maps from (docs/RULES.md section 10.1).

A source is a generator spec or a list of maps. ``layout_source(...)`` reads any of:

- ``"generated:5-7x5-7:p1-3:w0.2"``: rows 5 to 7, columns 5 to 7, 1 to 3 pieces, wall
  fraction 0.2; optional ``:r2`` (robots, default 1; a range ``:r2-4`` gives each level its
  own robot count, see below) and ``:n100`` (only the first 100
  levels of each split: a fixed set of levels, as in Procgen). ``:store`` draws shelved
  stores instead of random walls (:func:`warehouse.generate_store`; at least 5x5, no ``w``):
  ``"generated:10-12x10-12:p4-6:r4:store"``. A single
  number stands for a range of one (``generated:7x7:p4``). The same as a TOML table /
  dict: ``{"rows": [5, 7], "cols": "5-7", "pieces": [1, 3], "walls": 0.2, "robots": 1}``.
- a list of maps: bundled names, map files, :class:`~warehouse.types.Layout` objects or
  folders (every ``*.txt`` file in them, sorted), or one such item alone.

Each episode's layout is drawn by :meth:`LayoutSource.draw` from a caller's
``numpy.random.Generator``. A generator spec's layout is a function of one integer, its
*level*: level ``i`` of the ``"train"`` split is generator seed ``i``, of the ``"test"``
split seed ``TEST_SEED_BASE + i`` and of the ``"validation"`` split (for tuning) seed
``VALIDATION_SEED_BASE + i``, so the splits never share a layout seed; the level's
size, piece count and (with a robot range) robot count come from the seed too. Every layout
is named as
:func:`warehouse.generate_map` names it (``generated-6x7-p2-r1-w0.2-s1234``), a name that
``warehouse show`` and :func:`warehouse.load_map` load. A list of maps is its own split.

A source's robot count (``n_robots``) is its largest: with a robot range, or a list of maps
of several robot counts, a level of k robots is played by a world of ``n_robots`` robots in
which robots k..n_robots-1 are absent, inactive from the first step (docs/RULES.md section
10.7); ``robot_range`` is ``(fewest, most)``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from .generator import GeneratorError, generate_map
from .maps import MAP_SUFFIX, MapError, load_map
from .stores import generate_store
from .types import Layout

#: The splits a generator spec draws from.
SPLITS = ("train", "validation", "test")
#: Test layouts are generator seeds ``TEST_SEED_BASE + level``; training ones ``level``.
TEST_SEED_BASE = 1 << 30
#: Validation layouts (for tuning: never trained on, never tested on) are generator seeds
#: ``VALIDATION_SEED_BASE + level``.
VALIDATION_SEED_BASE = 1 << 31
#: Levels per split when a spec sets no ``n``.
LEVELS_PER_SPLIT = 1 << 30

_SPEC = re.compile(r"generated:(?P<size>[^:]+)(?P<rest>(:[a-z][^:]*)*)")


class LayoutSourceError(ValueError):
    """A layout source that cannot be read or can make no layout; the message says why."""


def _span(name: str, value: Any, low: int) -> tuple[int, int]:
    """``5``, ``"5"``, ``"5-7"`` or ``[5, 7]`` as ``(5, 7)``; raises LayoutSourceError."""
    if isinstance(value, str):
        parts = value.split("-")
        if not 1 <= len(parts) <= 2 or not all(p.strip().isdigit() for p in parts):
            raise LayoutSourceError(f"layouts: {name} must be N or LOW-HIGH, got {value!r}")
        pair = (int(parts[0]), int(parts[-1]))
    elif isinstance(value, (list, tuple)) and len(value) in (1, 2):
        pair = (value[0], value[-1])
    else:
        pair = (value, value)
    for v in pair:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
            raise LayoutSourceError(f"layouts: {name} must be integers >= {low}, got {value!r}")
    lo, hi = int(pair[0]), int(pair[1])
    if lo > hi:
        raise LayoutSourceError(f"layouts: {name} range {lo}-{hi} is empty")
    return lo, hi


@dataclass(frozen=True)
class GeneratorSource:
    """Generated layouts (see the module doc); ranges are inclusive."""

    rows: tuple[int, int]
    cols: tuple[int, int]
    pieces: tuple[int, int]
    walls: float = 0.2
    robots: tuple[int, int] = (1, 1)
    """The robots of a level, an inclusive range (an int ``k`` stands for ``(k, k)``)."""
    levels: int | None = None
    """Levels per split (``n``): each split draws from its levels 0..levels-1 only."""
    store: bool = False
    """Shelved stores (:func:`warehouse.generate_store`) instead of random walls."""

    def __post_init__(self) -> None:
        w = self.walls
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not 0 <= w < 1:
            raise LayoutSourceError(f"layouts: the wall fraction must lie in [0, 1), got {w!r}")
        object.__setattr__(self, "robots", _span("robots", self.robots, 1))
        if self.levels is not None and (
            isinstance(self.levels, bool) or not isinstance(self.levels, int) or self.levels < 1
        ):
            raise LayoutSourceError(f"layouts: n (levels) must be >= 1, got {self.levels!r}")
        if self.store and (self.rows[0] < 5 or self.cols[0] < 5):
            raise LayoutSourceError(
                f"layouts {self.spec}: a store is at least 5x5, got {self.rows[0]}x{self.cols[0]}"
            )
        need = 1 + self.robots[1] + self.pieces[1]
        if need > self.rows[0] * self.cols[0]:
            raise LayoutSourceError(
                f"layouts {self.spec}: the smallest map, {self.rows[0]}x{self.cols[0]}, has "
                f"{self.rows[0] * self.cols[0]} cells; {self.pieces[1]} pieces, "
                f"{self.robots[1]} robot(s) and the goal need {need}"
            )
        try:  # an impossible wall fraction shows on the first levels, not mid-training
            for level in range(3):
                self.layout(level)
        except GeneratorError as error:
            raise LayoutSourceError(f"layouts {self.spec}: {error}") from None

    @classmethod
    def parse(cls, text: str) -> GeneratorSource:
        """``"generated:RxC:pP[:wW][:rK][:nL]"``, each of R, C, P, K a number or LOW-HIGH."""
        match = _SPEC.fullmatch(text.strip())
        if not match:
            raise LayoutSourceError(
                f"layouts: cannot read {text!r}; expected e.g. 'generated:5-7x5-7:p1-3:w0.2'"
            )
        size = match["size"].split("x")
        if len(size) != 2:
            raise LayoutSourceError(f"layouts: the size must be ROWSxCOLS, got {match['size']!r}")
        fields: dict[str, Any] = {"rows": size[0], "cols": size[1]}
        keys = {"p": "pieces", "w": "walls", "r": "robots", "n": "levels"}
        for part in filter(None, match["rest"].split(":")):
            if part == "store":
                if "store" in fields:
                    raise LayoutSourceError(f"layouts: repeated field 'store' in {text!r}")
                fields["store"] = True
                continue
            key = keys.get(part[0])
            if key is None or key in fields:
                raise LayoutSourceError(f"layouts: unknown or repeated field {part!r} in {text!r}")
            fields[key] = part[1:]
        if "pieces" not in fields:
            raise LayoutSourceError(f"layouts: {text!r} names no piece count (e.g. ':p1-3')")
        return cls.from_table(fields)

    @classmethod
    def from_table(cls, table: dict[str, Any]) -> GeneratorSource:
        """The same fields as a TOML table or dict: rows, cols, pieces, walls, robots, levels."""
        known = {"rows", "cols", "pieces", "walls", "robots", "levels", "store"}
        unknown = set(table) - known
        if unknown:
            raise LayoutSourceError(
                f"layouts: unknown field(s) {', '.join(sorted(unknown))} "
                f"(known: {', '.join(sorted(known))})"
            )
        for key in ("rows", "cols", "pieces"):
            if key not in table:
                raise LayoutSourceError(f"layouts: the generator table needs {key!r}")
        walls, robots, levels = table.get("walls", 0.2), table.get("robots", 1), table.get("levels")
        store = table.get("store", False)
        if not isinstance(store, bool):
            raise LayoutSourceError(f"layouts: store must be true or false, got {store!r}")
        if store and "walls" in table:
            raise LayoutSourceError("layouts: a store has shelves, not a wall fraction: drop w")
        try:
            walls = float(walls) if isinstance(walls, str) else walls
            levels = int(levels) if isinstance(levels, str) else levels
        except ValueError:
            raise LayoutSourceError(f"layouts: not a number in {table!r}") from None
        return cls(
            _span("rows", table["rows"], 2),
            _span("cols", table["cols"], 2),
            _span("pieces", table["pieces"], 0),
            walls,
            _span("robots", robots, 1),
            levels,
            store,
        )

    @property
    def spec(self) -> str:
        """The spec string that reads back as this source."""

        def span(pair: tuple[int, int]) -> str:
            return str(pair[0]) if pair[0] == pair[1] else f"{pair[0]}-{pair[1]}"

        text = f"generated:{span(self.rows)}x{span(self.cols)}:p{span(self.pieces)}"
        text += ":store" if self.store else f":w{self.walls:g}"
        text += f":r{span(self.robots)}" if self.robots != (1, 1) else ""
        return text + (f":n{self.levels}" if self.levels else "")

    @property
    def n_robots(self) -> int:
        """The most robots a level has: the robot slots of every world of this source."""
        return self.robots[1]

    @property
    def robot_range(self) -> tuple[int, int]:
        """(fewest, most) robots of a level."""
        return self.robots

    @property
    def max_shape(self) -> tuple[int, int]:
        return (self.rows[1], self.cols[1])

    @property
    def max_pieces(self) -> int:
        return self.pieces[1]

    def levels_in(self, split: str) -> int:
        """How many distinct layouts ``split`` draws from."""
        _check_split(split)
        return self.levels or LEVELS_PER_SPLIT

    def seed(self, level: int, split: str = "train") -> int:
        """The generator seed of ``level`` in ``split``."""
        return (
            level + {"train": 0, "validation": VALIDATION_SEED_BASE, "test": TEST_SEED_BASE}[split]
        )

    def layout(self, level: int, split: str = "train") -> Layout:
        """Level ``level`` of ``split``: its size and piece count drawn from its seed."""
        return _generated(self, self.seed(level, split))

    def draw(self, rng: np.random.Generator, split: str = "train") -> Layout:
        """One episode's layout: a level drawn uniformly from ``split``."""
        return self.layout(int(rng.integers(self.levels_in(split))), split)

    def first(self, count: int, split: str = "train") -> list[Layout]:
        """The first ``count`` levels of ``split`` (a fixed pool, e.g. held-out test layouts)."""
        return [self.layout(i, split) for i in range(min(count, self.levels_in(split)))]


@lru_cache(maxsize=1 << 14)
def _generated(source: GeneratorSource, seed: int) -> Layout:
    pick = np.random.default_rng([seed, 0x5EED])
    rows = int(pick.integers(source.rows[0], source.rows[1] + 1))
    cols = int(pick.integers(source.cols[0], source.cols[1] + 1))
    pieces = int(pick.integers(source.pieces[0], source.pieces[1] + 1))
    low, high = source.robots
    # drawn only for a range, so that a fixed count's levels stay those it always drew
    robots = int(pick.integers(low, high + 1)) if high > low else low
    if source.store:
        return generate_store(rows, cols, pieces, robots, seed)
    return generate_map(rows, cols, pieces, robots, source.walls, seed)


@dataclass(frozen=True)
class MapListSource:
    """A fixed list of maps; every draw picks one uniformly. A list is its own split."""

    maps: tuple[Layout, ...]

    def __post_init__(self) -> None:
        if not self.maps:
            raise LayoutSourceError("layouts: the list of maps is empty")

    @property
    def spec(self) -> str:
        return ",".join(layout.name for layout in self.maps)

    @property
    def n_robots(self) -> int:
        """The most robots a map has: the robot slots of every world of this source."""
        return max(m.n_robots for m in self.maps)

    @property
    def robot_range(self) -> tuple[int, int]:
        """(fewest, most) robots of a map."""
        return (min(m.n_robots for m in self.maps), self.n_robots)

    @property
    def max_shape(self) -> tuple[int, int]:
        return (max(m.height for m in self.maps), max(m.width for m in self.maps))

    @property
    def max_pieces(self) -> int:
        return max(m.n_pieces for m in self.maps)

    def levels_in(self, split: str) -> int:
        _check_split(split)
        return len(self.maps)

    def layout(self, level: int, split: str = "train") -> Layout:
        return self.maps[level]

    def draw(self, rng: np.random.Generator, split: str = "train") -> Layout:
        return self.maps[int(rng.integers(len(self.maps)))]

    def first(self, count: int, split: str = "train") -> list[Layout]:
        return list(self.maps[:count])


LayoutSource = GeneratorSource | MapListSource
#: What :func:`layout_source` accepts.
LayoutSpec = str | os.PathLike | Layout | dict | Sequence | GeneratorSource | MapListSource


def layout_source(spec: LayoutSpec) -> LayoutSource:
    """The :data:`LayoutSource` of ``spec`` (see the module doc); raises
    :class:`LayoutSourceError` naming what is wrong."""
    if isinstance(spec, (GeneratorSource, MapListSource)):
        return spec
    if isinstance(spec, dict):
        return GeneratorSource.from_table(spec)
    if isinstance(spec, str) and spec.strip().startswith("generated:"):
        return GeneratorSource.parse(spec)
    if isinstance(spec, str) and "," in spec and not os.path.exists(spec):
        spec = [part.strip() for part in spec.split(",") if part.strip()]
    items = [spec] if isinstance(spec, (str, os.PathLike, Layout)) else list(spec)
    maps: list[Layout] = []
    for item in items:
        if isinstance(item, (str, os.PathLike)) and Path(item).is_dir():
            files = sorted(Path(item).glob(f"*{MAP_SUFFIX}"))
            if not files:
                raise LayoutSourceError(f"layouts: folder {os.fspath(item)} has no *{MAP_SUFFIX}")
            items_here: list[Any] = files
        else:
            items_here = [item]
        for one in items_here:
            try:
                maps.append(load_map(one))
            except MapError as error:
                raise LayoutSourceError(f"layouts: {error}") from None
            except TypeError:
                raise LayoutSourceError(f"layouts: cannot read {one!r} as a map") from None
    return MapListSource(tuple(maps))


def _check_split(split: str) -> None:
    if split not in SPLITS:
        raise LayoutSourceError(f"split must be 'train', 'validation' or 'test', got {split!r}")


__all__ = [
    "GeneratorSource",
    "LayoutSource",
    "LayoutSourceError",
    "MapListSource",
    "SPLITS",
    "TEST_SEED_BASE",
    "VALIDATION_SEED_BASE",
    "layout_source",
]
