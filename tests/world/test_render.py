"""Rendering: text and numpy images, and the optional window without a display."""

from __future__ import annotations

import sys

import numpy as np
import pytest

import warehouse
from warehouse import RIGHT
from warehouse.render import CELL_PIXELS, COLOURS, ROBOT_COLOURS


def test_ansi_shows_the_grid_robots_and_collected_pieces():
    env = warehouse.parallel_env(map="simple_3", render_mode="ansi")
    env.reset()
    text = env.render()
    assert text.splitlines()[:5] == ["0..#P", ".#...", ".#.#.", "P..#.", ".#P.G"]
    assert "step 0: robot_0 carries 0" in text
    for action in warehouse.solve("simple_3").actions[:4]:
        env.step({"robot_0": action})
    assert "step 4" in env.render()


def test_rgb_array_distinguishes_cells_on_a_non_square_map():
    layout = warehouse.parse_map("S.#P\n.S..\n...G\n")
    env = warehouse.parallel_env(map=layout, render_mode="rgb_array")
    env.reset()
    frame = env.render()
    c = CELL_PIXELS
    assert frame.shape == (3 * c, 4 * c, 3) and frame.dtype == np.uint8

    def centre(r, col):
        return tuple(frame[r * c + c // 2, col * c + c // 2])

    assert centre(0, 2) == COLOURS["wall"]
    assert centre(2, 3) == COLOURS["goal"]
    assert centre(0, 3) == COLOURS["piece"]
    assert centre(0, 0) == ROBOT_COLOURS[0] and centre(1, 1) == ROBOT_COLOURS[1]
    assert centre(0, 1) == COLOURS["floor"]
    assert (
        len({centre(0, 2), centre(2, 3), centre(0, 3), centre(0, 0), centre(1, 1), centre(0, 1)})
        == 6
    )


def test_rgb_after_collecting_a_piece():
    env = warehouse.parallel_env(map=warehouse.parse_map("SP\n.G\n"), render_mode="rgb_array")
    env.reset()
    env.step({"robot_0": RIGHT})
    frame = env.render()
    c = CELL_PIXELS
    assert tuple(frame[c // 2, c + c // 2]) == ROBOT_COLOURS[0]
    assert tuple(frame[c // 2, c // 2]) == COLOURS["floor"]


def test_human_mode_works_without_a_display():
    env = warehouse.parallel_env(map="simple_1", render_mode="human")
    env.reset()
    assert env.render() is None
    env.step({"robot_0": RIGHT})
    env.close()


def test_render_without_mode_warns_and_returns_none():
    env = warehouse.parallel_env(map="simple_1")
    env.reset()
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert env.render() is None


def test_human_mode_without_matplotlib_prints_the_text(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)
    env = warehouse.parallel_env(map="simple_1", render_mode="human")
    env.reset()  # renders the start
    env.step({"robot_0": RIGHT})  # and every step
    assert env.render() is None
    env.close()
    frames = capsys.readouterr().out.split("\n\n")
    assert frames[0].startswith("0.#..\n") and "step 0: robot_0 carries 0" in frames[0]
    assert frames[1].startswith(".0#..\n") and "step 1:" in frames[1]
