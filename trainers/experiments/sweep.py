"""``warehouse sweep``: every combination of a grid of config fields, as Ray tasks.

A grid file (TOML) holds fixed config fields at the top level, ``seeds = N``, and a ``[grid]``
table of field -> list of values. Each (combination, seed) is a trial: a normal training run
writing a normal run directory under ``SWEEP_DIR/trials/``. Trials run as Ray tasks, one CPU
each, locally (``ray.init`` on this machine, no dashboard, temporary files under the output
folder) or on an existing cluster (``address``). A trial whose run directory has a summary is
skipped; one that was interrupted resumes from its checkpoint; one that fails is reported with
its error without stopping the others. ``results.csv``, ``results.md`` and ``results.png``
summarise the combinations, best first.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import ConfigError, TrainConfig, field_names, read_toml
from ..runs.files import atomic_write, write_json
from ..runs.provenance import machine, versions

INSTALL_HINT = "warehouse sweep needs Ray: pip install 'warehouse-rl[distributed]'"
#: Unix socket paths must stay under 108 bytes; Ray puts its sockets deep in its temp folder.
MAX_RAY_TEMP = 48


@dataclass(frozen=True)
class Trial:
    name: str
    params: dict[str, Any]  # the grid values of this combination
    combination: int
    seed: int
    config: dict[str, Any]  # the full config, ``out`` set to the trial's run directory


@dataclass
class Grid:
    fixed: dict[str, Any]
    grid: dict[str, list]
    seeds: int = 1

    def trials(self, out: Path) -> list[Trial]:
        names = list(self.grid)
        trials = []
        for index, values in enumerate(itertools.product(*(self.grid[n] for n in names))):
            params = dict(zip(names, values))
            digest = hashlib.sha1(json.dumps(params, sort_keys=True).encode()).hexdigest()[:8]
            for seed in range(self.seeds):
                name = f"c{index:04d}-{digest}-seed{seed}"
                config = {
                    **self.fixed,
                    **params,
                    "seed": self.fixed.get("seed", 0) + seed,
                    "out": str(out / "trials" / name),
                    "quiet": True,
                }
                trials.append(Trial(name, params, index, seed, config))
        return trials


def load_grid(path: str | Path) -> Grid:
    """Read and check a grid file; every trial's config is validated before any work."""
    data = read_toml(path, "grid file")
    grid = data.pop("grid", {})
    seeds = data.pop("seeds", 1)
    if not isinstance(grid, dict) or not grid:
        raise ConfigError(f"{path}: needs a [grid] table of field = [values]")
    if isinstance(seeds, bool) or not isinstance(seeds, int) or seeds < 1:
        raise ConfigError(f"{path}: seeds must be an integer >= 1, got {seeds!r}")
    known = field_names() - {"out", "quiet"}
    for name in list(data) + list(grid):
        if name not in known:
            raise ConfigError(f"{path}: unknown config field {name!r}")
    for name, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{path}: grid.{name} must be a non-empty list of values")
        if name in data:
            raise ConfigError(f"{path}: {name!r} is both fixed and in the grid")
    result = Grid(data, grid, seeds)
    for trial in result.trials(Path("check")):
        try:
            TrainConfig(**trial.config).validate()
        except ConfigError as error:
            raise ConfigError(f"{path}: combination {trial.params}: {error}") from None
    return result


def ray_temp_dir(out: Path) -> str:
    inside = (out / ".ray").resolve()
    if len(str(inside)) <= MAX_RAY_TEMP:
        inside.mkdir(parents=True, exist_ok=True)
        return str(inside)
    return tempfile.mkdtemp(prefix="wh-ray-")  # a deep --out would overflow Ray's socket paths


def _ray_available() -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec("ray") is not None
    except (ImportError, ValueError, AttributeError):
        return False


def sweep(
    grid: Grid, out: Path, address: str | None = None, cpus: int | None = None, progress=print
) -> dict:
    """Run the grid into ``out``; returns the summary written to ``results.json``.

    The Ray driver runs in a fresh interpreter (:mod:`.ray_driver`): Ray reads its settings
    when it is imported, and the caller's process (which may have imported Ray through
    TorchRL) is left without Ray state. Its progress lines come back through
    ``progress``."""
    if not _ray_available():
        raise ConfigError(INSTALL_HINT)
    out = Path(out)
    trials = grid.trials(out)
    (out / "trials").mkdir(parents=True, exist_ok=True)
    write_json(out / "grid.json", {"fixed": grid.fixed, "grid": grid.grid, "seeds": grid.seeds})
    todo = [t for t in trials if not (Path(t.config["out"]) / "summary.json").exists()]
    resumed = [t for t in todo if (Path(t.config["out"]) / "config.json").exists()]
    progress(
        f"{len(trials)} trials: {len(trials) - len(todo)} finished, {len(resumed)} to "
        f"resume, {len(todo) - len(resumed)} to start"
    )
    start = time.perf_counter()
    if todo:
        env = dict(os.environ)
        if not address:
            # A private cluster bound to the loopback address needs no token (Ray would
            # otherwise keep one in ~/.ray).
            env.setdefault("RAY_AUTH_MODE", "disabled")
        command = [sys.executable, "-m", "trainers.experiments.ray_driver", str(out)]
        command += ["--address", address] if address else []
        command += ["--cpus", str(cpus)] if cpus else []
        with subprocess.Popen(command, stdout=subprocess.PIPE, text=True, env=env) as driver:
            for line in driver.stdout:
                progress(line.rstrip("\n"))
        if driver.returncode != 0:
            raise RuntimeError(f"the Ray driver stopped with status {driver.returncode}")
    wall = time.perf_counter() - start
    status_file = out / "status.json"
    status = json.loads(status_file.read_text()) if status_file.exists() else {}
    return collect(trials, status, out, wall if todo else None)


def _final_return(run_dir: Path) -> float | None:
    metrics = run_dir / "metrics.csv"
    if not metrics.exists():
        return None
    with open(metrics, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return float(rows[-1]["return"]) if rows else None


def collect(trials: list[Trial], status: dict, out: Path, wall: float | None) -> dict:
    """Aggregate per combination and write ``results.csv``, ``results.md``, ``results.png``."""
    combos: dict[int, dict] = {}
    for t in trials:
        entry = combos.setdefault(
            t.combination,
            {"params": t.params, "finals": [], "optimal": 0, "steps": [], "wall": [], "failed": []},
        )
        summary_file = Path(t.config["out"]) / "summary.json"
        if summary_file.exists():
            summary = json.loads(summary_file.read_text())
            entry["finals"].append(_final_return(Path(t.config["out"])))
            entry["optimal"] += summary["greedy"]["result"] == "optimally performed"
            entry["steps"].append(summary["env_steps"])
            entry["wall"].append(summary["wall_time_s"])
        elif status.get(t.name, {}).get("status") == "failed":
            entry["failed"].append(f"{t.name}: {status[t.name]['error']}")
    rows = []
    for entry in combos.values():
        finals = [f for f in entry["finals"] if f is not None]
        n = len(finals)
        mean = sum(finals) / n if n else None
        stderr = (
            math.sqrt(sum((f - mean) ** 2 for f in finals) / (n - 1)) / math.sqrt(n)
            if n > 1
            else None
        )
        rows.append(
            {
                **entry["params"],
                "trials": n,
                "final_return_mean": mean,
                "final_return_stderr": stderr,
                "optimal_rate": entry["optimal"] / n if n else None,
                "mean_env_steps": sum(entry["steps"]) / n if n else None,
                "mean_wall_s": sum(entry["wall"]) / n if n else None,
                "failed": len(entry["failed"]),
            }
        )
    rows.sort(key=lambda r: (r["final_return_mean"] is None, -(r["final_return_mean"] or 0)))
    params = list(trials[0].params) if trials else []
    fields = params + [
        "trials",
        "final_return_mean",
        "final_return_stderr",
        "optimal_rate",
        "mean_env_steps",
        "mean_wall_s",
        "failed",
    ]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=fields)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(out / "results.csv", buffer.getvalue().encode())
    failures = [f for e in combos.values() for f in e["failed"]]
    (out / "results.md").write_text(_markdown(rows, fields, failures, wall))
    _plot(rows, params, out / "results.png")
    summary = {
        "machine": {**machine(), "versions": versions()},
        "wall_time_s": wall,
        "combinations": rows,
        "failed": failures,
    }
    write_json(out / "results.json", summary)
    return summary


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def _markdown(rows: list[dict], fields: list[str], failures: list[str], wall: float | None) -> str:
    lines = ["# Sweep results", "", "One row per combination, best mean final return first.", ""]
    if wall is not None:
        lines += [f"Wall time of this run: {wall:.0f} s.", ""]
    lines += ["| " + " | ".join(fields) + " |", "|" + " --- |" * len(fields)]
    lines += ["| " + " | ".join(_fmt(r[f]) for f in fields) + " |" for r in rows]
    if failures:
        lines += ["", "Failed trials:", ""] + [f"- {f}" for f in failures]
    return "\n".join(lines) + "\n"


def _plot(rows: list[dict], params: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    shown = [r for r in rows if r["final_return_mean"] is not None]
    figure, axes = plt.subplots(
        1, max(1, len(params)), figsize=(4 * max(1, len(params)), 3.5), squeeze=False
    )
    for ax, name in zip(axes[0], params):
        values = [r[name] for r in shown]
        labels = sorted({str(v) for v in values}, key=lambda s: (len(s), s))
        x = [labels.index(str(v)) for v in values]
        ax.scatter(x, [r["final_return_mean"] for r in shown], alpha=0.7)
        ax.set_xticks(range(len(labels)), labels, rotation=30, fontsize=8)
        ax.set_xlabel(name)
        ax.set_ylabel("mean final return")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)
