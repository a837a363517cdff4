"""trainers: the thesis's Q-learning agent on TorchRL, and the tabular baseline.

    >>> from trainers import TrainConfig, train
    >>> result = train(TrainConfig(map="simple_1", episodes=300))     # doctest: +SKIP
    >>> result.summary["greedy"]["result"]                            # doctest: +SKIP
    'optimally performed'

``trainers.config`` imports no torch, so the command line can build its options cheaply;
``train``, ``TrainResult`` and ``load_agent`` (the greedy agent of any run directory or
checkpoint) load torch when first used.
"""

from __future__ import annotations

from typing import Any

from .config import ConfigError, TrainConfig, load_toml

__all__ = ["ConfigError", "TrainConfig", "TrainResult", "load_agent", "load_toml", "train"]


def __getattr__(name: str) -> Any:
    if name in ("train", "TrainResult"):
        from . import training as module

        return getattr(module, name)
    if name == "load_agent":
        from .agents import load_agent

        return load_agent
    raise AttributeError(f"module 'trainers' has no attribute {name!r}")
