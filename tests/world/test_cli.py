"""The world's command line: maps, show, solve, rollout, one-line errors, plugin commands.

Everything runs in-process through ``warehouse.cli.main``, except one smoke test of the
installed ``warehouse`` console script.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import re
import shutil
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

import warehouse
import warehouse.cli
from warehouse.cli import COMMANDS_GROUP, main


@pytest.mark.xdist_group("bundled_fleets")  # with tests/world/test_fleet_solver.py
@pytest.mark.slow
def test_maps_lists_every_bundled_map(capsys):
    assert main(["maps"]) == 0
    out = capsys.readouterr().out
    assert "simple_3" in out and "16 steps, 584" in out
    assert "complex_4" in out and "26 steps, 774" in out
    assert "fleet_3" in out
    names = [line.split()[0] for line in out.splitlines()[1:]]
    assert names == warehouse.bundled_maps()
    assert main(["maps", "fleet_3", "nosuchmap"]) == 2  # checked before anything is solved
    assert "nosuchmap" in capsys.readouterr().err


def test_show_prints_the_map_and_plan(capsys):
    assert main(["show", "simple_1"]) == 0
    out = capsys.readouterr().out
    assert "S.#.." in out and "12 steps, return 188" in out


def test_solve_json(capsys):
    assert main(["solve", "complex_2", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["steps"] == 20 and data["return"] == 380 and len(data["actions"]) == 20


def test_rollout_optimal_is_optimally_performed(capsys):
    assert main(["rollout", "complex_4", "--policy", "optimal"]) == 0
    assert "optimally performed, return 774 in 26 steps" in capsys.readouterr().out


@pytest.mark.parametrize("args", [[], ["maps"], ["show"], ["solve"], ["rollout"]])
def test_help_everywhere(args, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([*args, "--help"])
    assert exit_.value.code == 0
    assert "usage: warehouse" in capsys.readouterr().out


def one_error_line(capsys) -> str:
    """The single stderr line of a failed command; nothing on stdout."""
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err
    return lines[0]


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
def test_bad_input_exits_2_with_one_line(args, message, capsys):
    assert main(args) == 2
    line = one_error_line(capsys)
    assert line.startswith("warehouse: error: ") and message in line


def test_malformed_map_file_names_file_line_column(tmp_path, capsys):
    path = tmp_path / "bad.txt"
    path.write_text("S..\n.?.\n..G\n")
    assert main(["show", str(path)]) == 2
    assert one_error_line(capsys) == (
        f"warehouse: error: {path}:2:2: unknown character '?' (expected one of #.GPS)"
    )


def test_console_script_smoke():
    """The installed ``warehouse`` script (from pyproject's [project.scripts]) runs."""
    script = shutil.which("warehouse", path=str(Path(sys.executable).parent))
    assert script is not None, "the warehouse console script is not installed"
    out = subprocess.run(
        [script, "solve", "simple_3"], capture_output=True, text=True, timeout=60, check=False
    )
    assert out.returncode == 0 and out.stdout.startswith("16 steps, return 584: "), out.stderr


# -- plugin commands through the "warehouse.commands" entry points ---------------------------


class FakeEntryPoint:
    """Stands in for an ``importlib.metadata.EntryPoint``: ``load()`` returns ``target`` or
    raises it when it is an exception."""

    def __init__(self, name: str, target) -> None:
        self.name, self.target = name, target

    def load(self):
        if isinstance(self.target, BaseException):
            raise self.target
        return self.target


def add_hello(sub) -> None:
    p = sub.add_parser("hello", help="say hello")
    p.add_argument("--name", default="world")
    p.set_defaults(func=lambda args: print(f"hello {args.name}"))


def add_then_fail(sub) -> None:
    sub.add_parser("half", help="added before the plugin fails").set_defaults(func=print)
    raise RuntimeError("broken plugin\nsecond line")


@pytest.fixture
def plugins(monkeypatch):
    """Replace the installed entry points of the group with the given fakes."""

    def install(*entries: FakeEntryPoint) -> None:
        def entry_points(*, group: str):
            assert group == COMMANDS_GROUP
            return list(entries)

        monkeypatch.setattr(warehouse.cli.metadata, "entry_points", entry_points)

    return install


def test_a_plugin_adds_a_command(plugins, capsys):
    plugins(FakeEntryPoint("demo", add_hello))
    assert main(["hello", "--name", "robots"]) == 0
    assert capsys.readouterr().out == "hello robots\n"
    assert warehouse.cli.build_parser().plugin_failures == {}


def test_a_failing_plugin_leaves_the_world_commands_working(plugins, capsys):
    plugins(
        FakeEntryPoint("missing", ModuleNotFoundError("No module named 'torch'")),
        FakeEntryPoint("half", add_then_fail),
        FakeEntryPoint("demo", add_hello),
    )
    parser = warehouse.cli.build_parser()
    assert parser.plugin_failures == {
        "missing": "ModuleNotFoundError: No module named 'torch'",
        "half": "RuntimeError: broken plugin",
    }
    assert main(["solve", "simple_1"]) == 0 and "12 steps" in capsys.readouterr().out
    assert main(["hello"]) == 0 and capsys.readouterr().out == "hello world\n"
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert "half" not in commands.choices, "a failed plugin's commands are taken out again"
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "half" not in capsys.readouterr().out


def test_a_failing_plugin_is_reported_only_for_an_unknown_command(plugins, capsys):
    plugins(FakeEntryPoint("trainers", ModuleNotFoundError("No module named 'torch'")))
    assert main(["train"]) == 2
    line = one_error_line(capsys)
    assert "invalid choice: 'train'" in line
    assert line.endswith(
        "(plugin 'trainers' failed to load: ModuleNotFoundError: No module named 'torch')"
    )
    assert main(["solve"]) == 2
    assert "failed to load" not in one_error_line(capsys), "a known command's error is its own"


def test_the_trainers_commands_are_declared_as_an_entry_point():
    """pyproject.toml declares ``trainers.cli:add_commands``; read from the installed metadata
    without importing it."""
    entries = {e.name: e.value for e in metadata.entry_points(group=COMMANDS_GROUP)}
    assert entries.get("trainers") == "trainers.cli:add_commands"


# -- version, descriptions, closed pipes, counts ---------------------------------------------

WORLD_COMMANDS = ("maps", "show", "solve", "rollout")


def test_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    out = capsys.readouterr().out
    assert re.fullmatch(r"warehouse-rl \d+\.\d+\.\d+\n", out), out
    assert out == f"warehouse-rl {metadata.version('warehouse-rl')}\n"
    assert metadata.version("warehouse-rl") == warehouse.__version__, "one version number"


@pytest.mark.parametrize("command", WORLD_COMMANDS)
def test_every_world_command_has_a_description(command, capsys):
    sub = next(
        a
        for a in warehouse.cli.build_parser()._actions
        if isinstance(a, argparse._SubParsersAction)
    )
    description = sub.choices[command].description
    assert description and len(description) > 40, "a sentence, not only the one-line help="
    with pytest.raises(SystemExit):
        main([command, "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    assert " ".join(description.split()) in help_text


class ClosedPipe(io.TextIOBase):
    """A stdout whose reader has gone: writing (or only flushing) raises BrokenPipeError."""

    def __init__(self, on_write: bool) -> None:
        self.on_write = on_write

    def writable(self) -> bool:
        return True

    def write(self, text: str) -> int:
        if self.on_write:
            raise BrokenPipeError(32, "Broken pipe")
        return len(text)

    def flush(self) -> None:
        raise BrokenPipeError(32, "Broken pipe")


@pytest.mark.parametrize("on_write", [True, False], ids=["on write", "on flush"])
def test_a_closed_pipe_ends_quietly_with_status_0(on_write, monkeypatch, capsys):
    """``warehouse maps | head -1``: no "Broken pipe" message, no traceback, exit 0 (two
    maps here: all of them take seconds to solve, and the pipe closes at the first line)."""
    pipe = ClosedPipe(on_write)
    monkeypatch.setattr(sys, "stdout", pipe)
    assert main(["maps", "simple_1", "fleet_split"]) == 0
    assert sys.stdout is not pipe, "stdout now points at the null device"
    print("more output goes nowhere")
    sys.stdout.close()
    assert capsys.readouterr().err == ""


def test_counts_are_singular_for_one(tmp_path, capsys):
    one = tmp_path / "one.txt"
    one.write_text("SPG\n...\n")  # 1 piece, 1 robot, a plan of 2 steps
    assert main(["show", str(one)]) == 0
    out = capsys.readouterr().out
    assert "2x3, 1 piece, 1 robot\n" in out
    assert "optimal plan for robot_0: 2 steps, return 198, 1 of 1 piece\n" in out
    step = tmp_path / "step.txt"
    step.write_text("SG\n..\n")  # no piece, a plan of 1 step
    assert main(["solve", str(step)]) == 0
    assert capsys.readouterr().out == "1 step, return -1: right\n"
    assert main(["rollout", str(step), "--policy", "optimal"]) == 0
    out = capsys.readouterr().out
    assert "return -1 in 1 step, 0 of 0 pieces (optimum -1 in 1 step)" in out
    assert main(["show", "fleet_3"]) == 0
    assert "7x9, 4 pieces, 3 robots\n" in capsys.readouterr().out
    assert warehouse.text.count(1, "episode") == "1 episode"
    assert warehouse.text.count(2, "episode") == "2 episodes"


#: Run in a fresh interpreter: a Ctrl-C (KeyboardInterrupt) lands while ``warehouse.env`` is
#: being imported by the command's entry point, as one did in 2 of 15 tries by hand.
_CTRL_C_WHILE_IMPORTING = """
import sys
class CtrlC:
    def find_spec(self, name, path=None, target=None):
        if name == "warehouse.env":
            raise KeyboardInterrupt
sys.meta_path.insert(0, CtrlC())
from importlib.metadata import entry_points
(script,) = [e for e in entry_points(group="console_scripts") if e.name == "warehouse"]
sys.exit(script.load()())
"""


def test_ctrl_c_while_the_package_imports_ends_in_one_line_and_130():
    """The installed ``warehouse`` script's target imports the package inside its main:
    a Ctrl-C during that import prints one line and exits 130, no traceback."""
    out = subprocess.run(
        [sys.executable, "-c", _CTRL_C_WHILE_IMPORTING, "maps"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.stderr.strip().splitlines() == ["warehouse: interrupted"], out.stderr
    assert out.returncode == 130 and out.stdout == ""


#: Installed as ``sitecustomize`` of a fresh ``python -m warehouse``: a real SIGINT arrives
#: while ``warehouse.env`` is imported by the package (before ``__main__`` runs).
_SIGINT_WHILE_IMPORTING = """
import os, signal, sys
class CtrlC:
    def find_spec(self, name, path=None, target=None):
        if name == "warehouse.env":
            sys.meta_path.remove(self)
            os.kill(os.getpid(), signal.SIGINT)
sys.meta_path.insert(0, CtrlC())
"""


def test_ctrl_c_while_python_m_warehouse_imports_ends_in_one_line_and_130(tmp_path):
    (tmp_path / "sitecustomize.py").write_text(_SIGINT_WHILE_IMPORTING)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), *sys.path])}
    out = subprocess.run(
        [sys.executable, "-m", "warehouse", "maps", "simple_1"],
        capture_output=True, text=True, timeout=120, env=env,
    )  # fmt: skip
    assert out.stderr.strip().splitlines() == ["warehouse: interrupted"], out.stderr
    assert out.returncode == 130 and out.stdout == ""
    # and the command itself still runs with its own Ctrl-C handling once loaded
    out = subprocess.run(
        [sys.executable, "-m", "warehouse", "maps", "simple_1"],
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert out.returncode == 0 and "12 steps, 188" in out.stdout
