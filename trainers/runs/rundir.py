"""Run directories: ``config.json``, ``metrics.csv``, ``checkpoint.pt``, ``learning_curve.png``,
``summary.json``. Every file that is rewritten is written atomically (:mod:`.files`), so a kill
never leaves half a file.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import ConfigError, TrainConfig
from .files import atomic_write, write_json
from .plots import plot_learning_curve
from .provenance import git_commit, machine, versions

METRIC_FIELDS = (
    "episode",
    "return",
    "steps",
    "pieces",
    "reached_goal",
    "epsilon",
    "mean_loss",
    "env_steps",
    "robot_blocks",
    "wall_s",
)


@dataclass
class RunDir:
    """One training run's folder."""

    path: Path
    made_folder: bool = False
    """Whether :meth:`create` made the folder itself (it may have existed, empty)."""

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
    def create(cls, config: TrainConfig, layout=None) -> RunDir:
        """A new run folder; refuses one that already holds a run, so nothing is overwritten.

        ``layout`` (the world's map) is kept as ``map.txt``: evaluation and resume use that
        copy, so the run stays usable from any folder and after the map file is edited."""
        if not config.out:  # None or "" (the flag --out ""): the default folder
            stamp = time.strftime("%Y%m%d-%H%M%S")
            name = "many-maps" if config.layouts is not None else Path(config.map).stem
            path = Path("runs") / f"{name}-{config.agent}-seed{config.seed}-{stamp}"
        else:
            path = Path(config.out)
        if path.exists() and not path.is_dir():
            raise ConfigError(f"out: {path} exists and is not a directory")
        if (path / "config.json").exists():
            raise ConfigError(f"out: {path} already holds a run; choose another --out or remove it")
        made = not path.exists()
        path.mkdir(parents=True, exist_ok=True)
        run = cls(path, made)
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
        if layout is not None:
            from warehouse import format_layout

            note = f"the map {config.map!r} as it was when this run started"
            atomic_write(run.map_file, format_layout(layout, comment=note).encode())
        with open(run.metrics_file, "w", newline="") as handle:
            csv.writer(handle).writerow(METRIC_FIELDS)
        return run

    @property
    def map_file(self) -> Path:
        return self.path / "map.txt"

    def undo_create(self) -> bool:
        """Remove what :meth:`create` wrote, if the run has not logged an episode or written
        a checkpoint since (a refusal found once the parts are built, before training):
        nothing half-written is left, and the same ``--out`` can be used again. Returns
        whether it did."""
        with open(self.metrics_file, newline="") as handle:
            episodes = sum(1 for _ in handle) - 1
        if episodes > 0 or self.checkpoint_file.exists():
            return False
        for path in (self.config_file, self.map_file, self.metrics_file):
            path.unlink(missing_ok=True)
        if self.made_folder and not any(self.path.iterdir()):
            self.path.rmdir()
        return True

    def kept_layout(self, original: str, warn=None):
        """The map kept in the run (None for runs made before maps were kept); ``warn``
        receives one line when the map at the original name or path now differs."""
        import warehouse

        if not self.map_file.exists():
            return None
        kept = warehouse.load_map(self.map_file)
        try:
            now = warehouse.load_map(original)
        except warehouse.MapError:
            now = kept  # moved or deleted: the copy is all there is, nothing to say
        if warn is not None and now.rows != kept.rows:
            warn(
                f"the map {original!r} has changed since this run started; using the copy "
                f"kept in {self.map_file}"
            )
        return warehouse.Layout(kept.rows, name=Path(original).stem)

    def set_config(self, config: TrainConfig) -> None:
        """Rewrite the run's config (atomically), keeping its provenance."""
        import json

        data = json.loads(self.config_file.read_text())
        data["config"] = {**config.to_dict(), "out": data["config"].get("out")}
        write_json(self.config_file, data)

    def log_episode(self, row: dict[str, Any]) -> None:
        """Append one episode's row to ``metrics.csv`` and flush it to disk."""
        self.log_episodes([row])

    def log_episodes(self, rows: list[dict[str, Any]]) -> None:
        """Append episode rows to ``metrics.csv`` in one write, flushed to disk."""
        buffer = io.StringIO()
        writer = csv.writer(buffer)
        for row in rows:
            writer.writerow([_cell(row[name]) for name in METRIC_FIELDS])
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
