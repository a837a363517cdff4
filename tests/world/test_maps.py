"""Map files: the bundled maps, the round trip, and every malformed case with its message."""

from __future__ import annotations

import os
import re

import pytest

import warehouse
from tests.helpers import ROOT, THESIS_MAPS, write_map
from warehouse import Layout, MapError, format_layout, load_map, parse_map
from warehouse.maps import MAX_MAP_BYTES


@pytest.mark.parametrize("name", sorted(THESIS_MAPS))
def test_thesis_maps_are_exactly_those_of_the_rules(name):
    rows, steps, ret = THESIS_MAPS[name]
    layout = load_map(name)
    assert layout.rows == rows
    assert layout.name == name
    plan = warehouse.solve(layout)
    assert (plan.steps, plan.total_return, plan.min_steps) == (steps, ret, steps)
    assert plan.total_return == 200 * layout.n_pieces - plan.steps


def test_bundled_maps_include_a_fleet_and_a_larger_map():
    layouts = [load_map(n) for n in warehouse.bundled_maps()]
    assert set(THESIS_MAPS) <= set(warehouse.bundled_maps())
    assert any(lay.n_robots > 1 for lay in layouts)
    assert any(lay.height * lay.width > 49 for lay in layouts)


def test_layout_is_immutable_and_hashable():
    layout = load_map("simple_3")
    with pytest.raises(AttributeError):
        layout.rows = ()
    with pytest.raises(ValueError):
        layout.walls[0, 0] = True
    assert hash(layout) == hash(load_map("simple_3"))
    assert layout.pieces == ((0, 4), (3, 0), (4, 2))  # row-major
    assert layout.starts == ((0, 0),) and layout.goal == (4, 4)


def test_round_trip(map_name):
    layout = load_map(map_name)
    again = parse_map(format_layout(layout, comment="a comment\nover two lines"))
    assert again == layout
    assert format_layout(again) == format_layout(layout)


def test_load_by_path_and_comments_blank_lines_crlf(tmp_path):
    path = write_map(tmp_path, b"; comment\r\n\r\nS.P\r\n..G  \r\n\n; end\n", "tiny.txt")
    layout = load_map(path)
    assert layout.rows == ("S.P", "..G") and layout.name == "tiny"
    assert load_map(str(path)) == layout
    assert load_map(layout) is layout


def _error(tmp_path, text) -> MapError:
    path = write_map(tmp_path, text)
    with pytest.raises(MapError) as info:
        load_map(path)
    assert isinstance(info.value, ValueError)
    assert str(info.value).startswith(str(path))
    return info.value


@pytest.mark.parametrize(
    "text, line, column, pattern",
    [
        ("S..\n..\n..G\n", 2, 3, r"row has 2 cells but the first row \(line 1\) has 3"),
        ("; c\nS.G\n.x.\n", 3, 2, r"unknown character 'x'"),
        ("S..\n...\n", None, None, r"no goal 'G'"),
        ("S.G\n..G\n", 2, 3, r"second goal 'G' \(the first is at line 1, column 3\)"),
        ("..G\n...\n", None, None, r"no robot start 'S'"),
        ("", None, None, r"no rows \(the file is empty or holds only comments\)"),
        ("; only\n; comments\n\n", None, None, r"no rows"),
        ("SPG\n", 1, None, r"map is 1x3; it needs at least 2 rows and 2 columns"),
        ("S\nG\nP\n", 1, None, r"map is 3x1"),
        ("S.#.\n..#G\n", 2, 4, r"the goal cannot be reached from any robot start"),
        ("S.#P\n.G#.\n", 1, 4, r"this piece cannot be reached from any robot start"),
        ("SG#P\n..#.\n", 1, 4, r"this piece cannot be reached"),  # only through the goal
        (b"S.G\n.\xff.\n", 2, 2, r"bytes that are not valid UTF-8"),
    ],
)
def test_malformed_maps(tmp_path, text, line, column, pattern):
    error = _error(tmp_path, text)
    assert re.search(pattern, str(error)), str(error)
    assert (error.line, error.column) == (line, column)
    where = f":{line}" + (f":{column}" if column else "") if line else ""
    assert str(error).startswith(f"{error.source}{where}: ")


def test_undecodable_column_counts_characters(tmp_path):
    error = _error(tmp_path, b"S.G\n" + "é.".encode() + b"\xfe\n")
    assert (error.line, error.column) == (2, 3)


def test_absurdly_large_file_is_refused_without_being_read(tmp_path, monkeypatch):
    import builtins

    path = tmp_path / "huge.txt"
    with open(path, "wb") as handle:
        handle.truncate(50 * MAX_MAP_BYTES)  # sparse: 50 MiB of zero bytes
    real_open = builtins.open
    opened = []

    def watching_open(file, *args, **kwargs):
        opened.append(str(file))
        return real_open(file, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", watching_open)
    with pytest.raises(MapError, match=r"huge.txt: file is 52428800 bytes, more than the"):
        load_map(path)
    monkeypatch.undo()
    assert str(path) not in opened, "the size is checked before the file is opened"
    with pytest.raises(MapError, match="more than the"):
        parse_map(b"S" * (MAX_MAP_BYTES + 1))


def test_unknown_name_lists_bundled_maps():
    with pytest.raises(MapError, match=r"no_such_map: no such map file or bundled map \(bundled: "):
        load_map("no_such_map")


def test_unreadable_path(tmp_path):
    with pytest.raises(MapError, match="cannot read the file"):
        load_map(tmp_path)  # a directory


def test_with_robots_adds_starts_near_the_existing_ones():
    layout = load_map("simple_3")
    four = layout.with_robots(4)
    assert four.starts == ((0, 0), (0, 1), (0, 2), (1, 0))
    assert four.pieces == layout.pieces and four.goal == layout.goal
    assert four.with_robots(1) == layout
    fleet = load_map("fleet_3")
    assert fleet.with_robots(2).starts == fleet.starts[:2]
    with pytest.raises(ValueError, match="room for"):
        Layout(("SG", "P.")).with_robots(3)


@pytest.mark.slow
def test_names_load_after_a_non_editable_install(tmp_path):
    """Build the wheel, install it into a folder and load a map by name from elsewhere."""
    import subprocess
    import sys

    target = tmp_path / "site"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "-q",
            "--no-deps",
            "--no-build-isolation",
            "--target",
            str(target),
            str(ROOT),
        ],
        check=True,
        capture_output=True,
    )
    code = (
        "import warehouse, sys; "
        "assert warehouse.__file__.startswith(sys.argv[1]), warehouse.__file__; "
        "print(sorted(warehouse.bundled_maps()), warehouse.load_map('complex_4').shape)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(target)],
        cwd=tmp_path,
        check=True,
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": str(target)},
    ).stdout
    assert "'complex_4'" in out and "(7, 7)" in out


def test_grid_layers_are_breadth_first_distances_sorted_row_major():
    """The one grid search (map checks, generator, robot placement) against distances
    computed by relaxing every cell until nothing changes."""
    import numpy as np

    from warehouse.types import grid_layers

    rng = np.random.default_rng(5)
    for _ in range(20):
        h, w = rng.integers(2, 8, size=2)
        wall = rng.random((h, w)) < 0.3
        wall[0, 0] = False
        layers = grid_layers(h, w, [(0, 0)], lambda r, c, wall=wall: not wall[r, c])
        dist = {(0, 0): 0}
        changed = True
        while changed:  # Bellman-Ford on the grid graph
            changed = False
            for r in range(h):
                for c in range(w):
                    if wall[r, c]:
                        continue
                    near = [dist[n] + 1 for n in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1))
                            if n in dist]  # fmt: skip
                    if near and min(near) < dist.get((r, c), 10**9):
                        dist[(r, c)] = min(near)
                        changed = True
        assert {cell: k for k, layer in enumerate(layers) for cell in layer} == dist
        assert all(layer == sorted(layer) for layer in layers)
    stopped = grid_layers(1, 3, [(0, 0)], lambda r, c: True, expands=lambda r, c: c != 1)
    assert stopped == [[(0, 0)], [(0, 1)]], "a cell that does not expand ends its path"


@pytest.mark.parametrize(
    "name, shape, robots, pieces, optimum",
    [
        ("fleet_5_depot", (11, 11), 5, 4, None),  # past the exact search: graded by a bound
        ("fleet_6_aisles", (9, 14), 6, 6, 1139),
    ],
)
def test_the_examples_own_fleet_maps_are_what_docs_fleets_says(name, shape, robots, pieces,
                                                                optimum):  # fmt: skip
    """examples/maps/: two fleet maps no preset was tuned on (docs/FLEETS.md, "Larger
    fleets"), loaded by path as a user's own map is, with the team optimum the doc grades
    against where the exact team search finishes."""
    layout = load_map(str(ROOT / "examples" / "maps" / f"{name}.txt"))
    assert (layout.height, layout.width, layout.n_robots, layout.n_pieces) == (
        *shape, robots, pieces)  # fmt: skip
    if optimum is not None:
        plan = warehouse.solve(layout)
        assert plan.total_return == optimum
