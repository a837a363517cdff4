"""trainers: the thesis's Q-learning agent on TorchRL, and the tabular baseline.

    >>> from trainers import TrainConfig, train
    >>> result = train(TrainConfig(map="simple_1", episodes=300))     # doctest: +SKIP
    >>> result.summary["greedy"]["result"]                            # doctest: +SKIP
    'optimally performed'

``trainers.config`` imports no torch, so the command line can build its options cheaply;
``train``, ``resume``, ``TrainResult``, ``load_agent`` (the greedy agent of any run directory
or checkpoint) and ``LoadedAgent`` load torch when first used (``dir(trainers)`` lists them).
"""

from __future__ import annotations

from typing import Any

from .config import ConfigError, TrainConfig, load_toml

__all__ = [
    "ConfigError",
    "LoadedAgent",
    "TrainConfig",
    "TrainResult",
    "load_agent",
    "load_toml",
    "resume",
    "train",
]
#: The names that import torch, loaded on first use: name -> its module.
_LAZY = {
    "train": "training",
    "resume": "training",
    "TrainResult": "training",
    "load_agent": "kinds",
    "LoadedAgent": "kinds",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'trainers' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
