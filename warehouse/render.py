"""Rendering, kept apart from the rules: text, numpy images and an optional window.

``to_ansi`` and ``to_rgb`` need only numpy. ``render_mode="human"`` opens a matplotlib
``Window`` when matplotlib is installed (``pip install -e '.[render]'``) and otherwise
prints the text of ``to_ansi`` to stdout (``TextWindow``), so every install can render.
"""

from __future__ import annotations

import sys
import time
import warnings

import numpy as np

from .types import FLOOR, GOAL, PIECE, WALL, Layout, State

#: Pixels per cell side in ``to_rgb``.
CELL_PIXELS = 24

COLOURS = {
    "floor": (235, 235, 230),
    "grid": (200, 200, 195),
    "wall": (60, 60, 70),
    "goal": (70, 170, 90),
    "piece": (230, 150, 30),
}
ROBOT_COLOURS = [(40, 90, 200), (200, 50, 60), (140, 60, 180), (20, 150, 160), (120, 80, 40)]


def lying_pieces(layout: Layout, state: State, world: int = 0) -> list[tuple[int, int]]:
    """(row, col) of the pieces still in world ``world``: where the layout puts them, or where
    they have moved to (``state.pieces``, docs/RULES.md section 10.2)."""
    cells = layout.pieces if state.pieces is None else state.pieces[world].tolist()
    return [tuple(cell) for cell, owner in zip(cells, state.owner[world]) if owner == -1]


def to_ansi(layout: Layout, state: State, world: int = 0) -> str:
    """The grid as text: the map legend with collected pieces gone and robots as digits.

    Robots are drawn ``0``-``9`` (then ``R``), active robots only; the last line gives the step
    and what each of the layout's robots carries.
    """
    grid = [[WALL if ch == WALL else FLOOR for ch in row] for row in layout.rows]
    gr, gc = layout.goal
    grid[gr][gc] = GOAL
    for r, c in lying_pieces(layout, state, world):
        grid[r][c] = PIECE
    carrying = state.carrying()[world]
    for i in range(state.n_robots):
        if state.active[world, i]:
            r, c = state.positions[world, i]
            grid[r][c] = str(i) if i < 10 else "R"
    status = ", ".join(  # the layout's robots: a robot range's absent ones are not shown
        f"robot_{i} {'carries ' + str(int(carrying[i])) if state.active[world, i] else 'done'}"
        for i in range(min(state.n_robots, layout.n_robots))
    )
    return "\n".join("".join(row) for row in grid) + f"\nstep {int(state.steps[world])}: {status}\n"


def _disc(size: int, radius: float) -> np.ndarray:
    centre = (size - 1) / 2
    yy, xx = np.mgrid[:size, :size]
    return (yy - centre) ** 2 + (xx - centre) ** 2 <= radius**2


def to_rgb(layout: Layout, state: State, world: int = 0, cell: int = CELL_PIXELS) -> np.ndarray:
    """(M * cell, N * cell, 3) uint8 image: walls dark, goal green, uncollected pieces orange
    diamonds, active robots discs of distinct colours, on a light floor with grid lines."""
    height, width = layout.shape
    image = np.empty((height * cell, width * cell, 3), dtype=np.uint8)
    image[:] = COLOURS["floor"]
    image[::cell, :] = COLOURS["grid"]
    image[:, ::cell] = COLOURS["grid"]

    def fill(r: int, c: int, colour, mask: np.ndarray | None = None) -> None:
        block = image[r * cell : (r + 1) * cell, c * cell : (c + 1) * cell]
        if mask is None:
            block[:] = colour
        else:
            block[mask] = colour

    for r, c in np.argwhere(layout.walls):
        fill(r, c, COLOURS["wall"])
    fill(*layout.goal, COLOURS["goal"])
    yy, xx = np.mgrid[:cell, :cell]
    centre = (cell - 1) / 2
    diamond = np.abs(yy - centre) + np.abs(xx - centre) <= cell * 0.3
    for r, c in lying_pieces(layout, state, world):
        fill(r, c, COLOURS["piece"], diamond)
    disc = _disc(cell, cell * 0.38)
    for i in range(state.n_robots):
        if state.active[world, i]:
            r, c = state.positions[world, i]
            fill(int(r), int(c), ROBOT_COLOURS[i % len(ROBOT_COLOURS)], disc)
    return image


#: matplotlib's backends that draw to files or memory only.
_NO_SCREEN = frozenset({"agg", "cairo", "pdf", "pgf", "ps", "svg", "template"})


class NoDisplayWarning(UserWarning):
    """``render_mode="human"`` with a matplotlib backend that shows nothing (no display)."""


class Window:
    """A matplotlib window for ``render_mode="human"`` (matplotlib is imported here); it
    warns once (:class:`NoDisplayWarning`) when the backend can show nothing."""

    def __init__(self, title: str, fps: float) -> None:
        import matplotlib.pyplot as plt

        reason = no_display()
        if reason is not None:
            warnings.warn(reason, NoDisplayWarning, stacklevel=4)

        self._plt = plt
        self._pause = 1.0 / fps
        # A figure of its own per window (a figure named after the env would be shared, and
        # matplotlib refuses a second one of the same name); the title goes on the window.
        self._figure = plt.figure()
        manager = getattr(self._figure.canvas, "manager", None)
        if manager is not None:
            manager.set_window_title(title)
        axes = self._figure.add_subplot()
        axes.set_axis_off()
        self._axes = axes
        self._image = None

    def show(self, layout: Layout, state: State) -> None:
        frame = to_rgb(layout, state)
        if self._image is None:
            self._image = self._axes.imshow(frame)
        else:
            self._image.set_data(frame)
        if self._plt.get_backend().lower() != "agg":
            self._plt.pause(self._pause)

    def close(self) -> None:
        self._plt.close(self._figure)


def no_display() -> str | None:
    """Why a ``render_mode="human"`` window would show nothing (matplotlib's backend draws
    to no screen: no display, or ``MPLBACKEND=Agg``), or None when it can show one."""
    import matplotlib

    backend = matplotlib.get_backend().lower()
    if backend in _NO_SCREEN:
        return (
            f"render_mode='human' shows nothing: matplotlib's backend is {backend!r} (no "
            "display); use render_mode='ansi' or 'rgb_array', or set MPLBACKEND to a "
            "window backend"
        )
    return None


class TextWindow:
    """``render_mode="human"`` without matplotlib: each frame's :func:`to_ansi` text, printed
    to stdout (a blank line between frames), ``fps`` frames a second on a terminal (at once
    into a pipe or a file, as a headless matplotlib window does)."""

    def __init__(self, fps: float = 4) -> None:
        self._pause = 1.0 / fps

    def show(self, layout: Layout, state: State) -> None:
        sys.stdout.write(to_ansi(layout, state) + "\n")
        sys.stdout.flush()
        if sys.stdout.isatty():
            time.sleep(self._pause)

    def close(self) -> None:
        pass


def open_window(title: str, fps: float) -> Window | TextWindow:
    """The viewer of ``render_mode="human"``: a matplotlib :class:`Window` when matplotlib can
    be imported, else a :class:`TextWindow` on stdout."""
    try:
        import matplotlib.pyplot  # noqa: F401
    except ImportError:
        return TextWindow(fps)
    return Window(title, fps)
