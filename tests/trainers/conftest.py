"""Fixtures of the trainer tests: an in-process command line (tiny configs are
``tests/trainers/helpers.py``'s ``TINY``)."""

from __future__ import annotations

import pytest


@pytest.fixture
def cli(capsys):
    """``cli(*args) -> (exit status, stdout, stderr)``: the ``warehouse`` command in-process."""
    from warehouse.cli import main

    def run(*args: str) -> tuple[int, str, str]:
        code = main([str(a) for a in args])
        out = capsys.readouterr()
        return code, out.out, out.err

    return run
