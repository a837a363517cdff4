"""The command line as a user runs it: subprocesses, exit codes, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

EXE = [sys.executable, "-m", "warehouse"]


def run(*args, cwd=None):
    return subprocess.run([*EXE, *args], capture_output=True, text=True, cwd=cwd, timeout=120)


def test_maps_lists_every_bundled_map():
    out = run("maps")
    assert out.returncode == 0
    assert "simple_3" in out.stdout and "16 steps, 584" in out.stdout
    assert "complex_4" in out.stdout and "26 steps, 774" in out.stdout
    assert "fleet_3" in out.stdout


def test_show_prints_the_map_and_plan():
    out = run("show", "simple_1")
    assert out.returncode == 0 and "S.#.." in out.stdout and "12 steps, return 188" in out.stdout


def test_solve_json():
    out = run("solve", "complex_2", "--json")
    data = json.loads(out.stdout)
    assert data["steps"] == 20 and data["return"] == 380 and len(data["actions"]) == 20


def test_rollout_optimal_is_optimally_performed():
    out = run("rollout", "complex_4", "--policy", "optimal")
    assert out.returncode == 0 and "optimally performed, return 774 in 26 steps" in out.stdout


def test_help_everywhere():
    for args in ([], ["maps"], ["show"], ["solve"], ["rollout"]):
        out = run(*args, "--help")
        assert out.returncode == 0 and "usage: warehouse" in out.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["show", "nope"], "no such map file or bundled map"),
        (["solve"], "the following arguments are required: map"),
        (["rollout", "--vision", "4"], "vision must be 0 or a positive odd integer"),
        (["rollout", "--max-steps", "x"], "invalid int value"),
        (["frobnicate"], "invalid choice"),
        ([], "required: COMMAND"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, message):
    out = run(*args)
    assert out.returncode == 2
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in out.stderr


def test_malformed_map_file_names_file_line_column(tmp_path):
    path = tmp_path / "bad.txt"
    path.write_text("S..\n.?.\n..G\n")
    out = run("show", str(path))
    assert out.returncode == 2
    assert (
        out.stderr.strip() == f"warehouse: error: {path}:2:2: unknown character '?' "
        "(expected one of #.GPS)"
    )
