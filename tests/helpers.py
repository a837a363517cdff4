"""Helpers shared by test files (test files never import each other): the thesis maps with
their optima, file and comparison helpers. Fixtures live in ``tests/conftest.py``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import warehouse

#: The repository root (the folder holding pyproject.toml).
ROOT = Path(__file__).resolve().parent.parent

#: docs/RULES.md section 4.2: the thesis maps exactly as given there, with their optimum
#: (steps, return).
THESIS_MAPS = {
    "simple_1": (("S.#..", "..#.P", "....#", ".##..", "....G"), 12, 188),
    "simple_3": (("S..#P", ".#...", ".#.#.", "P..#.", ".#P.G"), 16, 584),
    "complex_2": (
        ("S.#....", "..#.##.", ".##..#P", "....##.", ".##....", "P#..##.", "...#..G"),
        20,
        380,
    ),
    "complex_4": (
        ("S..#...", ".#.#.#P", ".#...#.", ".#.###.", "P#.....", "...#.#.", ".#P#P#G"),
        26,
        774,
    ),
}

#: Every bundled map, sorted.
ALL_MAPS = warehouse.bundled_maps()


def write_map(tmp_path: Path, text: str | bytes, name: str = "m.txt") -> Path:
    """Write map text (or raw bytes) to ``tmp_path / name`` and return the path."""
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def same(a, b) -> bool:
    """Deep equality of env outputs: dicts, tuples and lists element-wise, numpy arrays by
    dtype and value, everything else by type and value."""
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return type(a) is type(b) and a == b
