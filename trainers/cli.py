"""The training subcommands of ``warehouse``: train, evaluate, reproduce, report, sweep.

They join the ``warehouse`` command through the ``warehouse.commands`` entry point
(:func:`add_commands`); the world package never imports this module. Options of ``train`` are
generated from :class:`TrainConfig`'s fields (``--buffer-size``, ``--no-position``, ...), each
with its docstring as help. Precedence, for every command (``config.command_line_values``):
defaults < ``--preset`` < ``--config FILE`` < flags. Nothing here imports torch until a
command runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import importlib.util
import sys
import typing
from collections.abc import Iterator
from pathlib import Path

from warehouse.text import count

from .config import (
    PPO_AGENTS,
    ConfigError,
    TrainConfig,
    WorldSettings,
    config_fields,
    field_docs,
)
from .errors import require_tensorboard

TRAIN_HINT = "pip install -e '.[train]'"


def add_commands(sub) -> None:
    """Add the training subcommands to the ``warehouse`` command's subparsers."""
    add_train_parser(sub)
    add_evaluate_parser(sub)
    add_reproduce_parser(sub)
    add_report_parser(sub)
    add_sweep_parser(sub)


def _warn(line: str) -> None:
    print(f"warehouse: warning: {line}", file=sys.stderr)


def require_training(command: str) -> None:
    """One line naming the extra to install when torch or TorchRL is missing."""
    for module in ("torch", "torchrl", "tensordict"):
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):
            found = False
        if not found:
            raise ConfigError(f"warehouse {command} needs {module}: {TRAIN_HINT}")


def add_train_parser(sub) -> None:
    p = sub.add_parser(
        "train",
        help="train the thesis agent (DQN on TorchRL) or the tabular baseline",
        description="Train an agent and write a run directory (config.json, metrics.csv, "
        "checkpoint.pt, learning_curve.png, summary.json).",
    )
    p.add_argument("--config", metavar="FILE", help="TOML file of config fields")
    add_preset_argument(p)
    p.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="continue a killed run from its last good checkpoint (its own config); with "
        "--episodes N, extend a run to N episodes",
    )
    docs = field_docs()
    hints = {**typing.get_type_hints(TrainConfig), **typing.get_type_hints(WorldSettings)}
    for f in config_fields():
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        help_text = f"{docs.get(f.name, '')} (default: {f.default})"
        if kind is bool:
            p.add_argument(
                flag,
                dest=f.name,
                action=argparse.BooleanOptionalAction,
                default=None,
                help=help_text,
            )
            continue
        args = typing.get_args(kind)
        base = next((a for a in args if a is not type(None)), kind) if args else kind
        convert = _optional(base) if args else base
        p.add_argument(
            flag, dest=f.name, type=convert, default=None, metavar=f.name.upper(), help=help_text
        )
    p.set_defaults(func=cmd_train)


def add_preset_argument(p) -> None:
    from .presets import PRESET_NAMES

    p.add_argument(
        "--preset",
        choices=PRESET_NAMES,
        help="start from a named set of training fields: thesis (the defaults), strong (one "
        "robot, docs/SCIENCE.md), fleets (docs/FLEETS.md; the fleets suite's default) or "
        "general (one policy for unseen maps, docs/GENERALISATION.md; the generalisation "
        "suite's default); "
        "--config fields and flags still change single fields",
    )


def _optional(base):
    def convert(text: str):
        return None if text.lower() in ("none", "") else base(text)

    convert.__name__ = base.__name__
    return convert


def config_from_args(args: argparse.Namespace) -> TrainConfig:
    from .config import command_line_values, supervised_reads
    from .presets import check_preset_agent, without_unread

    preset, values = command_line_values(getattr(args, "preset", None), args.config)
    flags = {}
    for f in config_fields():
        given = getattr(args, f.name, None)
        if given is not None:
            flags[f.name] = given
    values = without_unread({**values, **flags}, preset, supervised_reads(), keep=flags)
    config = TrainConfig(**values)  # config_values has refused unknown names
    check_preset_agent(preset, config.agent)
    return config.validate()


def cmd_train(args: argparse.Namespace) -> None:
    require_training("train")
    from .training import resume, train

    if args.resume:
        given = [
            f.name
            for f in config_fields()
            if getattr(args, f.name, None) is not None and f.name not in ("quiet", "episodes")
        ]
        if given or args.config or args.preset:
            flag = (
                "--config"
                if args.config
                else "--preset"
                if args.preset
                else "--" + given[0].replace("_", "-")
            )
            raise ConfigError(
                f"--resume continues the run with its own config (only --episodes may extend "
                f"it); drop {flag}"
            )
        result = resume(
            args.resume,
            warn=lambda line: print(f"warehouse: warning: {line}", file=sys.stderr),
            episodes=args.episodes,
            note=print,
        )
    else:
        result = train(config_from_args(args), warn=_warn)
    print(format_summary(result.summary))
    warning = learning_warning(result.summary)
    if warning:
        print(f"warehouse: warning: {warning}", file=sys.stderr)


def settings_note(summary: dict) -> str:
    """Whether the run used the thesis's settings, and which fields it changed."""
    preset = summary.get("preset", "thesis")
    if preset == "thesis":
        changed = summary.get("changed_settings") or {}
        name, source = "the thesis's", "docs/RULES.md section 7"
    else:
        changed = summary.get("preset_changes") or {}
        source = {
            "fleets": "docs/FLEETS.md",
            "ppo": "docs/FLEETS.md",
            "general": "docs/GENERALISATION.md",
        }.get(preset, "docs/SCIENCE.md")
        name = f"the {preset} preset"
    if not changed:
        return f"{name} ({source})"
    return name + " except " + ", ".join(f"{k} = {v}" for k, v in changed.items())


def learning_warning(summary: dict) -> str | None:
    """One line when a DQN run learnt from (almost) nothing, with the fix."""
    if summary.get("agent") != "dqn":
        return None
    updates, steps = summary.get("updates", 0), summary.get("env_steps", 0)
    if updates >= max(100, steps // 100):
        return None
    what = "no learning updates" if updates == 0 else f"only {updates} learning updates"
    return (
        f"this run made {what} in {steps} env steps: learning starts once the replay memory "
        f"holds buffer_size transitions; use a smaller --buffer-size, --warmup-episodes N "
        "or more --episodes"
    )


def format_summary(summary: dict) -> str:
    if "validation" in summary:
        return _format_many_maps(summary)
    greedy, optimal = summary["greedy"], summary["optimal"]
    layers = summary.get("network_layers")
    net = "-".join(map(str, layers)) if layers else f"Q-table {summary.get('q_table_shape')}"
    if "unknown" in optimal:
        best = "optimum unknown (the map is beyond the exact solver)"
    elif optimal.get("exact", True):
        best = f"optimum {optimal['return']:g} in {count(optimal['steps'], 'step')}"
    else:  # a fleet beyond the exact search: a plan and a proven bound
        best = (
            f"best team plan found {optimal['return']:g} in {count(optimal['steps'], 'step')}, "
            f"the optimum at most {optimal['bound']:g}"
        )
    return "\n".join(
        [
            f"{summary['agent']} ({net}) on {summary['map']}, vision {summary['vision']}, "
            f"seed {summary['seed']}: {greedy['result']}",
            f"  greedy return {greedy['return']:g} in {count(greedy['steps'], 'step')}, "
            f"{count(greedy['pieces'], 'piece')}; {best}",
            *_cost_lines(summary),
        ]
    )


def _cost_lines(summary: dict) -> list[str]:
    """The lines every summary ends with: what the run cost, its settings, where it is."""
    return [
        f"  {count(summary['episodes'], 'episode')}, "
        f"{count(summary['env_steps'], 'env step')}, {summary['wall_time_s']:.1f} s "
        f"({summary.get('env_steps_per_s')} env steps/s, "
        f"{count(summary.get('updates', 0), 'learning update')})",
        f"  settings: {settings_note(summary)}",
        f"  run directory: {summary['run_dir']}",
    ]


def _format_many_maps(summary: dict) -> str:
    """The summary lines of a many-maps run: its held-out grade first."""
    heldout = summary["validation"]
    net = "-".join(map(str, summary["network_layers"]))
    return "\n".join(
        [
            f"{summary['agent']} ({net}) on {summary['layouts']} "
            f"({summary['training_levels']}), {count(summary['envs'], 'world')}, seed "
            f"{summary['seed']}: {heldout['optimal_fraction']:.0%} optimally performed of "
            f"{count(heldout['episodes'], 'validation layout')} (never trained on)",
            f"  every piece delivered on {heldout['delivered_fraction']:.0%}; mean greedy "
            f"return {heldout['return_ratio']:.0%} of the optimum",
            *_cost_lines(summary),
        ]
    )


def add_evaluate_parser(sub) -> None:
    p = sub.add_parser(
        "evaluate",
        help="greedy episodes of a trained run, with the Table 3.1 result",
        description="Load RUN_DIR/checkpoint.pt (weights only) and run greedy episodes.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR", help="a run directory or a checkpoint file")
    p.add_argument(
        "--episodes",
        type=int,
        default=None,
        help="episodes to run (1; with --layouts: layouts to grade, 200)",
    )
    p.add_argument(
        "--epsilon",
        type=float,
        default=0.0,
        help="probability of a random action per step (0: greedy; the greedy policy and the "
        "world are deterministic, so greedy episodes are all the same)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the --epsilon draws (0)")
    p.add_argument(
        "--render",
        choices=("ansi", "human"),
        help="ansi: print every step of each episode; human: watch the agent live (a "
        "matplotlib window, or the text grid when matplotlib is not installed)",
    )
    p.add_argument(
        "--fps",
        type=float,
        help="steps per second when rendering (human: 4; ansi: as fast as it prints)",
    )
    p.add_argument(
        "--layouts",
        metavar="SOURCE",
        help="grade the greedy policy on these layouts instead of the run's map (a generator "
        "spec, or map names, files or folders separated by commas), each against its exact "
        "optimum; a run on many maps without --layouts: its own source's --split",
    )
    p.add_argument(
        "--split",
        choices=("train", "validation", "test"),
        help="which split of a generator spec to draw --layouts from (validation: for "
        "tuning; test: held out for reporting; default test)",
    )
    p.add_argument("--json", action="store_true", help="with --layouts: print one JSON object")
    p.add_argument("--gif", metavar="FILE", help="write an animation of every episode")
    p.add_argument(
        "--scale", type=int, default=2, help="GIF size: pixels per cell = 24 x SCALE (2)"
    )
    p.set_defaults(func=cmd_evaluate)


def cmd_evaluate(args: argparse.Namespace) -> None:
    require_training("evaluate")
    from .kinds import load_agent

    if args.episodes is not None and args.episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {args.episodes}")
    if not 0.0 <= args.epsilon <= 1.0:
        raise ConfigError(f"--epsilon must be in [0, 1], got {args.epsilon}")
    if not 1 <= args.scale <= 16:
        raise ConfigError(f"--scale must be an integer from 1 to 16, got {args.scale}")
    if args.fps is not None and not 0 < args.fps <= 1000:
        raise ConfigError(f"--fps must be a number in (0, 1000], got {args.fps}")
    agent = load_agent(args.run_dir, warn=_warn)  # once: a checkpoint holds the memory too
    if args.render == "human":
        _say_if_no_display()
    explicit = args.layouts is not None or args.split is not None or args.json
    many = explicit or agent.config.layouts is not None
    if args.episodes is None:
        args.episodes = 200 if many else 1
    if many:
        watch = (
            Watch(args.render, args.gif, args.fps, args.scale) if args.render or args.gif else None
        )
        if watch is not None and args.json:
            raise ConfigError("--json prints one JSON object; drop --render / --gif to use it")
        for line in evaluate_layouts_run(
            args.run_dir, args.layouts, args.split, args.episodes, args.json, explicit, agent,
            watch,
        ):  # fmt: skip
            print(line)
        return
    for line in evaluate_run(
        args.run_dir,
        args.episodes,
        args.render == "ansi",
        args.gif,
        epsilon=args.epsilon,
        seed=args.seed,
        scale=args.scale,
        human=args.render == "human",
        fps=args.fps,
        agent=agent,
    ):
        print(line)


def _say_if_no_display() -> None:
    """One warning line when ``--render human`` can show nothing (no display), instead of the
    window's Python warning."""
    import warnings

    from warehouse.render import NoDisplayWarning, no_display

    reason = no_display()
    if reason is not None:
        _warn(reason.replace("render_mode='human'", "--render human").replace(
            "render_mode='ansi' or 'rgb_array'", "--render ansi or --gif FILE"))  # fmt: skip
        warnings.filterwarnings("ignore", category=NoDisplayWarning)


def evaluate_run(
    path: str | Path,
    episodes: int = 1,
    render: bool = False,
    gif: str | None = None,
    epsilon: float = 0.0,
    seed: int = 0,
    scale: int = 2,
    human: bool = False,
    fps: float | None = None,
    agent=None,
) -> Iterator[str]:
    """Lines of ``warehouse evaluate``: each episode's Table 3.1 result against the optimum.
    ``render``: each step's text grid among the lines (``fps``: that many a second);
    ``human``: the env's own live view (``fps`` steps a second, 4 by default); ``agent``: the
    run's :class:`~trainers.kinds.LoadedAgent` when already loaded."""
    import time

    import warehouse

    from .evaluation import epsilon_actor, run_greedy_episode
    from .kinds import load_agent

    agent = agent if agent is not None else load_agent(path, warn=_warn)
    act = epsilon_actor(agent.act, epsilon, seed)
    mode = "ansi" if render else "human" if human else None
    world = agent.world(render_mode=mode)
    if human:
        world.metadata = {**world.metadata, "render_fps": fps or world.metadata["render_fps"]}
    try:
        optimum = warehouse.solve(world.layout, world.rewards, collect=world.collect)
    except warehouse.SolverError:
        optimum = None  # beyond the exact solver: graded without it
        yield "note: the map is beyond the exact solver; episodes are graded without its optimum"
    steps_of = None if optimum is None else getattr(optimum, "makespan", None) or optimum.steps
    if episodes > 1 and epsilon == 0:
        yield (
            f"note: the greedy policy and the world are deterministic, so the {episodes} "
            "episodes are the same; --epsilon E evaluates with random actions"
        )
    frames: list | None = [] if gif else None
    for i in range(episodes):
        start = len(frames) if frames is not None else 0
        episode = run_greedy_episode(world, act, render=render, rgb=frames)
        if frames is not None:
            frames[start:] = [(f, f"episode {i + 1}  {c}") for f, c in frames[start:]]
        if render:
            for frame in episode.frames:
                yield frame
                if fps:
                    time.sleep(1.0 / fps)
        if optimum is None:
            best = "optimum unknown"
        else:
            gap = optimum.total_return - episode.total_return
            best = f"optimum {optimum.total_return:g} in {count(steps_of, 'step')} (gap {gap:g})"
        robots = world.layout.n_robots
        fleet = (
            f", {episode.robots_at_goal} of {robots} robots at the goal, "
            f"{count(episode.robot_blocks, 'move')} refused by another robot"
            if robots > 1
            else ""
        )
        yield (
            f"episode {i + 1}: {episode.result}, return {episode.total_return:g} in "
            f"{count(episode.steps, 'step')}, {episode.pieces} of "
            f"{count(world.layout.n_pieces, 'piece')}{fleet}; {best}"
        )
    if gif:
        write_gif(frames, gif, scale=scale)
        yield f"animation written to {gif} ({len(frames)} frames)"


@dataclasses.dataclass(frozen=True)
class Watch:
    """How ``warehouse evaluate --layouts`` shows its episodes: ``render`` ``"ansi"`` (each
    step's grid among the lines) or ``"human"`` (a live window), and/or a ``gif`` file."""

    render: str | None = None
    gif: str | None = None
    fps: float | None = None
    scale: int = 2


def watch_layouts(agent, layouts: list, watch: Watch) -> Iterator[str]:
    """Replay the greedy policy once on each of ``layouts``, shown as ``watch`` says: the
    same episodes the grade above counted (the policy and each layout are deterministic)."""
    import time

    from .evaluation import run_greedy_episode
    from .heldout import grading_env

    frames: list | None = [] if watch.gif else None
    for layout in layouts:
        world = grading_env(agent.config, layout, render_mode=watch.render)  # the grade's
        if watch.render == "human":
            world.metadata = {**world.metadata, "render_fps": watch.fps or 4}
        start = len(frames) if frames is not None else 0
        episode = run_greedy_episode(world, agent.act, render=watch.render == "ansi", rgb=frames)
        world.close()
        if frames is not None:
            frames[start:] = [(f, f"{layout.name}  {c}") for f, c in frames[start:]]
        if watch.render == "ansi":
            yield f"-- {layout.name}"
            for frame in episode.frames:
                yield frame
                if watch.fps:
                    time.sleep(1.0 / watch.fps)
    if watch.gif:
        write_gif(frames, watch.gif, scale=watch.scale)
        shown = count(len(layouts), "layout")
        yield f"animation written to {watch.gif} ({len(frames)} frames, {shown})"


def evaluate_layouts_run(
    path: str | Path,
    layouts: str | None,
    split: str | None,
    episodes: int,
    as_json: bool = False,
    explicit: bool = True,
    agent=None,
    watch: Watch | None = None,
) -> Iterator[str]:
    """Lines of ``warehouse evaluate RUN --layouts SOURCE --split S``: the greedy policy on
    ``episodes`` layouts (distinct levels of a generator spec's split; every map of a list),
    per layout and overall (:func:`trainers.heldout.evaluate_layouts`); ``as_json``: one
    JSON object. Without ``layouts``, a many-maps run is graded on its own source; ``agent``:
    the run's :class:`~trainers.kinds.LoadedAgent` when already loaded; ``watch``: then show
    each graded episode (:func:`watch_layouts`)."""
    import json

    import warehouse

    from .heldout import evaluate_layouts, heldout_layouts, misfits
    from .kinds import load_agent

    agent = agent if agent is not None else load_agent(path, warn=_warn)
    config = agent.config
    if agent.kind == "tabular":
        raise ConfigError(f"{path}: a Q-table learns one map; --layouts needs a network agent")
    if layouts is None:
        if config.layouts is None:
            raise ConfigError(
                f"{path} was trained on one map ({config.map}); --split needs --layouts, "
                "and other layouts need a run on many maps (train --layouts)"
            )
        layouts = config.layouts
    elif config.observation == "thesis" and config.layouts is None:
        raise ConfigError(
            f"{path} uses the thesis observation, tied to its map {config.map}; other "
            "layouts need a run with observation = agnostic"
        )
    if split is not None and config.layouts is None:
        raise ConfigError(
            f"{path} was trained on one map ({config.map}), not on a layout source: it has "
            "no held-out split; drop --split (or train with --layouts)"
        )
    try:
        source = warehouse.layout_source(layouts)
    except (ValueError, warehouse.MapError) as error:
        raise ConfigError(f"--layouts: {error}") from None
    chosen = heldout_layouts(source, split or "test", episodes)
    skipped = misfits(config, chosen)
    if skipped and len(skipped) < len(chosen):  # grade the others, and say which were left out
        chosen = [layout for layout in chosen if layout.name not in skipped]
    else:
        skipped = {}  # none fit: evaluate_layouts refuses, naming the first
    report = evaluate_layouts(agent.network, config, chosen)
    if skipped:
        report["skipped"] = skipped
    # a list of maps is its own split: no "test" label on a user's own maps
    listed = isinstance(source, warehouse.layouts.MapListSource)
    report = {"source": source.spec, "split": None if listed else split or "test", **report}
    if as_json:
        yield json.dumps(report)
        return
    if not explicit:
        where = "" if listed else " (test split)"
        yield f"note: {path} trained on many maps; grading it on {source.spec}{where}"
    for reason in skipped.values():
        yield f"note: skipped {reason}"
    for row in report["layouts"]:
        yield (
            f"{row['layout']} ({row['size']}, {count(row['pieces'], 'piece')}"
            f"{', ' + count(row['robots'], 'robot') if 'robots' in row else ''}): "
            f"{row['result']}, return {row['return']:g} in {count(row['steps'], 'step')}, "
            f"{row['delivered']} delivered; optimum {row['optimum']:g} in "
            f"{count(row['optimal_steps'], 'step')}"
        )
    yield (
        f"{count(report['episodes'], 'layout')} of {source.spec}"
        f"{'' if listed else ' (' + report['split'] + ')'}: "
        f"{report['optimal_fraction']:.1%} optimally performed, every piece delivered on "
        f"{report['delivered_fraction']:.1%}, mean return {report['return_ratio']:.1%} of "
        "the optimum"
    )
    if watch is not None:
        yield from watch_layouts(agent, chosen, watch)


def write_gif(frames: list, path: str, duration_ms: int = 250, scale: int = 2) -> None:
    """An animated GIF of ``(frame, caption)`` pairs: one frame per step, each enlarged
    ``scale`` times and captioned below, played once per loop."""
    import numpy as np
    from PIL import Image, ImageDraw

    images = []
    for frame, caption in frames:
        picture = Image.fromarray(np.asarray(frame)).resize(
            (frame.shape[1] * scale, frame.shape[0] * scale), Image.NEAREST
        )
        canvas = Image.new("RGB", (max(picture.width, 260), picture.height + 18), "white")
        canvas.paste(picture, (0, 0))
        ImageDraw.Draw(canvas).text((4, picture.height + 3), caption, fill="black")
        images.append(canvas)
    images[0].save(
        path, save_all=True, append_images=images[1:], duration=duration_ms, loop=0,
        optimize=False,
    )  # fmt: skip


def add_reproduce_parser(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run the thesis's Table 4.2 experiments (or the fleets suite) and write their table",
        description="Train experiments 1-8 (each map with 3x3 vision and without, 10 "
        "simulations of 500 episodes) as batched computations; write results.json, "
        "results.md and figures. --suite fleets trains the bundled fleet maps with the "
        "learners dqn, vdn, qmix, ippo and mappo instead, --suite generated maps nobody "
        "tuned for. "
        "Running it again resumes: finished simulations are kept.",
    )
    p.add_argument(
        "--suite",
        choices=("thesis", "fleets", "generated", "generalisation"),
        default="thesis",
        help="thesis: Table 4.2 (experiments 1-8); fleets: every bundled fleet map x dqn, "
        "vdn, qmix (experiments numbered from 1 in that order); generated: --maps generated "
        "single-robot maps of 5x5 to 10x10 with 1-5 pieces, each with 3x3 vision (odd "
        "experiments) and without (even); generalisation: one many-maps agent per K "
        "training layouts (1: K=10, 2: 100, 3: 1000, 4: unlimited, 5: moving pieces, 6: "
        "the collect action), graded on 200 held-out layouts and the thesis maps",
    )
    p.add_argument(
        "--maps",
        type=int,
        help="maps of the generated suite (20); their generator seeds are 1000, 1001, ...",
    )
    p.add_argument(
        "--experiments",
        help="comma-separated experiment ids of the suite (default: all)",
    )
    p.add_argument("--seeds", type=int, help="simulations per experiment (10; generalisation: 3)")
    p.add_argument(
        "--episodes",
        type=int,
        help="episodes per simulation (500; generalisation: every run's, 5000)",
    )
    p.add_argument("--out", default="reproduction", help="output folder (reproduction)")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="TOML of agent fields (target, double, lr, pieces_array, ...)",
    )
    add_preset_argument(p)
    p.add_argument(
        "--collect",
        choices=("step", "action"),
        help="step: entering a piece's cell collects it (the thesis); action: only the fifth "
        "action, COLLECT, does (thesis 6.2.3); overrides the config file's collect",
    )
    p.add_argument("--jobs", type=int, default=2, help="processes running batches (2)")
    p.add_argument(
        "--address",
        help="run the batches as Ray tasks on this existing cluster (auto or HOST:PORT) "
        "instead of --jobs local processes; OUT must be a folder every node reads and writes "
        "(docs/DISTRIBUTED.md)",
    )
    p.add_argument(
        "--simulations-per-batch",
        "--batch-size",  # the name before 0.2; train's --batch-size is a minibatch
        dest="simulations_per_batch",
        type=int,
        help="simulations per batch (default: the pending ones split into --jobs batches); "
        "1 trains each simulation alone, exactly as warehouse train would (also accepted as "
        "--batch-size, its former name)",
    )
    p.add_argument(
        "--checkpoint-every",
        type=int,
        default=100,
        metavar="EPISODES",
        help="episodes (of a batch's slowest simulation) between checkpoints of a running "
        "batch (100)",
    )
    p.add_argument(
        "--tensorboard",
        action="store_true",
        help="log every simulation to OUT/tensorboard/exp<E>-seed<S> (needs tensorboard)",
    )
    p.set_defaults(func=cmd_reproduce)


def _cluster_failure_is_one_line(command):
    """A command that may drive Ray: a cluster that fails under it
    (:class:`~trainers.experiments.ray_cluster.ClusterFailure`) is one line on stderr and
    exit status 1, not a traceback; what finished is kept."""

    @functools.wraps(command)
    def run(args: argparse.Namespace):
        from .experiments.ray_cluster import ClusterFailure

        try:
            return command(args)
        except ClusterFailure as error:
            print(
                f"warehouse: error: {error} (what finished is kept: the same command goes on "
                "from there)",
                file=sys.stderr,
            )
            return 1

    return run


@_cluster_failure_is_one_line
def cmd_reproduce(args: argparse.Namespace) -> None:
    require_training("reproduce")
    from .config import command_line_values
    from .experiments.reproduce import reproduce
    from .experiments.results import results_markdown, untrained_warning
    from .experiments.thesis import ReproduceOptions, agent_config, suite
    from .presets import PRESET_AGENTS, SUITE_PRESETS

    try:
        experiments = (
            None
            if args.experiments is None
            else [int(x) for x in args.experiments.split(",") if x.strip()]
        )
    except ValueError:
        raise ConfigError(
            f"--experiments must be ids like 1,3,7, got {args.experiments!r}"
        ) from None
    default = SUITE_PRESETS.get(args.suite)  # the fleets suite: the fleets preset
    chosen, values = command_line_values(args.preset, args.config, default)
    if args.suite == "generalisation":
        return _reproduce_generalisation(args, experiments, values)
    agent = agent_config(values, args.config) if args.config else TrainConfig(**values)
    if chosen in PRESET_AGENTS and args.suite == "fleets":
        table = suite("fleets")
        learners = {table[e].agent for e in (experiments or table) if e in table}
        # the actor-critic rows train with their own settings (ReproduceOptions.ppo_agent)
        others = sorted(learners - set(PRESET_AGENTS[chosen]) - set(PPO_AGENTS))
        if others:
            raise ConfigError(
                f"the {chosen} preset is for agent = {' or '.join(PRESET_AGENTS[chosen])}; "
                f"these fleets experiments train {' and '.join(others)} (use the fleets or "
                "thesis preset)"
            )
    actor_critic_preset = chosen in PRESET_AGENTS and set(PRESET_AGENTS[chosen]) <= set(PPO_AGENTS)
    if args.suite == "fleets" and args.config and not actor_critic_preset:
        table = suite("fleets")
        rows = [e for e in (experiments or table) if e in table]
        if rows and all(table[e].agent in PPO_AGENTS for e in rows):
            # the file's settings are the Q-learners'; these rows would train without them
            raise ConfigError(
                f"{args.config}: its settings are the Q-learners', and experiments "
                f"{','.join(map(str, rows))} train "
                f"{' and '.join(sorted({table[e].agent for e in rows}))} only, with the "
                'actor-critics\' own (the ppo preset; a file with preset = "ppo" sets '
                "theirs): choose Q-learner experiments, or train the file's learner with "
                "warehouse train --config"
            )
    ppo_agent = None
    if args.suite == "fleets" and actor_critic_preset:
        # a preset of the actor-critics (the check above: only their rows are chosen) sets
        # their rows' settings; the Q-learners' stay the suite's
        ppo_agent = agent.replace(agent=PPO_AGENTS[0])
        agent = TrainConfig(**command_line_values(None, None, default)[1])
    if args.collect is not None:
        agent = agent.replace(collect=args.collect)
        ppo_agent = ppo_agent and ppo_agent.replace(collect=args.collect)
    options = ReproduceOptions(
        experiments=experiments,
        suite=args.suite,
        maps=args.maps,
        seeds=10 if args.seeds is None else args.seeds,
        episodes=500 if args.episodes is None else args.episodes,
        out=Path(args.out),
        agent=agent,
        ppo_agent=ppo_agent,
        jobs=args.jobs,
        checkpoint_every=args.checkpoint_every,
        simulations_per_batch=args.simulations_per_batch,
        tensorboard=args.tensorboard,
        address=args.address,
    )
    results = reproduce(options)
    print(results_markdown(results).split("\n\nGreedy")[0])
    print(
        f"\nwritten: {Path(args.out) / 'results.md'}, results.json, figure_returns.png, "
        "figure_epsilon.png"
    )
    warning = untrained_warning(results)
    if warning:
        print(f"warehouse: warning: {warning}", file=sys.stderr)


def _reproduce_generalisation(args: argparse.Namespace, experiments, values: dict) -> None:
    from .experiments.generalisation import (
        ROWS,
        SUITE_EPISODES,
        GeneralisationOptions,
        reproduce_generalisation,
    )

    if args.collect is not None:
        values["collect"] = args.collect
    agent = TrainConfig(**{k: v for k, v in values.items() if k != "layouts"})
    if experiments is not None:
        bad = [e for e in experiments if not 1 <= e <= len(ROWS)]
        if bad:
            raise ConfigError(
                f"--experiments: the generalisation suite's rows are 1-{len(ROWS)}, got {bad[0]}"
            )
    options = GeneralisationOptions(
        agent=agent.replace(layouts=None) if agent.layouts else agent,
        seeds=3 if args.seeds is None else args.seeds,
        episodes=SUITE_EPISODES if args.episodes is None else args.episodes,
        out=Path(args.out),
        jobs=args.jobs,
        rows=None if experiments is None else tuple(ROWS[e - 1].key for e in experiments),
        address=args.address,
    )
    if args.episodes is not None and args.episodes < 1:
        raise ConfigError(f"--episodes must be at least 1, got {args.episodes}")
    reproduce_generalisation(options)
    text = (Path(args.out) / "results.md").read_text()
    print(text.split("\n\n![")[0])
    print(f"\nwritten: {Path(args.out) / 'results.md'}, results.json, figure_generalisation.png")


def add_report_parser(sub) -> None:
    p = sub.add_parser(
        "report",
        help="assemble docs/REPRODUCTION.md from reproduction folders",
        description="Build a markdown report from the results.json of reproduction folders "
        "given as LABEL=DIR; every number comes from those files.",
    )
    p.add_argument("runs", nargs="+", metavar="LABEL=DIR", help="a section per reproduction")
    p.add_argument(
        "--out",
        help="report file (default: REPORT.md in the first reproduction folder); a file "
        "not written by warehouse report is replaced only with --force",
    )
    p.add_argument("--notes", help="markdown file included verbatim before the tables")
    p.add_argument("--title", default="Reproduction", help="the report's heading")
    p.add_argument("--force", action="store_true", help="replace --out even if foreign")
    p.set_defaults(func=cmd_report)


def cmd_report(args: argparse.Namespace) -> None:
    from .experiments.report import build_report

    sections = []
    for item in args.runs:
        label, sep, folder = item.partition("=")
        if not sep or not label or not folder:
            raise ConfigError(f"runs must look like LABEL=DIR, got {item!r}")
        sections.append((label, Path(folder)))
    out = Path(args.out) if args.out else sections[0][1] / "REPORT.md"
    notes = Path(args.notes) if args.notes else None
    build_report(sections, out, notes, title=args.title, force=args.force)
    print(f"written: {out}")


def add_sweep_parser(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help="run every combination of a grid of config fields on Ray",
        description="Run a grid (TOML: fixed fields, seeds = N, [grid] field = [values]) as "
        "Ray tasks, one training run per trial; rerunning skips finished trials and resumes "
        "interrupted ones. Needs Ray: pip install -e '.[distributed]'.",
    )
    p.add_argument("grid", metavar="GRID.toml", help="the grid file")
    p.add_argument("--out", required=True, metavar="SWEEP_DIR", help="output folder")
    p.add_argument("--address", help="join this Ray cluster instead of starting one locally")
    p.add_argument("--cpus", type=int, help="CPUs a local Ray may use (default: all)")
    p.add_argument(
        "--tensorboard",
        action="store_true",
        help="log every trial to TensorBoard in its run directory (needs tensorboard)",
    )
    p.set_defaults(func=cmd_sweep)


@_cluster_failure_is_one_line
def cmd_sweep(args: argparse.Namespace) -> int:
    from .experiments.sweep import load_grid, sweep

    if args.cpus is not None and args.cpus < 1:
        raise ConfigError(f"--cpus must be at least 1, got {args.cpus}")
    grid = load_grid(args.grid)
    if args.tensorboard:
        require_tensorboard("--tensorboard")
        grid.fixed["tensorboard"] = True
    results = sweep(grid, Path(args.out), address=args.address, cpus=args.cpus)
    best = results["combinations"][0] if results["combinations"] else None
    if best is not None and best["trials"]:
        print(
            f"best: {', '.join(f'{k}={best[k]}' for k in grid.grid)}: "
            f"{best['optimal_rate']:.0%} optimally performed, mean greedy return "
            f"{best['greedy_return_mean']:g}"
        )
    print(f"written: {Path(args.out) / 'results.md'}, results.csv, results.png")
    if results["failed"]:
        total = sum(c["trials"] + c["failed"] for c in results["combinations"])
        print(
            f"warehouse: {len(results['failed'])} of {total} trials failed (listed in "
            f"{Path(args.out) / 'results.md'})",
            file=sys.stderr,
        )
    return sweep_exit_status(results)


def sweep_exit_status(results: dict) -> int:
    """``warehouse sweep``'s exit status: 1 when any trial failed, else 0."""
    return 1 if results["failed"] else 0
