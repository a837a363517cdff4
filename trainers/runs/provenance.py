"""Where a result came from: package versions, the git commit, the machine."""

from __future__ import annotations

import functools
import os
import platform
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES = ("warehouse-rl", "torch", "torchrl", "tensordict", "pettingzoo", "gymnasium", "numpy")


def versions() -> dict[str, str | None]:
    """The installed versions of :data:`PACKAGES` and Python (a fresh dict each call)."""
    return dict(_versions())


@functools.cache
def _versions() -> dict[str, str | None]:
    # looked up once per process: each lookup scans every distribution on sys.path (about
    # 0.2 s for the seven, paid by every run directory before)
    found = {}
    for name in PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            found[name] = None
    found["python"] = platform.python_version()
    return found


def git_commit() -> str | None:
    """The commit of the source tree the package runs from, if it is a git checkout."""
    here = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", "-C", str(here), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None if out.returncode == 0 else None


def machine() -> dict[str, Any]:
    """The CPU's name, its cores, the platform and ``kernels``: the CPU kernels torch's ATen
    runs (``"AVX2"``, ``"AVX512"``, ...; None without torch). Hosts of the same CPU name can
    differ in it, and each rounds a matrix product its own way, so the same seeds can give
    other episodes after many updates (docs/FLEETS.md, "Larger fleets")."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if "model name" in line)
    except (OSError, StopIteration):
        pass
    try:
        import torch

        kernels = torch.backends.cpu.get_cpu_capability()
    except ImportError:  # the world's tools run without torch
        kernels = None
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(),
            "kernels": kernels}  # fmt: skip
