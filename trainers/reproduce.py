"""``warehouse reproduce``: the thesis's Table 4.2 experiments, batched, with table and figures.

Every simulation (experiment x seed) is a :class:`SimulationSpec`; pending ones are split into
``jobs`` groups (vision and no-vision runs apart, since their lengths and widths differ), each
group trained as one batched computation in its own process. A finished simulation is written
at once to ``DIR/simulations/exp<id>-seed<k>.json``; running the command again skips those, so an
interrupted reproduction resumes without redoing finished simulations (unfinished ones start
over). ``results.json``, ``results.md`` and the figures are then rebuilt from the files.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import ConfigError, TrainConfig
from .runs import machine, versions, write_json

#: id -> (map, vision, thesis mean final return, stderr, seconds per simulation, note)
EXPERIMENTS: dict[int, tuple] = {
    1: ("simple_1", 3, 165.4, 19.2, 388, ""),
    2: ("simple_1", 0, 156.1, 37.9, 492, ""),
    3: ("simple_3", 3, 546.8, 17.4, 538, ""),
    4: ("simple_3", 0, None, None, None, "did not converge"),
    5: ("complex_2", 3, 346.2, 6.9, 751, ""),
    6: ("complex_2", 0, 153.5, 12.0, 849, "only one piece"),
    7: ("complex_4", 3, 707.0, 19.5, 917, ""),
    8: ("complex_4", 0, None, None, None, "did not converge"),
}
RESULT_CLASSES = ("failed", "partially performed", "suboptimally performed", "optimally performed")
#: agent fields that decide a reproduction's numbers; a resumed run must not change them
AGENT_FIELDS = (
    "hidden",
    "lr",
    "gamma",
    "buffer_size",
    "batch_size",
    "updates_per_step",
    "frames_per_batch",
    "eps_init",
    "eps_decay",
    "eps_min",
    "target",
    "target_interval",
    "tau",
    "double",
    "truncation_as_terminal",
    "max_steps",
    "pieces_array",
    "position",
)


@dataclass
class ReproduceOptions:
    experiments: list[int] = field(default_factory=lambda: list(EXPERIMENTS))
    seeds: int = 10
    episodes: int = 500
    out: Path = Path("reproduction")
    agent: TrainConfig = field(default_factory=TrainConfig)
    jobs: int = 2
    checkpoint_every: int = 500
    """Collector batches between checkpoints of a running batch of simulations."""

    def validate(self) -> ReproduceOptions:
        unknown = [e for e in self.experiments if e not in EXPERIMENTS]
        if unknown or not self.experiments:
            raise ConfigError(f"experiments must be ids from 1 to 8, got {self.experiments}")
        for name in ("seeds", "episodes", "jobs", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be an integer >= 1, got {value!r}")
        self.agent = self.agent.replace(episodes=self.episodes).validate()
        if self.agent.agent != "dqn":
            raise ConfigError("the reproduction trains the DQN agent; agent must be dqn")
        return self

    def settings(self) -> dict:
        return {
            "episodes": self.episodes,
            "agent": {k: getattr(self.agent, k) for k in AGENT_FIELDS},
        }


def _sim_file(out: Path, experiment: int, seed: int) -> Path:
    return out / "simulations" / f"exp{experiment}-seed{seed}.json"


def _groups(pending: list[tuple[int, int]], jobs: int) -> list[list[tuple[int, int]]]:
    """Split (experiment, seed) pairs into at most ``jobs`` batches, vision and no vision apart
    when there are two or more jobs (their episode lengths and widths differ most)."""
    if not pending:
        return []
    vision = [p for p in pending if EXPERIMENTS[p[0]][1] > 0]
    blind = [p for p in pending if EXPERIMENTS[p[0]][1] == 0]
    parts = [g for g in (vision, blind) if g] if jobs >= 2 else [pending]
    while len(parts) < min(jobs, len(pending)):
        parts.sort(key=len)
        largest = parts.pop()
        parts += [largest[::2], largest[1::2]]
    return parts


def _group_checkpoint(out: Path, group: list[tuple[int, int]]) -> Path:
    name = "-".join(f"{e}.{s}" for e, s in sorted(group))
    return out / "checkpoints" / f"batch-{name}.pt"


def _saved_groups(out: Path, pending: list[tuple[int, int]]) -> list[list[tuple[int, int]]]:
    """Batches that were interrupted: their checkpoints name their simulations."""
    groups = []
    for path in sorted((out / "checkpoints").glob("batch-*.pt")):
        if ".prev" in path.name:
            continue
        group = [
            tuple(int(x) for x in item.split("."))
            for item in path.stem.removeprefix("batch-").split("-")
        ]
        if any(tuple(g) in pending for g in group):
            groups.append([tuple(g) for g in group])
    return groups


def _run_group(group: list[tuple[int, int]], agent: dict, out: str, every: int) -> float:
    from .batched import SimulationSpec, train_simulations

    config = TrainConfig(**agent)
    specs = [
        SimulationSpec(
            EXPERIMENTS[e][0],
            EXPERIMENTS[e][1],
            seed,
            config.pieces_array,
            config.position,
            tag=str(e),
        )
        for e, seed in group
    ]
    start = time.perf_counter()

    def save(result) -> None:
        data = result.as_dict()
        data["experiment"] = int(result.spec.tag)
        data["batch_size"] = len(group)
        write_json(_sim_file(Path(out), int(result.spec.tag), result.spec.seed), data)

    checkpoint = _group_checkpoint(Path(out), group)
    checkpoint.parent.mkdir(parents=True, exist_ok=True)
    train_simulations(specs, config, on_finish=save, checkpoint=checkpoint, checkpoint_every=every)
    return time.perf_counter() - start


def reproduce(options: ReproduceOptions, progress=print) -> dict:
    """Run (or resume) the reproduction into ``options.out``; returns ``results.json``'s dict."""
    options.validate()
    out = Path(options.out)
    (out / "simulations").mkdir(parents=True, exist_ok=True)
    settings_file = out / "settings.json"
    if settings_file.exists():
        previous = json.loads(settings_file.read_text())
        if previous != options.settings():
            raise ConfigError(
                f"out: {out} holds a reproduction with other settings; choose another --out"
            )
    else:
        write_json(settings_file, options.settings())
    wanted = [(e, s) for e in options.experiments for s in range(options.seeds)]
    pending = [p for p in wanted if not _sim_file(out, *p).exists()]
    done = len(wanted) - len(pending)
    progress(f"{len(wanted)} simulations: {done} already finished, {len(pending)} to run")
    resumed = _saved_groups(out, pending)
    in_resumed = {p for g in resumed for p in g}
    groups = resumed + _groups([p for p in pending if p not in in_resumed], options.jobs)
    if resumed:
        progress(f"resuming {len(resumed)} interrupted batch(es) from their checkpoints")
    agent = options.agent.to_dict()
    start = time.perf_counter()
    if len(groups) == 1:
        _run_group(groups[0], agent, str(out), options.checkpoint_every)
    elif groups:
        # The pool's resource tracker (a separate process) would print a warning about
        # semaphores that TorchRL's collectors leave to it at exit; it is harmless.
        os.environ.setdefault("PYTHONWARNINGS", "ignore:resource_tracker:UserWarning")
        context = multiprocessing.get_context("spawn")
        with context.Pool(min(len(groups), max(options.jobs, len(resumed)))) as pool:
            waits = [
                pool.apply_async(_run_group, (g, agent, str(out), options.checkpoint_every))
                for g in groups
            ]
            for wait in waits:
                wait.get()
    wall = time.perf_counter() - start
    results = collect_results(options, out, wall if pending else None)
    write_json(out / "results.json", results)
    (out / "results.md").write_text(results_markdown(results))
    plot_figures(results, options, out)
    return results


def collect_results(options: ReproduceOptions, out: Path, wall: float | None) -> dict:
    import warehouse

    experiments = []
    for e in options.experiments:
        name, vision, thesis_mean, thesis_se, thesis_s, note = EXPERIMENTS[e]
        sims = [json.loads(_sim_file(out, e, s).read_text()) for s in range(options.seeds)]
        finals = np.array([sim["returns"][-1] for sim in sims], dtype=float)
        classes = [sim["greedy"]["result"] for sim in sims]
        optimum = warehouse.solve(name)
        stderr = float(finals.std(ddof=1) / math.sqrt(len(finals))) if len(finals) > 1 else None
        experiments.append(
            {
                "id": e,
                "map": name,
                "vision": vision,
                "simulations": len(sims),
                "episodes": options.episodes,
                "final_mean_return": float(finals.mean()),
                "final_stderr": stderr,
                "mean_time_per_simulation_s": float(
                    np.mean([s["wall_s"] / s["batch_size"] for s in sims])
                ),
                "mean_env_steps": float(np.mean([s["env_steps"] for s in sims])),
                "optimally_performed": classes.count("optimally performed"),
                "results": classes,
                "greedy_mean_return": float(np.mean([s["greedy"]["return"] for s in sims])),
                "optimal_return": optimum.total_return,
                "optimal_steps": optimum.steps,
                "thesis": {
                    "final_mean_return": thesis_mean,
                    "stderr": thesis_se,
                    "time_s": thesis_s,
                    "note": note,
                },
                "mean_return_per_episode": np.mean([s["returns"] for s in sims], axis=0).tolist(),
                "stderr_per_episode": (
                    np.std([s["returns"] for s in sims], axis=0, ddof=1) / math.sqrt(len(sims))
                ).tolist()
                if len(sims) > 1
                else None,
                "mean_epsilon_per_episode": np.mean([s["epsilon"] for s in sims], axis=0).tolist(),
            }
        )
    return {
        "machine": {**machine(), "versions": versions()},
        "seeds": list(range(options.seeds)),
        "settings": options.settings(),
        "wall_time_s": wall,
        "experiments": experiments,
    }


def results_markdown(results: dict) -> str:
    m = results["machine"]
    lines = [
        "# Reproduction of the thesis's Table 4.2",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores; torch {m['versions'].get('torch')}, "
        f"torchrl {m['versions'].get('torchrl')}, Python {m['versions'].get('python')}. "
        f"Seeds {results['seeds'][0]}..{results['seeds'][-1]} per experiment.",
        "",
    ]
    if results.get("wall_time_s") is not None:
        lines += [f"Wall time of this run: {results['wall_time_s']:.0f} s.", ""]
    lines += [
        "| # | map | vision | final mean return | std. error | s / simulation | optimally "
        "performed | greedy mean return (optimum) | thesis return | thesis s.e. | thesis s |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for x in results["experiments"]:
        t = x["thesis"]
        thesis_return = (
            f"{t['final_mean_return']}" if t["final_mean_return"] is not None else t["note"]
        )
        if t["final_mean_return"] is not None and t["note"]:
            thesis_return += f" ({t['note']})"
        se = f"{x['final_stderr']:.1f}" if x["final_stderr"] is not None else "-"
        lines.append(
            f"| {x['id']} | {x['map']} | {'3x3' if x['vision'] else 'none'} | "
            f"{x['final_mean_return']:.1f} | {se} | {x['mean_time_per_simulation_s']:.1f} | "
            f"{x['optimally_performed']} of {x['simulations']} | "
            f"{x['greedy_mean_return']:.1f} ({x['optimal_return']:g}) | {thesis_return} | "
            f"{t['stderr'] if t['stderr'] is not None else '-'} | "
            f"{t['time_s'] if t['time_s'] is not None else '-'} |"
        )
    lines += ["", "Greedy Table 3.1 result of each simulation:", ""]
    for x in results["experiments"]:
        counts = ", ".join(
            f"{x['results'].count(c)} {c}" for c in RESULT_CLASSES if x["results"].count(c)
        )
        lines.append(f"- experiment {x['id']} ({x['map']}, vision {x['vision']}): {counts}")
    lines += [
        "",
        "s / simulation is the batch's elapsed time when the simulation finished divided by "
        "the simulations trained together in that batch (the cost of one simulation when many "
        "share one computation).",
        "",
        "![mean return per episode](figure_returns.png)",
        "",
        "![exploration rate](figure_epsilon.png)",
        "",
    ]
    return "\n".join(lines)


def plot_figures(results: dict, options: ReproduceOptions, out: Path) -> None:
    """``figure_returns.png`` (Figs. 5.2-5.3: mean return per episode with standard-error bands,
    one panel per map, vision and none) and ``figure_epsilon.png`` (Fig. 5.1)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    maps = list(dict.fromkeys(x["map"] for x in results["experiments"]))
    columns = min(2, len(maps))
    rows = math.ceil(len(maps) / columns)
    figure, axes = plt.subplots(rows, columns, figsize=(6 * columns, 3.8 * rows), squeeze=False)
    for ax, name in zip(axes.flat, maps):
        for x in results["experiments"]:
            if x["map"] != name:
                continue
            mean = np.array(x["mean_return_per_episode"])
            episodes = np.arange(1, len(mean) + 1)
            label = f"exp {x['id']}: {'3x3 vision' if x['vision'] else 'no vision'}"
            (line,) = ax.plot(episodes, mean, linewidth=1.2, label=label)
            if x["stderr_per_episode"] is not None:
                se = np.array(x["stderr_per_episode"])
                ax.fill_between(episodes, mean - se, mean + se, alpha=0.25, color=line.get_color())
        ax.axhline(
            results["experiments"][[x["map"] for x in results["experiments"]].index(name)][
                "optimal_return"
            ],
            color="k",
            linestyle=":",
            linewidth=1,
            label="optimum",
        )
        ax.set_title(name)
        ax.set_xlabel("episode")
        ax.set_ylabel("mean return")
        ax.legend(fontsize=8, loc="lower right")
    for ax in list(axes.flat)[len(maps) :]:
        ax.set_visible(False)
    figure.tight_layout()
    figure.savefig(out / "figure_returns.png", dpi=100)
    plt.close(figure)

    figure, ax = plt.subplots(figsize=(7, 4))
    for x in results["experiments"]:
        eps = x["mean_epsilon_per_episode"]
        ax.plot(np.arange(1, len(eps) + 1), eps, linewidth=1.2, label=f"exp {x['id']}")
    ax.set_xlabel("episode")
    ax.set_ylabel("exploration rate (mean over simulations)")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8, ncol=2)
    figure.tight_layout()
    figure.savefig(out / "figure_epsilon.png", dpi=100)
    plt.close(figure)
