"""Shared fixtures: the bundled maps and their SPEC figures."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

import warehouse  # noqa: E402

#: SPEC section 3: the thesis maps exactly as given there, with their optimum.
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

ALL_MAPS = warehouse.bundled_maps()


@pytest.fixture(params=ALL_MAPS)
def map_name(request) -> str:
    return request.param


def write_map(tmp_path, text: str | bytes, name: str = "m.txt"):
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path
