"""Fixtures of the trainer tests: tiny configs and an in-process command line."""

from __future__ import annotations

import pytest

from trainers import TrainConfig

from .helpers import TINY


@pytest.fixture
def tiny() -> TrainConfig:
    """A tiny config (6 episodes of at most 100 steps on simple_1, memory of 300)."""
    return TrainConfig(**TINY)


@pytest.fixture
def cli(capsys):
    """``cli(*args) -> (exit status, stdout, stderr)``: the ``warehouse`` command in-process."""
    from warehouse.cli import main

    def run(*args: str) -> tuple[int, str, str]:
        code = main([str(a) for a in args])
        out = capsys.readouterr()
        return code, out.out, out.err

    return run
