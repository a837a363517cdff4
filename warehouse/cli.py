"""warehouse: the world's maps, exact solver and rollouts from the shell, plus plugin commands.

Every bad input (unknown map, malformed map file, bad option) ends with exit status 2 and one
line on stderr, never a traceback.

The world commands (``maps``, ``show``, ``solve``, ``rollout``) live here. Further commands
come from installed packages through the entry-point group ``warehouse.commands``: each entry
point names a callable ``add_commands(subparsers)`` that adds its subcommands with
``subparsers.add_parser(...)`` and sets ``func`` on each (``trainers.cli:add_commands`` adds
``train``, ``evaluate``, ``reproduce``, ``report`` and ``sweep``). This module never imports
a plugin itself.

A plugin that fails to load or to register (missing dependency, bug, a name clash) never
breaks the world commands: whatever it had added is removed again, and nothing is printed
unless the user asks for a command the parser does not know; that usage error's one line
then ends with which plugins failed and why, e.g. ``... (plugin 'trainers' failed to load:
ModuleNotFoundError: No module named 'torch')``.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from collections.abc import Sequence
from importlib import metadata

import numpy as np

from . import __version__
from .ceiling import gamma_ceiling
from .env import WarehouseEnv
from .episodes import run_episode
from .fleet_ceiling import GammaBracket, fleet_gamma_bracket
from .fleet_solver import FleetSolution
from .generator import generate_map, generated_text, parse_size
from .layouts import SPLITS, layout_source
from .maps import bundled_maps, load_map
from .solver import SolverError, solve
from .text import count
from .types import ACTION_NAMES, COLLECT_MODES, Layout, n_actions

EXIT_USAGE = 2
#: The exit status of a command stopped by SIGTERM (128 + 15).
EXIT_TERMINATED = 143
#: The entry-point group through which other packages add subcommands.
COMMANDS_GROUP = "warehouse.commands"


class UsageError(Exception):
    """A problem with what the user asked for; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    plugin_failures: dict[str, str] = {}  # set by build_parser

    def error(self, message: str) -> None:  # one line, not usage + message
        raise UsageError(f"{message} (see '{self.prog} --help')")


def version() -> str:
    """``warehouse-rl X.Y.Z``: the installed distribution's version, else the package's."""
    try:
        number = metadata.version("warehouse-rl")
    except metadata.PackageNotFoundError:  # run from a source tree that is not installed
        number = __version__
    return f"warehouse-rl {number}"


def _is_source(text: str) -> bool:
    """A layout source rather than one map: a generator spec, a folder or a comma list."""
    return text.startswith("generated:") or "," in text or os.path.isdir(text)


def _layouts(args: argparse.Namespace) -> list[Layout]:
    """The map of ``args``, or ``--count`` layouts drawn from a layout source (seeded by
    ``--seed``, from ``--split``), printed by the callers one after the other."""
    if not _is_source(args.map):
        return [_layout(args)]
    source = layout_source(args.map)
    rng = np.random.default_rng(args.seed)
    drawn = [source.draw(rng, args.split) for _ in range(args.count)]
    print(f"{count(len(drawn), 'layout')} drawn from {source.spec} ({args.split} split, "
          f"seed {args.seed})")  # fmt: skip
    return drawn


def _layout(args: argparse.Namespace) -> Layout:
    """The map of ``args``, with ``--robots`` robots when given."""
    layout = load_map(args.map)
    robots = getattr(args, "robots", None)
    if robots is None:
        return layout
    if robots < 1:
        raise UsageError(f"--robots must be at least 1, got {robots}")
    return layout.with_robots(robots)


def _optimum(plan) -> str:
    """``16 steps, 584``; a fleet's ``14 steps, 773 (team)``, or its plan and bound."""
    text = f"{count(plan.steps, 'step')}, {plan.total_return:g}"
    if not isinstance(plan, FleetSolution):
        return text
    if plan.exact:
        return f"{text} (team)"
    return f"at most {plan.bound:g} (team; a plan of {text})"


def _gamma(value: float) -> float:
    if not 0 < value <= 1:
        raise UsageError(f"--gamma must be in (0, 1], got {value:g}")
    return value


def _ceiling_text(layout: Layout, gamma: float) -> str:
    """``16 steps, 584`` (with its pieces when it leaves some), or why there is none."""
    try:
        c = gamma_ceiling(layout, gamma)
    except SolverError:
        return "too large to solve"
    text = f"{count(c.steps, 'step')}, {c.total_return:g}"
    if layout.n_robots > 1:
        text += " (team)"
    if c.pieces < layout.n_pieces:
        text += f" ({c.pieces} of {layout.n_pieces} pieces)"
    return text


def _team_summary(plan: FleetSolution) -> str:
    what = "team optimum" if plan.exact else "best team plan found"
    line = (
        f"{what} for {count(plan.n_robots, 'robot')}: makespan {count(plan.makespan, 'step')}, "
        f"{plan.sum_of_steps} robot-steps, return {plan.total_return:g}, {plan.pieces} of "
        f"{count(plan.n_pieces, 'piece')}"
    )
    if not plan.exact:
        line += (
            f" (not proven optimal: the optimum lies in [{plan.lower:g}, {plan.upper:g}], "
            f"found by {plan.method})"
        )
    return line


def _robot_lines(plan: FleetSolution) -> list[str]:
    """One line per robot: its steps, return and moves."""
    lines = []
    for i, (steps, ret) in enumerate(zip(plan.robot_steps, plan.returns)):
        moves = " ".join(ACTION_NAMES[joint[i]] for joint in plan.actions[:steps])
        lines.append(f"robot_{i}: {count(steps, 'step')}, return {ret:g}: {moves}")
    return lines


def cmd_maps(args: argparse.Namespace) -> None:
    gamma = _gamma(args.gamma)
    rows = [
        ("map", "size", "pieces", "robots", "optimum (steps, return)", f"gamma {gamma:g} ceiling")
    ]
    layouts = [load_map(name) for name in args.names or bundled_maps()]  # bad names first
    for layout in layouts:
        try:
            optimum = _optimum(solve(layout))
        except ValueError:
            optimum = "too large to solve"
        rows.append(
            (
                layout.name,
                f"{layout.height}x{layout.width}",
                str(layout.n_pieces),
                str(layout.n_robots),
                optimum,
                _ceiling_text(layout, gamma),
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())


def cmd_show(args: argparse.Namespace) -> None:
    for layout in _layouts(args):
        _show(layout, args)


def _show(layout: Layout, args: argparse.Namespace) -> None:
    print(
        f"{layout.name}: {layout.height}x{layout.width}, {count(layout.n_pieces, 'piece')}, "
        f"{count(layout.n_robots, 'robot')}"
    )
    print("\n".join(layout.rows))
    plan = solve(layout, collect=args.collect, capacity=args.capacity)
    if isinstance(plan, FleetSolution):
        print(_team_summary(plan))
        print("\n".join(_robot_lines(plan)))
        return
    moves = " ".join(ACTION_NAMES[a] for a in plan.actions)
    print(
        f"optimal plan for robot_0: {count(plan.steps, 'step')}, return "
        f"{plan.total_return:g}, {plan.pieces} of {count(layout.n_pieces, 'piece')}"
    )
    print(f"actions: {moves}")


def cmd_solve(args: argparse.Namespace) -> None:
    for layout in _layouts(args):
        _solve(layout, args)


def _solve(layout: Layout, args: argparse.Namespace) -> None:
    plan = solve(layout, collect=args.collect, capacity=args.capacity)
    ceiling = None
    if args.gamma is not None:
        ceiling = _ceiling_or_bracket(layout, _gamma(args.gamma), args)
    if isinstance(plan, FleetSolution):
        if args.json:
            data = plan.as_dict()
            keys = (
                "steps", "return", "actions", "makespan", "sum_of_steps", "exact", "bound",
                "lower", "upper", "method",
            )  # fmt: skip
            data = {key: data[key] for key in keys}
            if isinstance(ceiling, GammaBracket):
                data["ceiling"] = {k: v for k, v in ceiling.as_dict().items() if k != "actions"}
            elif ceiling is not None:
                data["ceiling"] = {
                    key: ceiling.as_dict()[key]
                    for key in ("return", "makespan", "pieces", "result", "discounted_return")
                }
                data["ceiling"].update(exact=True, discounted_upper=ceiling.discounted_return)
            print(json.dumps(data))
        else:
            print(_team_summary(plan))
            print("\n".join(_robot_lines(plan)))
            if isinstance(ceiling, GammaBracket):
                print(
                    f"gamma {ceiling.gamma:g} ceiling (team): too large to compute; its "
                    f"discounted team return lies in [{ceiling.lower:.2f}, {ceiling.upper:.2f}] "
                    f"(the plan above: makespan {count(ceiling.makespan, 'step')}, team return "
                    f"{ceiling.total_return:g})"
                )
            elif ceiling is not None:
                print(
                    f"gamma {ceiling.gamma:g} ceiling (team): makespan "
                    f"{count(ceiling.makespan, 'step')}, team return {ceiling.total_return:g}, "
                    f"{ceiling.pieces} of {count(layout.n_pieces, 'piece')}, "
                    f"{ceiling.result.value}"
                )
        return
    if args.json:
        data = {"steps": plan.steps, "return": plan.total_return, "actions": list(plan.actions)}
        if _is_source(args.map):
            data["layout"] = layout.name
        if ceiling is not None:
            data["ceiling"] = {
                "return": ceiling.total_return, "steps": ceiling.steps, "pieces": ceiling.pieces
            }  # fmt: skip
        print(json.dumps(data))
    else:
        print(
            f"{count(plan.steps, 'step')}, return {plan.total_return:g}: "
            + " ".join(ACTION_NAMES[a] for a in plan.actions)
        )
        if ceiling is not None:
            print(
                f"gamma {ceiling.gamma:g} ceiling: {count(ceiling.steps, 'step')}, return "
                f"{ceiling.total_return:g}, {count(ceiling.pieces, 'piece')} of "
                f"{layout.n_pieces}, {ceiling.result.value}"
            )


def _ceiling_or_bracket(layout: Layout, gamma: float, args: argparse.Namespace):
    """The gamma ceiling; for a fleet too large for its search, the bracket of its
    discounted return (:func:`warehouse.fleet_ceiling.fleet_gamma_bracket`)."""
    try:
        return gamma_ceiling(layout, gamma, collect=args.collect, capacity=args.capacity)
    except SolverError:
        if layout.n_robots == 1:
            raise
        return fleet_gamma_bracket(layout, gamma, collect=args.collect, capacity=args.capacity)


def cmd_generate(args: argparse.Namespace) -> None:
    rows, cols = parse_size(args.size)
    layout = generate_map(rows, cols, args.pieces, args.robots, args.walls, args.seed)
    command = (
        f"warehouse generate --size {rows}x{cols} --pieces {args.pieces} --robots "
        f"{args.robots} --walls {args.walls:g} --seed {args.seed}"
    )
    text = generated_text(layout, command)
    if args.out is None:
        print(text, end="")
        return
    from pathlib import Path

    target = Path(args.out)
    temporary = target.with_name(f".{target.name}.tmp")
    temporary.write_text(text)
    os.replace(temporary, target)  # a reader never sees half a map
    print(f"wrote {target}: {rows}x{cols}, {count(args.pieces, 'piece')}, "
          f"{count(args.robots, 'robot')}")  # fmt: skip


def cmd_rollout(args: argparse.Namespace) -> None:
    """One episode of a random or the optimal policy, with its Table 3.1 class, on the map
    or on each layout drawn from a layout source."""
    for layout in _layouts(args):
        _rollout(layout, args)


def _rollout(layout: Layout, args: argparse.Namespace) -> None:
    env = WarehouseEnv(
        map=layout,
        vision=args.vision,
        max_steps=args.max_steps,
        render_mode="ansi" if args.render else None,
        collect=args.collect,
        capacity=args.capacity,
    )
    rng = np.random.default_rng(args.seed)
    plan = solve(env.world)
    index = {agent: i for i, agent in enumerate(env.possible_agents)}
    n_act = n_actions(args.collect)
    fleet = len(index) > 1

    def act(env: WarehouseEnv, observations: dict) -> dict:
        step = env.state_arrays.steps[0]
        if args.policy == "random":
            return {agent: int(rng.integers(n_act)) for agent in observations}
        if not fleet:
            return {agent: int(plan.actions[step]) for agent in observations}
        joint = plan.actions[step] if step < len(plan.actions) else (0,) * len(index)
        return {agent: int(joint[index[agent]]) for agent in observations}

    def show(env: WarehouseEnv, step: int) -> None:
        if args.render and step > 0:
            print(env.render())

    episode = run_episode(env, act, seed=args.seed, on_step=show)
    result = episode.result if episode.result is not None else f"not graded ({episode.why})"
    n_pieces = env.layout.n_pieces
    if not fleet:
        print(
            f"{args.policy} policy on {env.layout.name}: {result}, return "
            f"{episode.total_return:g} in {count(episode.steps, 'step')}, {episode.pieces} of "
            f"{count(n_pieces, 'piece')} (optimum {plan.total_return:g} in "
            f"{count(plan.steps, 'step')})"
        )
        return
    optimum = (
        f"optimum {plan.total_return:g}"
        if plan.exact
        else (f"best known plan {plan.total_return:g}, optimum at most {plan.bound:g},")
    )
    print(
        f"{args.policy} policy on {env.layout.name} with {count(len(index), 'robot')}: "
        f"{result}, team return {episode.total_return:g} in {count(episode.steps, 'step')}, "
        f"{episode.delivered} of {count(n_pieces, 'piece')} delivered, "
        f"{episode.robots_at_goal} of {count(len(index), 'robot')} at the goal ({optimum} in "
        f"{count(plan.makespan, 'step')})"
    )


MAP_HELP = (
    "a bundled map name or map file path, or a layout source (generated:5-7x5-7:p1-3:w0.2, "
    "a folder of maps, or names a,b,c): then --count layouts drawn from it"
)


def _source_options(p: argparse.ArgumentParser, seed: bool = True) -> None:
    """--count, --split, --seed (the draws from a layout source) and --collect."""
    p.add_argument("--count", type=_positive, default=3, help="layouts drawn from a source (3)")
    p.add_argument("--split", choices=SPLITS, default="train", help="the source's split (train)")
    if seed:
        p.add_argument("--seed", type=int, default=0, help="seed of the draws (0)")
    p.add_argument(
        "--collect",
        choices=COLLECT_MODES,
        default="step",
        help="step: entering a piece's cell collects it (the thesis); action: only COLLECT does",
    )
    p.add_argument(
        "--capacity",
        type=_positive,
        default=None,
        help="the most pieces a robot carries; the goal becomes a drop-off (docs/RULES.md "
        "section 10.5; default: unlimited, the thesis's rule)",
    )


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The parser with the world commands and every plugin's; ``parser.plugin_failures``
    maps the name of each plugin that failed to its error, as one line."""
    parser = _Parser(prog="warehouse", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser(
        "maps",
        help="list the bundled maps with size, pieces, robots, optimum",
        description="List the bundled maps, each with its size, number of pieces and robots, "
        "and the exact optimum (steps and return, Eq. 3.1) of all its robots: a fleet's team "
        "optimum, or a bound and a plan where the team search is too large; and, for one "
        "robot, the ceiling of the discount: what the gamma-discounted optimal policy earns.",
    )
    p.add_argument(
        "names",
        nargs="*",
        metavar="MAP",
        help="only these maps (bundled names, generated names or files); default: every "
        "bundled map",
    )
    p.add_argument(
        "--gamma", type=float, default=0.95, help="discount of the ceiling column (0.95)"
    )
    p.set_defaults(func=cmd_maps)

    p = sub.add_parser(
        "show",
        help="print a map and its optimal plan",
        description="Print a map (bundled name or file) as text, and the optimal plan of its "
        "robots: steps, return, pieces collected and the actions (a fleet's team plan, one "
        "line per robot).",
    )
    p.add_argument("map", help=MAP_HELP)
    p.add_argument("--robots", type=int, help="number of robots (the map's S count)")
    _source_options(p)
    p.set_defaults(func=cmd_show)

    p = sub.add_parser(
        "solve",
        help="the exact optimum of a map (one robot or a fleet)",
        description="Solve a map exactly: the plan of highest return (ties: fewest steps), "
        "printed as steps, return and actions, or as JSON. For a fleet the team plan in which "
        "every robot reaches the goal: one joint action per step, the makespan and the sum "
        "of steps.",
    )
    p.add_argument("map", help=MAP_HELP)
    p.add_argument("--robots", type=int, help="number of robots (the map's S count)")
    _source_options(p)
    p.add_argument(
        "--json",
        action="store_true",
        help='print {"steps", "return", "actions"}; a fleet adds "makespan", "sum_of_steps", '
        '"exact", "bound", the interval "lower" (the plan\'s return) and "upper", "method" '
        "(search, beam or prioritised) and gives one [a_robot_0, a_robot_1, ...] per step",
    )
    p.add_argument(
        "--gamma",
        type=float,
        help="also the ceiling of this discount (one robot): the undiscounted return, steps "
        'and pieces of the gamma-discounted optimal policy (JSON: "ceiling")',
    )
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser(
        "generate",
        help="a seeded random map that is valid and solvable",
        description="Print (or write) a random map in the map format: walls with probability "
        "--walls per cell, then the goal, the robot starts and the pieces on distinct free "
        "cells, redrawn until one robot can collect every piece before entering the goal and "
        "every robot can reach it. The same arguments give the same map.",
    )
    p.add_argument("--size", required=True, help="ROWSxCOLS, e.g. 7x9 (at least 2x2)")
    p.add_argument("--pieces", type=int, required=True, help="number of pieces")
    p.add_argument("--robots", type=int, default=1, help="number of robots (1)")
    p.add_argument("--walls", type=float, default=0.2, help="wall fraction in [0, 1) (0.2)")
    p.add_argument("--seed", type=int, required=True, help="seed of the draw")
    p.add_argument("--out", help="write the map to this file instead of printing it")
    p.set_defaults(func=cmd_generate)

    p = sub.add_parser(
        "rollout",
        help="run one episode of a random or the optimal policy",
        description="Run one episode of the map's robots with a random (seeded) or the optimal "
        "policy and grade it by the thesis's Table 3.1 (a fleet against the team optimum).",
    )
    p.add_argument("map", nargs="?", default="simple_3", help=MAP_HELP + " (simple_3)")
    p.add_argument("--robots", type=int, help="number of robots (the map's S count)")
    _source_options(p, seed=False)
    p.add_argument("--policy", choices=("random", "optimal"), default="random")
    p.add_argument("--vision", type=int, default=3, help="vision size k (odd, or 0)")
    p.add_argument("--max-steps", type=int, default=500, help="step limit (500)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random policy (0)")
    p.add_argument("--render", action="store_true", help="print the grid after every step")
    p.set_defaults(func=cmd_rollout)

    parser.plugin_failures = _register_plugins(sub)
    return parser


def _register_plugins(sub: argparse._SubParsersAction) -> dict[str, str]:
    """Call ``add_commands(sub)`` of every entry point in :data:`COMMANDS_GROUP`.

    Returns ``{entry point name: "ErrorType: message"}`` for those that failed; the commands a
    failing plugin had added before its error are taken out again.
    """
    failures = {}
    for entry in metadata.entry_points(group=COMMANDS_GROUP):
        before = set(sub.choices)
        try:
            entry.load()(sub)
        except Exception as error:  # any plugin bug: the world commands go on
            for name in set(sub.choices) - before:
                del sub.choices[name]
            sub._choices_actions[:] = [a for a in sub._choices_actions if a.dest in sub.choices]
            lines = str(error).splitlines()
            failures[entry.name] = type(error).__name__ + (f": {lines[0]}" if lines else "")
    return failures


def _unknown_command(parser: argparse.ArgumentParser, argv: Sequence[str]) -> bool:
    """Whether the first positional argument names no command of ``parser``."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    command = next((arg for arg in argv if not arg.startswith("-")), None)
    return command is not None and command not in sub.choices


def main(argv: Sequence[str] | None = None) -> int:
    """The ``warehouse`` command: its exit status (0, 2 for bad input, 130 for Ctrl-C, 143
    for SIGTERM, which stops a command as Ctrl-C does: a training run keeps its checkpoint
    and says how to resume)."""
    previous = _stop_on_sigterm()
    try:
        return _main(argv)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


#: Set while a SIGTERM is being handled, so the line says what stopped the command.
_TERMINATED: list[bool] = []


def _on_sigterm(signum: int, frame: object) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # a second one while cleaning up: ignored
    _TERMINATED.append(True)
    raise KeyboardInterrupt


def _stop_on_sigterm():
    """Handle SIGTERM as Ctrl-C (the previous handler, or None off the main thread)."""
    _TERMINATED.clear()
    try:
        return signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread: leave the signal alone
        return None


def _main(argv: Sequence[str] | None) -> int:
    try:
        parser = build_parser()  # loads the plugins' commands: imports that a Ctrl-C may meet
    except KeyboardInterrupt:
        return _interrupted()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = parser.parse_args(argv)
        status = args.func(args)  # a command may return its exit status (None: 0)
        sys.stdout.flush()  # a closed pipe shows here, where it is handled, not at exit
    except BrokenPipeError:  # the reader left early (warehouse maps | head -1): not an error
        _silence_stdout()
        return 0
    except UsageError as error:
        failures = parser.plugin_failures
        if failures and _unknown_command(parser, argv):
            why = "; ".join(f"plugin {name!r} failed to load: {e}" for name, e in failures.items())
            error = f"{error} ({why})"
        print(f"warehouse: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as stop:
        return _interrupted(getattr(stop, "hint", None))
    except Exception as error:
        stop = interruption_in(error)
        if stop is not None:  # a library's error while it handled the Ctrl-C: a stop
            return _interrupted(getattr(stop, "hint", None))
        if isinstance(error, (ValueError, OSError)):  # MapError, SolverError, bad arguments
            print(f"warehouse: error: {error}", file=sys.stderr)
            return EXIT_USAGE
        if isinstance(error, ArithmeticError):  # a computation that diverged (a training)
            print(f"warehouse: error: {error}", file=sys.stderr)
            return 1
        raise
    return status if isinstance(status, int) else 0


def interruption_in(error: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C (or SIGTERM, raised as one) that ``error`` was raised while handling, if
    any: a library that catches every exception can turn the interruption into its own error
    (a TorchRL loss does, leaving its target network's parameters), which is still a stop."""
    seen: set[int] = set()
    while error is not None and id(error) not in seen:
        if isinstance(error, KeyboardInterrupt):
            return error
        seen.add(id(error))
        error = error.__cause__ or error.__context__
    return None


def _interrupted(hint: str | None = None) -> int:
    """Ctrl-C: one line and exit status 130 (the command's entry point, warehouse_command.py,
    then ignores a second Ctrl-C while the interpreter exits); a command's ``hint`` (how to
    go on, e.g. the resume command of a training run) ends the line. SIGTERM: the same line
    saying ``terminated``, exit status 143 (128 + SIGTERM)."""
    what, status = ("terminated", EXIT_TERMINATED) if _TERMINATED else ("interrupted", 130)
    print(f"warehouse: {what}" + (f"; {hint}" if hint else ""), file=sys.stderr)
    return status


def _silence_stdout() -> None:
    """Point stdout at the null device, so that nothing written later (nor the interpreter's
    flush at exit) meets the closed pipe again (the Python docs' advice on SIGPIPE)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):  # stdout is no file (a test's stand-in)
        sys.stdout = os.fdopen(devnull, "w")
    else:
        os.close(devnull)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
