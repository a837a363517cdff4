"""warehouse: maps, exact solver, training, the thesis reproduction and sweeps, from the shell.

Every bad input (unknown map, malformed map file, bad option) ends with exit status 2 and one
line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from .env import WarehouseEnv
from .maps import bundled_maps, load_map
from .solver import classify, solve
from .types import ACTION_NAMES

EXIT_USAGE = 2


class UsageError(Exception):
    """A problem with what the user asked for; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, not usage + message
        raise UsageError(f"{message} (see '{self.prog} --help')")


def cmd_maps(args: argparse.Namespace) -> None:
    rows = [("map", "size", "pieces", "robots", "optimum (steps, return)")]
    for name in bundled_maps():
        layout = load_map(name)
        try:
            plan = solve(layout)
            optimum = f"{plan.steps} steps, {plan.total_return:g}"
        except ValueError:
            optimum = "too large to solve"
        rows.append(
            (
                name,
                f"{layout.height}x{layout.width}",
                str(layout.n_pieces),
                str(layout.n_robots),
                optimum,
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())


def cmd_show(args: argparse.Namespace) -> None:
    layout = load_map(args.map)
    print(
        f"{layout.name}: {layout.height}x{layout.width}, {layout.n_pieces} pieces, "
        f"{layout.n_robots} robot(s)"
    )
    print("\n".join(layout.rows))
    plan = solve(layout)
    moves = " ".join(ACTION_NAMES[a] for a in plan.actions)
    print(
        f"optimal plan for robot_0: {plan.steps} steps, return {plan.total_return:g}, "
        f"{plan.pieces} of {layout.n_pieces} pieces"
    )
    print(f"actions: {moves}")


def cmd_solve(args: argparse.Namespace) -> None:
    plan = solve(load_map(args.map))
    if args.json:
        print(
            json.dumps(
                {"steps": plan.steps, "return": plan.total_return, "actions": list(plan.actions)}
            )
        )
    else:
        print(
            f"{plan.steps} steps, return {plan.total_return:g}: "
            + " ".join(ACTION_NAMES[a] for a in plan.actions)
        )


def cmd_rollout(args: argparse.Namespace) -> None:
    """One episode of a random or the optimal policy, with its Table 3.1 class."""
    env = WarehouseEnv(
        map=args.map,
        vision=args.vision,
        max_steps=args.max_steps,
        n_robots=1,
        render_mode="ansi" if args.render else None,
    )
    rng = np.random.default_rng(args.seed)
    plan = solve(env.layout)
    obs, infos = env.reset(seed=args.seed)
    steps, info = 0, infos["robot_0"]
    terminated = False
    while env.agents:
        if args.policy == "optimal":
            action = plan.actions[steps]
        else:
            action = int(rng.integers(4))
        _, _, terms, _, infos = env.step({"robot_0": action})
        steps += 1
        terminated, info = terms["robot_0"], infos["robot_0"]
        if args.render:
            print(env.render())
    total = env.episode_returns["robot_0"]
    result = classify(terminated, info["carrying"], steps, env.layout.n_pieces, plan.min_steps)
    print(
        f"{args.policy} policy on {env.layout.name}: {result}, return {total:g} in {steps} "
        f"steps, {info['carrying']} of {env.layout.n_pieces} pieces "
        f"(optimum {plan.total_return:g} in {plan.steps} steps)"
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="warehouse", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    p = sub.add_parser("maps", help="list the bundled maps with size, pieces, robots, optimum")
    p.set_defaults(func=cmd_maps)

    p = sub.add_parser("show", help="print a map and its optimal plan")
    p.add_argument("map", help="bundled map name or map file path")
    p.set_defaults(func=cmd_show)

    p = sub.add_parser("solve", help="the exact optimum of a map (one robot)")
    p.add_argument("map", help="bundled map name or map file path")
    p.add_argument("--json", action="store_true", help='print {"steps", "return", "actions"}')
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("rollout", help="run one episode of a random or the optimal policy")
    p.add_argument("map", nargs="?", default="simple_3", help="map name or path (simple_3)")
    p.add_argument("--policy", choices=("random", "optimal"), default="random")
    p.add_argument("--vision", type=int, default=3, help="vision size k (odd, or 0)")
    p.add_argument("--max-steps", type=int, default=500, help="step limit (500)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random policy (0)")
    p.add_argument("--render", action="store_true", help="print the grid after every step")
    p.set_defaults(func=cmd_rollout)

    from trainers.cli import (  # no torch import here
        add_evaluate_parser,
        add_report_parser,
        add_reproduce_parser,
        add_sweep_parser,
        add_train_parser,
    )

    add_train_parser(sub)
    add_evaluate_parser(sub)
    add_reproduce_parser(sub)
    add_report_parser(sub)
    add_sweep_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        args.func(args)
    except UsageError as error:
        print(f"warehouse: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except ValueError as error:  # MapError, SolverError, bad arguments of the library
        print(f"warehouse: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as error:
        print(f"warehouse: error: {error}", file=sys.stderr)
        return EXIT_USAGE
    except ArithmeticError as error:  # a training run that diverged (non-finite loss)
        print(f"warehouse: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("warehouse: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
