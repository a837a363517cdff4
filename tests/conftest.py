"""Shared fixtures. Shared constants and functions are in ``tests/helpers.py``."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# One compute thread per test process (and the processes they start): pytest-xdist already
# runs one process per core, and the networks here are too small to gain from more threads.
for _threads in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_threads, "1")

from tests.helpers import ALL_MAPS  # noqa: E402


@pytest.fixture(params=ALL_MAPS)
def map_name(request) -> str:
    """Each bundled map in turn."""
    return request.param
