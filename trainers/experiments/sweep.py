"""``warehouse sweep``: every combination of a grid of config fields, as Ray tasks.

A grid file (TOML) holds fixed config fields at the top level, ``seeds = N``, and a ``[grid]``
table of field -> list of values; a ``preset`` (fixed, or a list in the grid) fills in that
preset's fields under the explicit ones (:mod:`trainers.presets`). Each (combination, seed)
is a trial: a normal training run writing a normal run directory under ``SWEEP_DIR/trials/``.
Trials run as Ray tasks, one CPU each, locally (``ray.init`` on this machine, no dashboard,
temporary files under the output folder) or on an existing cluster (``address``). A trial
whose run directory has a summary is skipped; one that was interrupted resumes from its
checkpoint; one that fails is reported with its error without stopping the others.
``results.csv``, ``results.md`` and ``results.png`` summarise the combinations, best first.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import ConfigError, TrainConfig, field_names, read_toml
from ..presets import expand_preset
from ..runs.files import atomic_write, write_json
from ..runs.provenance import machine, versions
from ..worlds import WorldSpec, check_robots, make_world
from .ray_cluster import install_hint, ray_available, run_driver

INSTALL_HINT = install_hint("warehouse sweep")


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
                    **expand_preset({**self.fixed, **params}, "grid"),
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
    known = (field_names() - {"out", "quiet"}) | {"preset"}
    for name in list(data) + list(grid):
        if name not in known:
            raise ConfigError(f"{path}: unknown config field {name!r}")
    for name, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{path}: grid.{name} must be a non-empty list of values")
        if name in data:
            raise ConfigError(f"{path}: {name!r} is both fixed and in the grid")
    result = Grid(data, grid, seeds)
    try:
        trials = result.trials(Path("check"))
    except ConfigError as error:  # a preset name that is not one
        raise ConfigError(f"{path}: {str(error).removeprefix('grid: ')}") from None
    worlds: dict = {}  # each distinct world is built once, before Ray starts
    for trial in trials:
        try:
            config = TrainConfig(**trial.config).validate()
            spec = WorldSpec.of(config)
            if spec not in worlds:
                worlds[spec] = len(make_world(config).possible_agents)
            check_robots(config, worlds[spec])
        except ValueError as error:  # ConfigError, or a map the robots do not fit
            raise ConfigError(f"{path}: combination {trial.params}: {error}") from None
    return result


def sweep(
    grid: Grid, out: Path, address: str | None = None, cpus: int | None = None, progress=print
) -> dict:
    """Run the grid into ``out``; returns the summary written to ``results.json``.

    The Ray driver runs in a fresh interpreter (:mod:`.ray_driver`): Ray reads its settings
    when it is imported, and the caller's process (which may have imported Ray through
    TorchRL) is left without Ray state. Its progress lines come back through
    ``progress``."""
    if not ray_available():
        raise ConfigError(INSTALL_HINT)
    out = Path(out)
    read_status(out)  # a damaged file is refused before anything is written or run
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
        run_driver("trainers.experiments.ray_driver", out, address, cpus, progress)
    wall = time.perf_counter() - start
    return gather(trials, read_status(out), out, wall if todo else None)


def read_status(out: Path) -> dict:
    """The sweep's ``status.json`` (each trial's outcome, written by the driver as trials
    end), or ``{}`` before the first; a file that is not one raises ``ConfigError``."""
    status_file = Path(out) / "status.json"
    if not status_file.exists():
        return {}
    try:
        status = json.loads(status_file.read_text())
        why = None if isinstance(status, dict) else f"it holds a {type(status).__name__}"
    except (ValueError, UnicodeDecodeError) as error:
        why = str(error)
    if why is not None:
        raise ConfigError(
            f"{status_file}: not a sweep's status file ({why}); remove it and run the sweep "
            "again (finished trials are kept in their folders)"
        )
    return status


def _final_return(run_dir: Path) -> float | None:
    metrics = run_dir / "metrics.csv"
    if not metrics.exists():
        return None
    with open(metrics, newline="") as handle:
        rows = list(csv.DictReader(handle))
    return float(rows[-1]["return"]) if rows else None


def _mean_stderr(values: list[float]) -> tuple[float | None, float | None]:
    n = len(values)
    if not n:
        return None, None
    mean = sum(values) / n
    if n == 1:
        return mean, None
    return mean, math.sqrt(sum((v - mean) ** 2 for v in values) / (n - 1)) / math.sqrt(n)


def _tidy(value: Any) -> Any:
    """Floats rounded to 6 significant digits (no 2.4204999999999997 in the files)."""
    return float(f"{value:.6g}") if isinstance(value, float) else value


def gather(trials: list[Trial], status: dict, out: Path, wall: float | None) -> dict:
    """Aggregate per combination and write ``results.csv``, ``results.md``, ``results.png``.

    Combinations are ranked by what each trial's greedy episode achieved (the result every
    trial prints): the fraction optimally performed, then the mean greedy return; the
    exploring return of the last training episode comes after, for reference."""
    combos: dict[int, dict] = {}
    for t in trials:
        entry = combos.setdefault(
            t.combination,
            {"params": t.params, "finals": [], "greedy": [], "optimal": 0, "steps": [],
             "wall": [], "failed": [], "ceiling": []},
        )  # fmt: skip
        summary_file = Path(t.config["out"]) / "summary.json"
        if summary_file.exists():
            summary = json.loads(summary_file.read_text())
            final = _final_return(Path(t.config["out"]))
            if final is not None:
                entry["finals"].append(final)
            entry["greedy"].append(float(summary["greedy"]["return"]))
            entry["optimal"] += summary["greedy"]["result"] == "optimally performed"
            ceiling = (summary.get("ceiling") or {}).get("return")
            if ceiling is not None:  # at (or past) the discount's ceiling: gamma's best
                entry["ceiling"].append(float(summary["greedy"]["return"]) >= ceiling)
            entry["steps"].append(summary["env_steps"])
            entry["wall"].append(summary["wall_time_s"])
        elif status.get(t.name, {}).get("status") == "failed":
            entry["failed"].append(f"{t.name}: {status[t.name]['error']}")
    rows = []
    for entry in combos.values():
        n = len(entry["greedy"])
        greedy_mean, greedy_se = _mean_stderr(entry["greedy"])
        final_mean, final_se = _mean_stderr(entry["finals"])
        row = {
            **entry["params"],
            "trials": n,
            "optimal_rate": entry["optimal"] / n if n else None,
            "ceiling_rate": (
                sum(entry["ceiling"]) / len(entry["ceiling"]) if entry["ceiling"] else None
            ),
            "greedy_return_mean": greedy_mean,
            "greedy_return_stderr": greedy_se,
            "final_return_mean": final_mean,
            "final_return_stderr": final_se,
            "mean_env_steps": sum(entry["steps"]) / n if n else None,
            "mean_wall_s": sum(entry["wall"]) / n if n else None,
            "failed": len(entry["failed"]),
        }
        rows.append({k: _tidy(v) for k, v in row.items()})
    rows.sort(
        key=lambda r: (
            r["trials"] == 0,
            -(r["optimal_rate"] or 0),
            -(r["greedy_return_mean"] or -math.inf),
        )
    )
    params = list(trials[0].params) if trials else []
    fields = params + [k for k in rows[0] if k not in params] if rows else params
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
    lines = [
        "# Sweep results",
        "",
        "One row per combination, best first: by the fraction of trials whose greedy episode "
        "is optimally performed, then by the mean greedy return.",
        "",
    ]
    if wall is not None:
        lines += [f"Wall time of this run: {wall:.0f} s.", ""]
    lines += ["| " + " | ".join(fields) + " |", "|" + " --- |" * len(fields)]
    lines += ["| " + " | ".join(_fmt(r[f]) for f in fields) + " |" for r in rows]
    if failures:
        lines += ["", "Failed trials:", ""] + [f"- {f}" for f in failures]
    return "\n".join(lines) + "\n"


def ablation_markdown(results: dict, grid: dict) -> str:
    """A sweep's combinations as an ablation table: one row per combination of the grid's
    training fields, one column per map (and vision) in the grid; each cell is how many
    trials were optimally performed and their mean greedy return."""
    world = [k for k in ("map", "vision") if k in grid["grid"]]
    knobs = [k for k in grid["grid"] if k not in world]
    columns = sorted({tuple(r[k] for k in world) for r in results["combinations"]},
                     key=lambda c: tuple(_order(v) for v in c))  # fmt: skip
    rows = sorted({tuple(r[k] for k in knobs) for r in results["combinations"]},
                  key=lambda c: tuple(_order(v) for v in c))  # fmt: skip
    cells = {
        (tuple(r[k] for k in knobs), tuple(r[k] for k in world)): r for r in results["combinations"]
    }

    def heading(column: tuple) -> str:
        named = dict(zip(world, column))
        vision = named.get("vision")
        shown = [str(named["map"])] if "map" in named else []
        if vision is not None:
            shown.append(f"{vision}x{vision} vision" if vision else "no vision")
        return ", ".join(shown) or "all"

    fixed = ", ".join(f"{k} = {_fmt(v)}" for k, v in grid["fixed"].items()) or "none"
    lines = [
        f"Fixed fields: {fixed}; {grid['seeds']} seed(s) per cell. Each cell: trials "
        "optimally performed of trials run, then the mean greedy return.",
        "",
        "| " + " | ".join(knobs + [heading(c) for c in columns]) + " |",
        "|" + " --- |" * (len(knobs) + len(columns)),
    ]
    for row in rows:
        shown = []
        for column in columns:
            r = cells.get((row, column))
            if r is None or not r["trials"]:
                shown.append("-")
                continue
            optimal = round(r["optimal_rate"] * r["trials"])
            shown.append(f"{optimal} of {r['trials']} ({_fmt(r['greedy_return_mean'])})")
        lines.append("| " + " | ".join([_fmt(v) for v in row] + shown) + " |")
    if results.get("wall_time_s") is not None:
        lines += ["", f"Wall time of the sweep: {results['wall_time_s']:.0f} s."]
    return "\n".join(lines) + "\n"


def _plot(rows: list[dict], params: list[str], path: Path) -> None:
    """Mean greedy return (with standard-error bars) against each grid field's values, in
    value order."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    shown = [r for r in rows if r["greedy_return_mean"] is not None]
    figure, axes = plt.subplots(
        1, max(1, len(params)), figsize=(4 * max(1, len(params)), 3.5), squeeze=False
    )
    for ax, name in zip(axes[0], params):
        values = sorted({r[name] for r in shown}, key=_order)
        x = [values.index(r[name]) for r in shown]
        y = [r["greedy_return_mean"] for r in shown]
        err = [r["greedy_return_stderr"] or 0.0 for r in shown]
        ax.errorbar(x, y, yerr=err, fmt="o", alpha=0.7, capsize=3)
        ax.set_xticks(range(len(values)), [str(v) for v in values], rotation=30, fontsize=8)
        ax.set_xlabel(name)
        ax.set_ylabel("mean greedy return")
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def _order(value: Any) -> tuple:
    """Numbers by value, then everything else by its text."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return (0, float(value), "")
    return (1, 0.0, str(value))
