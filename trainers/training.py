"""``train(config) -> TrainResult``: the entry point of every training run."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch

import warehouse

from .config import ConfigError, TrainConfig
from .runs import RunDir


@dataclass(frozen=True)
class TrainResult:
    """Where the run was written and its summary (the content of ``summary.json``)."""

    run_dir: Path
    summary: dict


def check_world(config: TrainConfig) -> None:
    """Build the env once so a bad map or option fails before any file is written."""
    try:
        config.world()
    except warehouse.MapError as error:
        raise ConfigError(f"map: {error}") from None


def train(config: TrainConfig) -> TrainResult:
    """Train the agent of ``config`` and write its run directory.

    Raises :class:`ConfigError` (a ``ValueError``) for a bad config before any work starts.
    """
    config.validate()
    check_world(config)
    if config.tensorboard:
        _require_tensorboard()
    _deterministic()
    run = RunDir.create(config)
    return _run(config, run)


def _deterministic() -> None:
    torch.set_num_threads(1)  # faster for this model size (TORCHRL_NOTES.md)
    torch.use_deterministic_algorithms(True, warn_only=True)


def _run(config: TrainConfig, run: RunDir, resume: dict | None = None) -> TrainResult:
    logger = _tensorboard(run) if config.tensorboard else None
    if config.agent == "tabular":
        from .tabular import train_tabular

        summary = train_tabular(config, run, logger, resume)
    else:
        from .dqn import train_dqn

        summary = train_dqn(config, run, logger, resume)
    summary["run_dir"] = str(run.path)
    run.write_summary(summary)
    run.plot_learning_curve(f"{config.agent} on {Path(config.map).stem}, seed {config.seed}")
    return TrainResult(run.path, summary)


def resume(run_dir: str | Path, warn=None) -> TrainResult:
    """Continue the run in ``run_dir`` from its last good checkpoint (killed at any point,
    even during a checkpoint write). A finished run is left as it is."""
    from .checkpoint import CheckpointError, load_latest

    run = RunDir(Path(run_dir))
    if not run.config_file.exists():
        raise ConfigError(f"resume: {run.path} holds no run (no config.json)")
    try:
        config = TrainConfig(**json.loads(run.config_file.read_text())["config"]).validate()
    except (KeyError, TypeError, json.JSONDecodeError) as error:
        raise ConfigError(f"resume: {run.config_file} is not a run config ({error})") from None
    if run.summary_file.exists():
        return TrainResult(run.path, json.loads(run.summary_file.read_text()))
    run.remove_stale_temporaries()
    try:
        state = load_latest(run.checkpoint_file, warn)
    except CheckpointError as error:
        if "no such checkpoint" not in str(error):
            raise
        state = None  # killed before the first checkpoint: start over in the same folder
    if config.tensorboard:
        _require_tensorboard()
    _deterministic()
    run.truncate_metrics(int(state["episodes"]) if state else 0)
    return _run(config, run, state)


def _require_tensorboard() -> None:
    import importlib.util

    if importlib.util.find_spec("tensorboard") is None:
        raise ConfigError(
            "tensorboard = true needs the tensorboard package: pip install tensorboard"
        )


def _tensorboard(run: RunDir):
    from torchrl.record.loggers import TensorboardLogger

    return TensorboardLogger(exp_name="tensorboard", log_dir=str(run.path))
