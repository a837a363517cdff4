"""Map files: parse, validate, format and find them by name.

The format (docs/RULES.md section 4.1) is one character per cell and one line per row::

    #  wall        .  floor        G  the goal (exactly one)
    P  a piece     S  a robot start (robots numbered row-major)

Lines starting with ``;`` are comments, blank lines are ignored, trailing whitespace is dropped
and every row has the same length. Errors raise :class:`MapError` with a message of the form
``FILE:LINE:COL: problem`` (the column where it applies), lines and columns counted from 1 in
the file as written.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from importlib import resources
from pathlib import Path

from .types import CELL_CHARS, GOAL, START, WALL, Layout, grid_layers

#: Files larger than this are refused before they are read.
MAX_MAP_BYTES = 1 << 20
MAP_SUFFIX = ".txt"


class MapError(ValueError):
    """A map that cannot be used; ``source``, ``line`` and ``column`` say where (1-based)."""

    def __init__(
        self, source: str, problem: str, line: int | None = None, column: int | None = None
    ) -> None:
        self.source, self.problem, self.line, self.column = source, problem, line, column
        where = source
        if line is not None:
            where += f":{line}"
            if column is not None:
                where += f":{column}"
        super().__init__(f"{where}: {problem}")


def parse_map(text: str | bytes, source: str = "<string>", name: str | None = None) -> Layout:
    """Parse map text (or raw bytes, which must be UTF-8) into a validated :class:`Layout`."""
    if isinstance(text, str):
        raw_lines: list[bytes | str] = list(text.split("\n"))
    else:
        if len(text) > MAX_MAP_BYTES:
            raise MapError(
                source, f"map is {len(text)} bytes, more than the {MAX_MAP_BYTES} allowed"
            )
        raw_lines = list(text.split(b"\n"))
    rows: list[str] = []
    row_lines: list[int] = []  # file line number of each row
    for number, raw in enumerate(raw_lines, start=1):
        line = _decode(raw, source, number)
        line = line.rstrip()
        if not line or line.startswith(";"):
            continue
        if rows and len(line) != len(rows[0]):
            raise MapError(
                source,
                f"row has {len(line)} cells but the first row (line {row_lines[0]}) has "
                f"{len(rows[0])}",
                number,
                min(len(line), len(rows[0])) + 1,
            )
        for col, ch in enumerate(line, start=1):
            if ch not in CELL_CHARS:
                raise MapError(
                    source,
                    f"unknown character {ch!r} (expected one of {''.join(CELL_CHARS)})",
                    number,
                    col,
                )
        rows.append(line)
        row_lines.append(number)
    if not rows:
        raise MapError(source, "map has no rows (the file is empty or holds only comments)")
    if len(rows) < 2 or len(rows[0]) < 2:
        raise MapError(
            source,
            f"map is {len(rows)}x{len(rows[0])}; it needs at least 2 rows and 2 columns",
            row_lines[0],
        )
    layout = Layout(tuple(rows), name=name or Path(source).stem)
    _check_cells(layout, source, row_lines)
    return layout


def _decode(raw: bytes | str, source: str, number: int) -> str:
    if isinstance(raw, str):
        return raw
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as error:
        column = len(raw[: error.start].decode("utf-8", errors="replace")) + 1
        raise MapError(source, "bytes that are not valid UTF-8", number, column) from None


def _check_cells(layout: Layout, source: str, row_lines: list[int]) -> None:
    def at(cell: tuple[int, int]) -> tuple[int, int]:
        return row_lines[cell[0]], cell[1] + 1

    goals = layout._cells(GOAL)
    if not goals:
        raise MapError(source, f"map has no goal {GOAL!r}")
    if len(goals) > 1:
        raise MapError(
            source,
            f"map has a second goal {GOAL!r} (the first is at "
            f"line {at(goals[0])[0]}, column {at(goals[0])[1]})",
            *at(goals[1]),
        )
    if not layout.starts:
        raise MapError(source, f"map has no robot start {START!r}")
    reachable = _reachable(layout)
    if layout.goal not in reachable:
        raise MapError(source, "the goal cannot be reached from any robot start", *at(layout.goal))
    for piece in layout.pieces:
        if piece not in reachable:
            raise MapError(source, "this piece cannot be reached from any robot start", *at(piece))


def _reachable(layout: Layout) -> set[tuple[int, int]]:
    """Cells a robot can enter from some start; the goal ends the episode, so paths stop there."""
    rows = layout.rows
    layers = grid_layers(
        layout.height,
        layout.width,
        layout.starts,
        passable=lambda r, c: rows[r][c] != WALL,
        expands=lambda r, c: rows[r][c] != GOAL,
    )
    return {cell for layer in layers for cell in layer}


def format_layout(layout: Layout, comment: str | None = None) -> str:
    """The map file text of ``layout``; ``parse_map(format_layout(x)) == x``."""
    header = "".join(f"; {line}\n" for line in comment.splitlines()) if comment else ""
    return header + "\n".join(layout.rows) + "\n"


def _bundled_dir() -> Path:
    installed = resources.files("warehouse") / "_bundled_maps"
    if installed.is_dir():
        return Path(str(installed))
    return Path(__file__).resolve().parent.parent / "maps"  # source checkout / editable install


def bundled_maps() -> list[str]:
    """Names of the maps shipped with the package, sorted."""
    return sorted(p.stem for p in _bundled_dir().glob(f"*{MAP_SUFFIX}"))


def read_map_file(path: str | os.PathLike[str]) -> Layout:
    """Parse the map file at ``path``; refuses files over :data:`MAX_MAP_BYTES` unread."""
    source = os.fspath(path)
    try:
        size = os.stat(source).st_size
        if size > MAX_MAP_BYTES:
            raise MapError(source, f"file is {size} bytes, more than the {MAX_MAP_BYTES} allowed")
        with open(source, "rb") as handle:
            data = handle.read(MAX_MAP_BYTES + 1)
    except OSError as error:
        raise MapError(source, f"cannot read the file ({error.strerror or error})") from None
    return parse_map(data, source=source, name=Path(source).stem)


#: Names that load without a file: ``(pattern, loader)``, tried in order by :func:`load_map`
#: (the generator registers its ``generated-...`` names: :mod:`warehouse.generator`).
NAME_LOADERS: list[tuple[re.Pattern, Callable[[str], Layout]]] = []


def register_name_loader(pattern: re.Pattern, loader: Callable[[str], Layout]) -> None:
    """Make :func:`load_map` build maps whose name matches ``pattern`` with ``loader``."""
    NAME_LOADERS.append((pattern, loader))


def load_map(name_or_path: str | os.PathLike[str] | Layout) -> Layout:
    """A bundled map by name (``"simple_3"``), a map file by path, or a generated map by
    the name :func:`warehouse.generate_map` gave it; a Layout passes through."""
    if isinstance(name_or_path, Layout):
        return name_or_path
    text = os.fspath(name_or_path)
    bundled = _bundled_dir() / f"{text}{MAP_SUFFIX}"
    if os.sep not in text and "/" not in text and bundled.is_file():
        return read_map_file(bundled)
    if os.path.exists(text):
        return read_map_file(text)
    for pattern, loader in NAME_LOADERS:
        if pattern.fullmatch(text):
            return loader(text)
    names = ", ".join(bundled_maps())
    raise MapError(text, f"no such map file or bundled map (bundled: {names})")
