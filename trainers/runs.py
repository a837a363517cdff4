"""Run directories: ``config.json``, ``metrics.csv``, ``checkpoint.pt``, ``learning_curve.png``,
``summary.json``. Every file that is rewritten is written atomically (temporary file in the same
folder, fsync, ``os.replace``, fsync of the folder), so a kill never leaves half a file.
"""

from __future__ import annotations

import csv
import io
import json
import os
import platform
import subprocess
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from .config import ConfigError, TrainConfig

METRIC_FIELDS = (
    "episode",
    "return",
    "steps",
    "pieces",
    "reached_goal",
    "epsilon",
    "mean_loss",
    "env_steps",
    "wall_s",
)
PACKAGES = ("warehouse-rl", "torch", "torchrl", "tensordict", "pettingzoo", "gymnasium", "numpy")


def atomic_write(path: Path, data: bytes, before_replace=None) -> None:
    """Replace ``path`` with ``data`` so that readers see the old or the new file, never half.

    ``before_replace(path)``, if given, runs once the new data is safely on disk."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    with open(tmp, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    if before_replace is not None:
        before_replace(path)
    os.replace(tmp, path)
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_json(path: Path, data: Any) -> None:
    atomic_write(path, (json.dumps(data, indent=2, sort_keys=False) + "\n").encode())


def versions() -> dict[str, str | None]:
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
    here = Path(__file__).resolve().parent.parent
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
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if "model name" in line)
    except (OSError, StopIteration):
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform()}


@dataclass
class RunDir:
    """One training run's folder."""

    path: Path

    @property
    def config_file(self) -> Path:
        return self.path / "config.json"

    @property
    def metrics_file(self) -> Path:
        return self.path / "metrics.csv"

    @property
    def checkpoint_file(self) -> Path:
        return self.path / "checkpoint.pt"

    @property
    def summary_file(self) -> Path:
        return self.path / "summary.json"

    @property
    def curve_file(self) -> Path:
        return self.path / "learning_curve.png"

    @classmethod
    def create(cls, config: TrainConfig) -> RunDir:
        """A new run folder; refuses one that already holds a run, so nothing is overwritten."""
        if config.out is None:
            stamp = time.strftime("%Y%m%d-%H%M%S")
            name = Path(config.map).stem
            path = Path("runs") / f"{name}-{config.agent}-seed{config.seed}-{stamp}"
        else:
            path = Path(config.out)
        if path.exists() and not path.is_dir():
            raise ConfigError(f"out: {path} exists and is not a directory")
        if (path / "config.json").exists():
            raise ConfigError(f"out: {path} already holds a run; choose another --out or remove it")
        path.mkdir(parents=True, exist_ok=True)
        run = cls(path)
        resolved = {**config.to_dict(), "out": str(path)}
        write_json(
            run.config_file,
            {
                "config": resolved,
                "seed": config.seed,
                "versions": versions(),
                "git_commit": git_commit(),
                "machine": machine(),
            },
        )
        with open(run.metrics_file, "w", newline="") as handle:
            csv.writer(handle).writerow(METRIC_FIELDS)
        return run

    def log_episode(self, row: dict[str, Any]) -> None:
        """Append one episode's row to ``metrics.csv`` and flush it to disk."""
        buffer = io.StringIO()
        csv.writer(buffer).writerow([_cell(row[name]) for name in METRIC_FIELDS])
        with open(self.metrics_file, "a", newline="") as handle:
            handle.write(buffer.getvalue())
            handle.flush()

    def truncate_metrics(self, episodes: int) -> None:
        """Keep the header and the first ``episodes`` rows (a resumed run rewrites the rest)."""
        with open(self.metrics_file, newline="") as handle:
            lines = handle.read().splitlines(keepends=True)
        atomic_write(self.metrics_file, "".join(lines[: episodes + 1]).encode())

    def remove_stale_temporaries(self) -> None:
        """Delete half-written files a killed process left behind."""
        for stale in self.path.glob(".*.tmp-*"):
            stale.unlink(missing_ok=True)

    def read_metrics(self) -> list[dict[str, str]]:
        with open(self.metrics_file, newline="") as handle:
            return list(csv.DictReader(handle))

    def write_summary(self, summary: dict[str, Any]) -> None:
        write_json(self.summary_file, summary)

    def plot_learning_curve(self, title: str) -> None:
        """``learning_curve.png``: return per episode, its moving average, epsilon."""
        plot_learning_curve(self.read_metrics(), self.curve_file, title)


def _cell(value: Any) -> Any:
    if isinstance(value, bool):
        return int(value)
    if isinstance(value, float):
        return f"{value:.6g}"
    return value


def plot_learning_curve(rows: list[dict[str, str]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    import numpy as np

    episodes = np.array([int(r["episode"]) for r in rows])
    returns = np.array([float(r["return"]) for r in rows])
    epsilon = np.array([float(r["epsilon"]) for r in rows])
    window = max(1, min(20, len(returns)))
    average = np.convolve(returns, np.ones(window) / window, mode="valid")
    figure, axes = plt.subplots(figsize=(8, 4.5), dpi=100)
    axes.plot(episodes, returns, color="#9ab", linewidth=0.8, label="return")
    axes.plot(
        episodes[window - 1 :],
        average,
        color="#136",
        linewidth=1.8,
        label=f"moving average ({window})",
    )
    axes.set_xlabel("episode")
    axes.set_ylabel("return")
    axes.set_title(title)
    twin = axes.twinx()
    twin.plot(episodes, epsilon, color="#c63", linewidth=1.2, label="epsilon")
    twin.set_ylabel("epsilon")
    twin.set_ylim(0, 1.05)
    lines = axes.get_legend_handles_labels()
    more = twin.get_legend_handles_labels()
    axes.legend(lines[0] + more[0], lines[1] + more[1], loc="lower right", fontsize=8)
    figure.tight_layout()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png")
    plt.close(figure)
    atomic_write(path, buffer.getvalue())
