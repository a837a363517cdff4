"""Shared fixtures. Shared constants and functions are in ``tests/helpers.py``."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
# One compute thread per test process (and the processes they start): pytest-xdist already
# runs one process per core, and the networks here are too small to gain from more threads.
for _threads in ("OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_threads, "1")


def _cpu_has_avx2() -> bool:
    """Whether this (Linux) machine's CPU flags name AVX2; False where they cannot be read."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return " avx2" in flags


# ATen's AVX2 kernels on every x86 machine that has them, AVX-512 ones too: its reductions
# round differently under AVX-512, and the golden runs (tests/trainers/test_golden_runs.py)
# were recorded under AVX2, so without this they hold bit for bit on some machines only.
# Read once, when torch is first imported, which is after this file.
if _cpu_has_avx2():
    os.environ.setdefault("ATEN_CPU_CAPABILITY", "avx2")

from tests.helpers import ALL_MAPS  # noqa: E402


@pytest.fixture(params=ALL_MAPS)
def map_name(request) -> str:
    """Each bundled map in turn."""
    return request.param
