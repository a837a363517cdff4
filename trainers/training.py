"""``train(config) -> TrainResult``: the entry point of every training run."""

from __future__ import annotations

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
    torch.set_num_threads(1)  # faster for this model size (TORCHRL_NOTES.md)
    run = RunDir.create(config)
    logger = _tensorboard(run) if config.tensorboard else None
    if config.agent == "tabular":
        from .tabular import train_tabular

        summary = train_tabular(config, run, logger)
    else:
        from .dqn import train_dqn

        summary = train_dqn(config, run, logger)
    summary["run_dir"] = str(run.path)
    run.write_summary(summary)
    run.plot_learning_curve(f"{config.agent} on {Path(config.map).stem}, seed {config.seed}")
    return TrainResult(run.path, summary)


def _require_tensorboard() -> None:
    import importlib.util

    if importlib.util.find_spec("tensorboard") is None:
        raise ConfigError(
            "tensorboard = true needs the tensorboard package: pip install tensorboard"
        )


def _tensorboard(run: RunDir):
    from torchrl.record.loggers import TensorboardLogger

    return TensorboardLogger(exp_name="tensorboard", log_dir=str(run.path))
