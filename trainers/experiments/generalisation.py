"""``warehouse reproduce --suite generalisation``: one policy for maps it has never seen.

The Procgen protocol on the warehouse: each row trains a many-maps agent
(:mod:`trainers.engines.many_maps`, the settings of ``--preset general`` unless ``--preset`` or
``--config`` say otherwise) on K training layouts of one generator distribution, for K in
{10, 100, 1000} and unlimited (a new layout every episode), ``seeds`` seeds each, plus a row
with moving pieces and a row with the collect action (both unlimited). Every run is then
graded, greedily, on the same 200 held-out layouts of the distribution's **test** split
(generator seeds from 2^30 up, never drawn in training) and zero-shot on the thesis's four maps
(where they fit the observation), each episode against its layout's exact optimum
(:func:`trainers.heldout.evaluate_layouts`).

Each run is an ordinary run directory under ``OUT/runs/<row>-seed<s>``: an interrupted suite
resumes every unfinished run from its checkpoint and skips the finished ones, and its grades
are kept in ``OUT/evaluations``. ``results.json``, ``results.md`` and
``figure_generalisation.png`` (held-out optimal fraction against K) are written from them;
``warehouse report`` builds docs/GENERALISATION.md from ``results.json``.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import ConfigError, TrainConfig
from ..runs.files import write_json
from ..runs.provenance import machine, versions
from .ray_cluster import run_tasks
from .workers import worker_pool

#: The distribution every row trains on and is tested on (the ``general`` preset's).
DISTRIBUTION = "generated:5-7x5-7:p1-4:w0.2"
#: Held-out test layouts per run.
TEST_LAYOUTS = 200
#: Every row's episodes when ``--episodes`` is not given (the general preset trains 12,000):
#: the six rows of three seeds then take under an hour here on two processes. Every row
#: trains as long, so a small K is not also a small budget (its memory of 50,000 transitions
#: fills after about 1,500 episodes, the same for every K).
SUITE_EPISODES = 5000
#: Maps every run also plays zero-shot (the thesis's four, then the large bundled map).
ZERO_SHOT_MAPS = ("simple_1", "simple_3", "complex_2", "complex_4", "warehouse_10x12")


@dataclass(frozen=True)
class GeneralRow:
    """One row of the suite: K training levels (None: a new one every episode), the share of
    the run's episode budget it trains for, and fields changed from the suite's agent."""

    key: str
    levels: int | None
    budget: float = 1.0
    changes: tuple[tuple[str, object], ...] = ()
    graded_by: str = "optimal"
    """"optimal" (Table 3.1 against the exact optimum) or "delivered" (moving pieces: the
    static layout's optimum is no longer exact)."""

    def label(self) -> str:
        k = "unlimited" if self.levels is None else f"K = {self.levels}"
        extra = ", ".join(f"{name} = {value}" for name, value in self.changes)
        return f"{k}, {extra}" if extra else k


ROWS: tuple[GeneralRow, ...] = (
    GeneralRow("k10", 10),
    GeneralRow("k100", 100),
    GeneralRow("k1000", 1000),
    GeneralRow("unlimited", None),
    GeneralRow("motion", None, changes=(("piece_motion", 0.1),), graded_by="delivered"),
    GeneralRow("collect", None, changes=(("collect", "action"),)),
)


@dataclass
class GeneralisationOptions:
    """What ``warehouse reproduce --suite generalisation`` runs."""

    agent: TrainConfig = field(default_factory=TrainConfig)
    """The agent's settings (the general preset's by default); ``layouts`` is each row's."""
    seeds: int = 3
    episodes: int | None = SUITE_EPISODES
    """Episodes of every run (None: the agent's)."""
    out: Path = Path("generalisation")
    jobs: int = 2
    rows: tuple[str, ...] | None = None
    """Row keys to run (None: all of them)."""
    address: str | None = None
    """Train the runs as Ray tasks on the cluster at this address (as
    ``ReproduceOptions.address``) instead of a local process pool."""

    def chosen_rows(self) -> list[GeneralRow]:
        """The rows to run: ``rows``, or every row the agent trains (the supervised
        learner, ``agent = "supervised"``, has no exact values under moving pieces, so it
        leaves the motion row out)."""
        keys = {row.key: row for row in ROWS}
        if self.rows is None:
            return [row for row in ROWS if self._takes(row)]
        unknown = [k for k in self.rows if k not in keys]
        if unknown:
            raise ConfigError(f"rows: unknown row {unknown[0]!r}; the rows are {', '.join(keys)}")
        refused = [k for k in self.rows if not self._takes(keys[k])]
        if refused:
            raise ConfigError(
                f"rows: {refused[0]} moves the pieces, and agent = {self.agent.agent} learns "
                "exact values of static layouts; leave it out"
            )
        return [keys[k] for k in self.rows]

    def _takes(self, row: GeneralRow) -> bool:
        return self.agent.agent != "supervised" or "piece_motion" not in dict(row.changes)

    def run_config(self, row: GeneralRow, seed: int) -> TrainConfig:
        """The config of run (row, seed)."""
        episodes = self.episodes or self.agent.episodes
        spec = DISTRIBUTION + ("" if row.levels is None else f":n{row.levels}")
        return self.agent.replace(
            layouts=spec,
            seed=seed,
            episodes=max(1, round(episodes * row.budget)),
            out=str(self.out / "runs" / f"{row.key}-seed{seed}"),
            quiet=True,
            **dict(row.changes),
        ).validate()

    def settings(self) -> dict:
        return {"suite": "generalisation", "agent": self.agent.to_dict(), "seeds": self.seeds,
                "episodes": self.episodes}  # fmt: skip


def reproduce_generalisation(options: GeneralisationOptions, progress=print) -> dict:
    """Run (or resume) the suite into ``options.out``; returns ``results.json``'s dict."""
    if options.seeds < 1 or options.jobs < 1:
        raise ConfigError("--seeds and --jobs must be at least 1")
    out = Path(options.out)
    out.mkdir(parents=True, exist_ok=True)
    settings_file = out / "settings.json"
    wanted = {**options.settings(), "agent": {**options.settings()["agent"], "out": None}}
    if settings_file.exists():
        if json.loads(settings_file.read_text()) != wanted:
            raise ConfigError(f"out: {out} holds a suite with other settings; choose another --out")
    else:
        write_json(settings_file, wanted)
    runs = [(row, s) for row in options.chosen_rows() for s in range(options.seeds)]
    configs = [options.run_config(row, s) for row, s in runs]
    pending = [c for c in configs if not (Path(c.out) / "summary.json").exists()]
    progress(f"{len(configs)} runs: {len(configs) - len(pending)} already finished, "
             f"{len(pending)} to run")  # fmt: skip
    start = time.perf_counter()
    if options.address is not None and pending:
        tasks = [
            {
                "function": "trainers.experiments.generalisation:train_one_task",
                "args": [{**c.to_dict(), "out": str(Path(c.out).resolve())}],
            }
            for c in pending
        ]
        run_tasks(
            "warehouse reproduce --address",
            tasks,
            out,
            options.address,
            lambda result: progress(result["line"]),
        )
    elif len(pending) == 1 or options.jobs == 1:
        for config in pending:
            progress(_train_one(config.to_dict()))
    elif pending:
        os.environ.setdefault("PYTHONWARNINGS", "ignore:resource_tracker:UserWarning")
        with worker_pool(min(options.jobs, len(pending))) as pool:
            for line in pool.imap_unordered(_train_one, [c.to_dict() for c in pending]):
                progress(line)
    wall_file = out / "wall_time.json"
    wall = json.loads(wall_file.read_text())["seconds"] if wall_file.exists() else 0.0
    wall += time.perf_counter() - start if pending else 0.0
    write_json(wall_file, {"seconds": wall})
    progress("grading every run on the held-out layouts and the thesis maps")
    graded = [_graded(out, row, config) for (row, _), config in zip(runs, configs)]
    results = gather(options, runs, graded, wall)
    write_json(out / "results.json", results)
    (out / "results.md").write_text(generalisation_markdown(results))
    plot_curve(results, out / "figure_generalisation.png")
    return results


def train_one_task(config: dict) -> dict:
    """One run, in a Ray worker (``reproduce --address``): ``{"line": ...}``, its progress
    line."""
    return {"line": _train_one(config)}


def _train_one(config: dict) -> str:
    """Train or resume one run (in a worker process); one line for the progress."""
    from ..training import resume, train

    config = TrainConfig.from_saved(config)
    start = time.perf_counter()
    path = Path(config.out)
    result = resume(path) if (path / "config.json").exists() else train(config)
    heldout = result.summary["validation"]
    seconds = time.perf_counter() - start
    share = heldout["optimal_fraction"]
    return f"{path.name}: {seconds:.0f} s, {share:.0%} optimal on its validation layouts"


def _graded(out: Path, row: GeneralRow, config: TrainConfig) -> dict:
    """Run (row, seed)'s grades (cached in ``OUT/evaluations``)."""
    import warehouse

    from ..heldout import check_fits, evaluate_layouts
    from ..kinds import load_agent

    cache = out / "evaluations" / f"{Path(config.out).name}.json"
    cache.parent.mkdir(exist_ok=True)
    if cache.exists():
        return json.loads(cache.read_text())
    network = load_agent(config.out).network
    test = warehouse.layout_source(DISTRIBUTION).first(TEST_LAYOUTS, "test")
    report = evaluate_layouts(network, config, test)
    # the generalisation gap: the same policy on (up to 200 of) the levels it trained on
    from ..engines.levels import LevelDraws

    pool = LevelDraws(warehouse.layout_source(config.layouts), 1, TEST_LAYOUTS, 0).layouts
    trained = evaluate_layouts(network, config, pool[:TEST_LAYOUTS])
    zero_shot = {}
    for name in ZERO_SHOT_MAPS:
        layout = warehouse.load_map(name)
        try:
            check_fits(config, [layout])
        except ConfigError:
            zero_shot[name] = "does not fit the observation"
            continue
        zero_shot[name] = evaluate_layouts(network, config, [layout])["layouts"][0]["result"]
    summary = json.loads((Path(config.out) / "summary.json").read_text())
    graded = {
        "run": Path(config.out).name,
        "row": row.key,
        "seed": config.seed,
        "episodes": config.episodes,
        "wall_time_s": summary["wall_time_s"],
        "env_steps": summary["env_steps"],
        "updates": summary["updates"],
        "levels": summary.get("training_levels"),  # how the run drew them (a curriculum's)
        "heldout": {k: v for k, v in report.items() if k != "layouts"},
        "training": {k: v for k, v in trained.items() if k != "layouts"},
        "zero_shot": zero_shot,
    }
    write_json(cache, graded)
    return graded


def _mean_stderr(values: list[float]) -> tuple[float, float | None]:
    array = np.asarray(values, dtype=float)
    stderr = float(array.std(ddof=1) / math.sqrt(len(array))) if len(array) > 1 else None
    return float(array.mean()), stderr


def gather(options: GeneralisationOptions, runs, graded: list[dict], wall: float) -> dict:
    """``results.json``: one row per suite row, its runs' grades and their means."""
    rows = []
    for row in options.chosen_rows():
        mine = [g for g in graded if g["row"] == row.key]
        entry = {"key": row.key, "label": row.label(), "levels": row.levels,
                 "graded_by": row.graded_by, "runs": mine}  # fmt: skip
        for name in ("optimal_fraction", "delivered_fraction", "return_ratio"):
            mean, stderr = _mean_stderr([g["heldout"][name] for g in mine])
            entry[name], entry[f"{name}_stderr"] = mean, stderr
        mean, stderr = _mean_stderr([g["training"]["optimal_fraction"] for g in mine])
        entry["training_optimal_fraction"], entry["training_optimal_fraction_stderr"] = (
            mean,
            stderr,
        )
        entry["episodes"] = mine[0]["episodes"]
        entry["train_wall_s_mean"] = float(np.mean([g["wall_time_s"] for g in mine]))
        optimal = "optimally performed"
        entry["zero_shot_optimal"] = {
            name: sum(g["zero_shot"][name] == optimal for g in mine) for name in ZERO_SHOT_MAPS
        }
        entry["zero_shot_fits"] = {
            name: mine[0]["zero_shot"][name] != "does not fit the observation"
            for name in ZERO_SHOT_MAPS
        }
        rows.append(entry)
    return {
        "suite": "generalisation",
        "distribution": DISTRIBUTION,
        "test_layouts": TEST_LAYOUTS,
        "seeds": options.seeds,
        "settings": {"agent": options.agent.to_dict()},
        "rows": rows,
        "wall_time_s": wall,
        "machine": machine(),
        "versions": versions(),
    }


def _cell(mean: float, stderr: float | None) -> str:
    return f"{mean:.1%}" + ("" if stderr is None else f" ± {stderr:.1%}")


def generalisation_markdown(results: dict) -> str:
    """``results.md``: the table of every row and the figure."""
    seeds = results["seeds"]
    lines = [
        "# Generalisation suite",
        "",
        f"Training distribution `{results['distribution']}`; every run is graded greedily on "
        f"the same {results['test_layouts']} held-out layouts of its test split (never drawn "
        f"in training), on up to {results['test_layouts']} of the layouts it trained on (the "
        f"first its level draws gave it; all K when K is smaller) and zero-shot on the thesis "
        f"maps; {seeds} seeds per row, mean ± standard error over seeds.",
        "",
        "| row | episodes | held-out optimally performed | every piece delivered | "
        "return / optimum | training layouts optimally performed | thesis maps optimal (of "
        "seeds) | train s / run |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for row in results["rows"]:
        zero = ", ".join(
            f"{name} {row['zero_shot_optimal'][name]}/{seeds}"
            for name in ZERO_SHOT_MAPS
            if row["zero_shot_fits"][name]
        )
        graded = "" if row["graded_by"] == "optimal" else " (graded by pieces delivered)"
        lines.append(
            f"| {row['label']}{graded} | {row['episodes']} | "
            f"{_cell(row['optimal_fraction'], row['optimal_fraction_stderr'])} | "
            f"{_cell(row['delivered_fraction'], row['delivered_fraction_stderr'])} | "
            f"{_cell(row['return_ratio'], row['return_ratio_stderr'])} | "
            f"{_cell(row['training_optimal_fraction'], row['training_optimal_fraction_stderr'])}"
            f" | {zero} | "
            f"{row['train_wall_s_mean']:.0f} |"
        )
    unfit = [n for n in ZERO_SHOT_MAPS if not results["rows"][0]["zero_shot_fits"][n]]
    if unfit:
        lines += ["", f"Not played zero-shot (larger than the observation): {', '.join(unfit)}."]
    wall = results.get("wall_time_s")
    lines += [
        "",
        "![held-out optimal fraction against K](figure_generalisation.png)",
        "",
        f"Wall time of the suite's training runs: {wall:.0f} s on "
        f"{results['machine'].get('cpu', 'this machine')} (the grading after them is not "
        "counted)."
        if wall
        else "",
    ]
    return "\n".join(lines).rstrip() + "\n"


def plot_curve(results: dict, path: Path) -> None:
    """Held-out optimal and delivered fractions against K, log scale, beside the optimal
    fraction on the training layouts (the gap); unlimited drawn at the right end."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    curve = [r for r in results["rows"] if not dict_changes(r)]
    if not curve:
        return
    finite = [r["levels"] for r in curve if r["levels"] is not None]
    right = (max(finite) if finite else 1000) * 10
    xs = [right if r["levels"] is None else r["levels"] for r in curve]
    figure, ax = plt.subplots(figsize=(6, 3.8))
    for name, label in (("optimal_fraction", "optimally performed"),
                        ("delivered_fraction", "every piece delivered")):  # fmt: skip
        ys = [r[name] for r in curve]
        errors = [r[f"{name}_stderr"] or 0.0 for r in curve]
        ax.errorbar(xs, ys, yerr=errors, marker="o", capsize=3, label=f"held out: {label}")
    trained = [r["training_optimal_fraction"] for r in curve]
    errors = [r["training_optimal_fraction_stderr"] or 0.0 for r in curve]
    ax.errorbar(xs, trained, yerr=errors, marker="s", capsize=3, linestyle="--",
                color="grey", label="its training layouts: optimally performed")  # fmt: skip
    ax.set_xscale("log")
    ax.set_xticks(xs, ["unlimited" if r["levels"] is None else str(r["levels"]) for r in curve])
    ax.set_xlabel("training layouts K")
    ax.set_ylabel("fraction of layouts")
    ax.set_ylim(0, 1)
    ax.legend()
    ax.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)


def dict_changes(row: dict) -> bool:
    """Whether a results row changes the agent (moving pieces, the collect action)."""
    return row["key"] in {r.key for r in ROWS if r.changes}


__all__ = [
    "DISTRIBUTION",
    "GeneralRow",
    "GeneralisationOptions",
    "ROWS",
    "generalisation_markdown",
    "reproduce_generalisation",
]
