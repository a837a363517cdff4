"""``train(config) -> TrainResult`` and ``resume(run_dir)``: the entry points of every run.

Both validate, build the world once (a bad map fails before any file is written), pick the
engine from the agent registry (:mod:`trainers.kinds`), run it, and write ``summary.json``
and ``learning_curve.png``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import torch

from warehouse.cli import interruption_in

from .config import NETWORK_AGENTS, ConfigError, TrainConfig
from .errors import Interrupted, require_tensorboard, resume_hint
from .evaluation import optimal_entry
from .kinds import kind_of
from .runs.rundir import RunDir
from .schedule import schedule_fit
from .worlds import check_robots, make_world


@dataclass(frozen=True)
class TrainResult:
    """Where the run was written and its summary (the content of ``summary.json``)."""

    run_dir: Path
    summary: dict


def train(config: TrainConfig, warn=None) -> TrainResult:
    """Train the agent of ``config`` and write its run directory.

    Raises :class:`ConfigError` (a ``ValueError``) for a bad config before any work starts.
    ``warn`` receives one line, before training, when the map is beyond the exact solver (the
    run then trains and is graded without an optimum: docs/RULES.md section 5)."""
    config.validate()
    if config.layouts is not None:  # many maps: the engine builds its worlds
        _check_schedule(config, warn)
        if config.tensorboard:
            require_tensorboard()
        _deterministic()
        return _run_new(config, RunDir.create(config), None)
    world = make_world(config)
    check_robots(config, len(world.possible_agents))
    _check_schedule(config, warn)
    unknown = optimal_entry(world.layout, config.collect, config.capacity).get("unknown")
    if unknown is not None and warn is not None:
        warn(
            f"{unknown}: the run trains, and its greedy episode is graded without an optimum "
            "('performed, optimum unknown' when every piece is delivered)"
        )
    if config.tensorboard:
        require_tensorboard()
    _deterministic()
    run = RunDir.create(config, world.layout)
    return _run_new(config, run, world)


def _check_schedule(config: TrainConfig, warn) -> None:
    """One warning line when ``episodes`` is too short for the exploration schedule of an
    epsilon-greedy learner (:func:`trainers.schedule.schedule_fit`)."""
    if warn is None or config.agent not in NETWORK_AGENTS:
        return
    why = schedule_fit(
        config.episodes, config.buffer_size, config.max_steps, config.eps_init,
        config.eps_decay, config.eps_min, config.warmup_episodes,
    )  # fmt: skip
    if why is not None:
        warn(why)


def _run_new(config: TrainConfig, run: RunDir, world) -> TrainResult:
    """:func:`_run` on a folder just created: a refusal (``ValueError``, ``ConfigError``
    among them) before the first episode takes the folder's files with it."""
    try:
        return _run(config, run, world)
    except ValueError:
        run.undo_create()
        raise
    except (KeyboardInterrupt, Exception) as error:
        _raise_stop(error, run)


def _deterministic() -> None:
    torch.set_num_threads(1)  # faster for this model size (docs/PERFORMANCE.md)
    # ``torch.use_deterministic_algorithms`` also imports ``torch._inductor`` (and TorchDynamo
    # with it: 1.3-2 s of every command's start) only to set the compiler's own flag; nothing
    # here is compiled, so set the eager flag alone where this torch has it
    set_eager_flag = getattr(torch._C, "_set_deterministic_algorithms", None)
    if set_eager_flag is None:
        torch.use_deterministic_algorithms(True, warn_only=True)
    else:
        set_eager_flag(True, warn_only=True)


def _run(config: TrainConfig, run: RunDir, world, resume: dict | None = None) -> TrainResult:
    logger = _tensorboard(run) if config.tensorboard else None
    summary = kind_of(config).engine().train(config, run, world, logger, resume)
    summary["run_dir"] = str(run.path)
    run.write_summary(summary)
    where = config.layouts if config.layouts is not None else Path(config.map).stem
    if config.plot:
        run.plot_learning_curve(f"{config.agent} on {where}, seed {config.seed}")
    return TrainResult(run.path, summary)


def read_run_config(run: RunDir) -> TrainConfig:
    """The config a run directory was created with."""
    if not run.config_file.exists():
        raise ConfigError(f"resume: {run.path} holds no run (no config.json)")
    try:
        return TrainConfig.from_saved(json.loads(run.config_file.read_text())["config"]).validate()
    except (KeyError, TypeError, json.JSONDecodeError) as error:
        raise ConfigError(f"resume: {run.config_file} is not a run config ({error})") from None


def resume(run_dir: str | Path, warn=None, episodes: int | None = None, note=None) -> TrainResult:
    """Continue the run in ``run_dir`` from its last good checkpoint (killed at any point,
    even during a checkpoint write). A finished run is left as it is, unless ``episodes``
    extends it: then it continues from its final checkpoint up to ``episodes`` episodes,
    exactly as a run of that length would have gone. ``warn`` and ``note`` receive one line
    each: a warning (a changed map file, a fallback checkpoint), and where the run goes on."""
    from .runs.checkpoint import CheckpointError, load_latest

    run = RunDir(Path(run_dir))
    config = read_run_config(run)
    if episodes is not None and episodes != config.episodes:
        if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
            raise ConfigError(f"episodes must be an integer >= 1, got {episodes!r}")
        if episodes < config.episodes:
            raise ConfigError(
                f"--episodes {episodes}: the run in {run.path} already has "
                f"{config.episodes}; resume can only extend it"
            )
        config = config.replace(episodes=episodes).validate()
        run.set_config(config)
        run.summary_file.unlink(missing_ok=True)
    if run.summary_file.exists():
        return TrainResult(run.path, json.loads(run.summary_file.read_text()))
    run.remove_stale_temporaries()
    try:
        state = load_latest(run.checkpoint_file, warn)
    except CheckpointError as error:
        if "no such checkpoint" not in str(error):
            raise
        state = None  # killed before the first checkpoint: start over in the same folder
    if state is not None and state.get("kind") != kind_of(config).name:
        raise CheckpointError(
            f"{run.checkpoint_file}: holds a {state.get('kind')!r} run, the run's config "
            f"trains {kind_of(config).name!r}"
        )
    if config.tensorboard:
        require_tensorboard()
    _deterministic()
    if config.layouts is None:
        world = make_world(config, layout=run.kept_layout(config.map, warn))
    else:
        world = None  # many maps: the engine builds its worlds from config.layouts
    done = int(state["episodes"]) if state else 0
    run.truncate_metrics(done)
    if note is not None:
        start = f"after episode {done}" if done else "from the start (no checkpoint yet)"
        note(f"resuming {run.path} {start}, up to episode {config.episodes}")
    try:
        return _run(config, run, world, state)
    except (KeyboardInterrupt, Exception) as error:
        _raise_stop(error, run)


def _raise_stop(error: BaseException, run: RunDir) -> NoReturn:
    """Raise a Ctrl-C during a run (``error`` itself, or the one a library's error was raised
    while handling: :func:`warehouse.cli.interruption_in`) with the run's resume hint; any
    other error as it is."""
    stop = interruption_in(error)
    if stop is None:
        raise error
    raise _with_hint(stop, run) from None


def _with_hint(stop: KeyboardInterrupt, run: RunDir) -> KeyboardInterrupt:
    """A Ctrl-C during a run, saying how to resume it (the folder is kept: a resume goes on
    from its last checkpoint, or from the start)."""
    return stop if isinstance(stop, Interrupted) else Interrupted(resume_hint(run.path))


def _tensorboard(run: RunDir):
    from torchrl.record.loggers import TensorboardLogger

    return TensorboardLogger(exp_name="tensorboard", log_dir=str(run.path))
