"""Shared fixtures. Shared constants and functions are in ``tests/helpers.py``."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

from tests.helpers import ALL_MAPS  # noqa: E402


@pytest.fixture(params=ALL_MAPS)
def map_name(request) -> str:
    """Each bundled map in turn."""
    return request.param
