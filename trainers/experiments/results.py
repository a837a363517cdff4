"""The reproduction's results: ``results.json`` (structured rows), ``results.md`` and figures.

Everything here reads the per-simulation files a reproduction wrote; nothing is computed twice,
and ``warehouse report`` reuses the same rows.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from warehouse import TaskResult

from ..config import PPO_AGENTS, field_names
from ..runs.provenance import machine, versions
from .thesis import ReproduceOptions

#: Training episodes at the end of a simulation over which per-episode counts are averaged.
FINAL_WINDOW = 50
#: Table 3.1's classes, worst first.
RESULT_CLASSES = tuple(r.value for r in TaskResult)


def sim_file(out: Path, experiment: int, seed: int, suffix: str = ".json") -> Path:
    """Where simulation (experiment, seed) of a reproduction in ``out`` is written."""
    return out / "simulations" / f"exp{experiment}-seed{seed}{suffix}"


def _batch_of(simulation: dict) -> int:
    """The simulations trained together with ``simulation`` (files before 0.2 call it
    ``batch_size``)."""
    return simulation.get("simulations_in_batch", simulation.get("batch_size"))


def gather_results(options: ReproduceOptions, out: Path, wall: float | None) -> dict:
    """``results.json``'s dict: one structured row per experiment, from the simulation files."""
    import warehouse

    experiments = []
    table = options.table
    for e in options.experiments:
        x = table[e]
        name, vision = x.map, x.vision
        sims = [json.loads(sim_file(out, e, s).read_text()) for s in range(options.seeds)]
        finals = np.array([sim["returns"][-1] for sim in sims], dtype=float)
        classes = [sim["greedy"]["result"] for sim in sims]
        collect = getattr(options.agent, "collect", "step")
        optimum = warehouse.solve(name, collect=collect)
        robots = warehouse.load_map(name).n_robots
        stderr = float(finals.std(ddof=1) / math.sqrt(len(finals))) if len(finals) > 1 else None
        gamma = options.learner_config(x.agent).gamma  # the actor-critics have their own
        ceiling = _gamma_ceiling(name, gamma, collect)
        fleet = {
            "ceiling_return": None if ceiling is None else ceiling.total_return,
            "ceiling_result": None if ceiling is None else ceiling.result.value,
        }
        if robots > 1:
            fleet |= {
                "ceiling_makespan": None if ceiling is None else ceiling.makespan,
                "optimal_makespan": optimum.makespan,
                "optimal_sum_of_steps": optimum.sum_of_steps,
                "optimum_exact": optimum.exact,
                "optimal_bound": optimum.bound,
                "greedy_mean_makespan": float(np.mean([s["greedy"]["steps"] for s in sims])),
                "greedy_mean_robot_blocks": float(
                    np.mean([s["greedy"].get("robot_blocks", 0) for s in sims])
                ),
                "final_robot_blocks_per_episode": float(
                    np.mean([np.mean(s["robot_blocks"][-FINAL_WINDOW:]) for s in sims])
                ),
            }
        experiments.append(
            {
                "id": e,
                "map": name,
                "vision": vision,
                "agent": x.agent,
                "gamma": gamma,
                "robots": robots,
                "simulations": len(sims),
                "episodes": options.episodes * x.episodes_scale,
                "envs": x.envs,  # None: its learner's settings' worlds
                "final_mean_return": float(finals.mean()),
                "final_stderr": stderr,
                "mean_time_per_simulation_s": float(
                    np.mean([s["wall_s"] / _batch_of(s) for s in sims])
                ),
                "mean_env_steps": float(np.mean([s["env_steps"] for s in sims])),
                # simulations that never made a learning update (None: files before 0.2)
                "never_learned": (
                    sum(s["learning_episodes"] == 0 for s in sims)
                    if all("learning_episodes" in s for s in sims)
                    else None
                ),
                "optimally_performed": classes.count("optimally performed"),
                "results": classes,
                "greedy_mean_return": float(np.mean([s["greedy"]["return"] for s in sims])),
                "greedy_returns": [float(s["greedy"]["return"]) for s in sims],
                "optimal_return": optimum.total_return,
                "optimal_steps": optimum.steps,
                "thesis": {
                    "final_mean_return": x.thesis_return,
                    "stderr": x.thesis_stderr,
                    "time_s": x.thesis_seconds,
                    "note": x.note,
                },
                "mean_return_per_episode": np.mean([s["returns"] for s in sims], axis=0).tolist(),
                "stderr_per_episode": (
                    np.std([s["returns"] for s in sims], axis=0, ddof=1) / math.sqrt(len(sims))
                ).tolist()
                if len(sims) > 1
                else None,
                "mean_epsilon_per_episode": np.mean([s["epsilon"] for s in sims], axis=0).tolist(),
                **fleet,
            }
        )
    return {
        "suite": options.suite,
        "machine": {**machine(), "versions": versions()},
        "seeds": list(range(options.seeds)),
        "settings": options.settings(),
        "wall_time_s": wall,
        "experiments": experiments,
    }


def results_markdown(results: dict) -> str:
    if results.get("suite", "thesis") == "fleets":
        return fleet_markdown(results)
    if results.get("suite") == "generated":
        return generated_markdown(results)
    lines = _heading(results, "Reproduction of the thesis's Table 4.2")
    gamma = results.get("settings", {}).get("agent", {}).get("gamma", 0.95)
    lines += [
        "| # | map | vision | final mean return | std. error | s / simulation | optimally "
        "performed | greedy mean return (optimum, gamma ceiling) | thesis return | thesis s.e. "
        "| thesis s |",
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
            f"{x['greedy_mean_return']:.1f} ({x['optimal_return']:g}, "
            f"{_ceiling_cell(x, gamma)}) | {thesis_return} | "
            f"{t['stderr'] if t['stderr'] is not None else '-'} | "
            f"{t['time_s'] if t['time_s'] is not None else '-'} |"
        )
    lines += ["", "Greedy Table 3.1 result of each simulation:", ""]
    lines += _grades(results, lambda x: f"vision {x['vision']}")
    lines += [
        "",
        "s / simulation is the batch's elapsed time when the simulation finished divided by "
        "the simulations trained together in that batch (the cost of one simulation when many "
        "share one computation). The gamma ceiling is the undiscounted return of the policy "
        "that is exactly optimal for the agent's discount (`warehouse solve MAP --gamma G`): "
        "no agent with that gamma can do better, however well it learns. The greedy "
        f"episode is the robot's argmax {_policy_weights(results)}.",
        "",
        "![mean return per episode](figure_returns.png)",
        "",
        "![exploration rate](figure_epsilon.png)",
        "",
    ]
    return "\n".join(lines)


def _heading(results: dict, title: str) -> list[str]:
    """The title, the machine and versions, the seeds and (when known) the wall time."""
    m = results["machine"]
    lines = [
        f"# {title}",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores; torch {m['versions'].get('torch')}, "
        f"torchrl {m['versions'].get('torchrl')}, Python {m['versions'].get('python')}. "
        f"Seeds {results['seeds'][0]}..{results['seeds'][-1]} per experiment.",
        "",
    ]
    if results.get("wall_time_s") is not None:
        lines += [f"Wall time of this run: {results['wall_time_s']:.0f} s.", ""]
    runs = results.get("experiments", [])
    if runs and runs[0].get("episodes") is not None:
        common = results.get("settings", {}).get("episodes", runs[0]["episodes"])  # --episodes
        others = "".join(
            f"; experiment {x['id']}: {x['episodes']:,}"
            + (f" over {x['envs']} worlds" if x.get("envs") else "")
            for x in runs
            if x["episodes"] != common or x.get("envs")
        )
        lines += [f"Episodes per simulation: {common:,} (the thesis's: 500){others}.", ""]
    warning = untrained_warning(results)
    if warning:
        lines += [f"Warning: {warning}", ""]
    agent = results.get("settings", {}).get("agent")
    ppo = results.get("settings", {}).get("ppo_agent")
    learners = {x.get("agent") for x in runs}
    if agent is not None and learners - set(PPO_AGENTS):
        lines += [f"Settings: {settings_line(agent)}.", ""]
    if ppo is not None and learners & set(PPO_AGENTS):
        described = settings_line({**ppo, "agent": PPO_AGENTS[0]})  # a preset for ippo, mappo
        lines += [f"Settings of the actor-critic rows: {described}.", ""]
    return lines


def untrained_warning(results: dict) -> str | None:
    """One line when some simulations never made a learning update (their replay memory
    never filled), so their greedy results are an untrained network's; else None."""
    counts = [x.get("never_learned") or 0 for x in results.get("experiments", [])]
    total = sum(x.get("simulations", 0) for x in results.get("experiments", []))
    if not sum(counts):
        return None
    return (
        f"{sum(counts)} of {total} simulations never made a learning update (the replay memory "
        "never filled in their episodes), so their greedy results are an untrained network's; "
        "use more --episodes, a smaller buffer_size or warmup_episodes"
    )


def settings_line(agent: dict) -> str:
    """The agent settings of a reproduction in words: the preset they follow (listing its
    fields) and what they change from it."""
    from ..config import TrainConfig
    from ..presets import preset_fields
    from ..settings import matching_preset

    known = {k: v for k, v in agent.items() if k in field_names()}
    name, changes = matching_preset(TrainConfig(**known))

    def listed(values: dict) -> str:
        return ", ".join(f"{k} = {v}" for k, v in values.items())

    if name == "thesis":
        text = "the thesis's"
    else:
        text = f"the {name} preset ({listed(preset_fields(name))})"
    return text + (f" except {listed(changes)}" if changes else "")


def _grades(results: dict, describe) -> list[str]:
    """One line per experiment: how many simulations got each Table 3.1 class."""
    lines = []
    for x in results["experiments"]:
        counts = ", ".join(
            f"{x['results'].count(c)} {c}" for c in RESULT_CLASSES if x["results"].count(c)
        )
        lines.append(f"- experiment {x['id']} ({x['map']}, {describe(x)}): {counts}")
    return lines


def _gamma_ceiling(name: str, gamma: float, collect: str = "step"):
    """The map's gamma ceiling (a fleet's: the team's), or None beyond the solvers."""
    import warehouse

    try:
        return warehouse.gamma_ceiling(name, gamma, collect=collect)
    except warehouse.SolverError:
        return None


def _ceiling_return(x: dict, gamma: float) -> float | None:
    """The gamma ceiling's return (computed here for results written before it was kept)."""
    if x.get("ceiling_return") is None:
        ceiling = _gamma_ceiling(x["map"], gamma)
        return None if ceiling is None else ceiling.total_return
    return x["ceiling_return"]


def _ceiling_cell(x: dict, gamma: float) -> str:
    value = _ceiling_return(x, gamma)
    return "unknown" if value is None else f"{value:g}"


def generated_summary(results: dict) -> list[dict]:
    """The generated suite in figures, per vision: simulations, how many were optimally
    performed and how many reached the gamma ceiling, the mean of greedy return / optimum
    (each experiment weighted alike), and the maps whose ceiling is below the optimum."""
    rows = []
    for vision in sorted({x["vision"] for x in results["experiments"]}, reverse=True):
        group = [x for x in results["experiments"] if x["vision"] == vision]
        sims = sum(x["simulations"] for x in group)
        at_ceiling = sum(sum(r >= x["ceiling_return"] for r in x["greedy_returns"]) for x in group)
        rows.append(
            {
                "vision": vision,
                "maps": len(group),
                "simulations": sims,
                "optimally_performed": sum(x["optimally_performed"] for x in group),
                "at_ceiling": int(at_ceiling),
                "mean_fraction_of_optimum": float(
                    np.mean([x["greedy_mean_return"] / x["optimal_return"] for x in group])
                ),
                "ceiling_below_optimum": sum(
                    x["ceiling_return"] < x["optimal_return"] for x in group
                ),
            }
        )
    return rows


def generated_markdown(results: dict) -> str:
    """``results.md`` of the generated suite: the summary per vision, then every map."""
    import warehouse

    count = len({x["map"] for x in results["experiments"]})
    lines = _heading(results, f"Generated maps: {count} single-robot maps nobody tuned for")
    lines += [
        "| vision | maps | optimally performed | at the gamma ceiling | mean greedy return / "
        "optimum | maps with ceiling < optimum |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for r in generated_summary(results):
        share = r["optimally_performed"] / r["simulations"]
        lines.append(
            f"| {'3x3' if r['vision'] else 'none'} | {r['maps']} | "
            f"{r['optimally_performed']} of {r['simulations']} ({share:.0%}) | "
            f"{r['at_ceiling']} of {r['simulations']} | {r['mean_fraction_of_optimum']:.3f} | "
            f"{r['ceiling_below_optimum']} |"
        )
    lines += [
        "",
        "| # | map | size | pieces | vision | optimally performed | greedy mean return "
        "(optimum, gamma ceiling) | greedy / optimum | final mean return | s / simulation |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for x in results["experiments"]:
        layout = warehouse.load_map(x["map"])
        lines.append(
            f"| {x['id']} | {x['map']} | {layout.height}x{layout.width} | {layout.n_pieces} | "
            f"{'3x3' if x['vision'] else 'none'} | {x['optimally_performed']} of "
            f"{x['simulations']} | {x['greedy_mean_return']:.1f} ({x['optimal_return']:g}, "
            f"{x['ceiling_return']:g}) | {x['greedy_mean_return'] / x['optimal_return']:.3f} | "
            f"{x['final_mean_return']:.1f} | {x['mean_time_per_simulation_s']:.1f} |"
        )
    lines += ["", "Greedy Table 3.1 result of each simulation:", ""]
    lines += _grades(results, lambda x: f"vision {x['vision']}")
    lines += [
        "",
        "Each map is loadable by its name (`warehouse show MAP`, `warehouse solve MAP`): the "
        "name holds the generator's arguments, and its seed also drew the size and piece "
        "count. Greedy / optimum is the greedy return over the exact optimum, averaged over "
        "the simulations (negative where the robot never reached the goal); the summary's "
        "mean weights every map alike.",
        "",
        "![mean return per episode over the optimum](figure_returns.png)",
        "",
        "![exploration rate](figure_epsilon.png)",
        "",
    ]
    return "\n".join(lines)


def fleet_markdown(results: dict) -> str:
    """``results.md`` of the fleets suite: every learner on every fleet map against the team
    optimum (docs/FLEETS.md explains the columns)."""
    learners = ", ".join(dict.fromkeys(x["agent"] for x in results["experiments"]))
    lines = _heading(results, f"Fleets: the bundled fleet maps x {learners}")
    default_gamma = results.get("settings", {}).get("agent", {}).get("gamma", 0.95)
    lines += [
        "| # | map | robots | learner | optimally performed | at the gamma ceiling | greedy "
        "mean team return (team optimum, gamma ceiling) | greedy mean makespan (optimum) | "
        "final mean return | robot blocks per episode, last 50 / greedy | s / simulation |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for x in results["experiments"]:
        gamma = x.get("gamma", default_gamma)  # each row's learner's (results before: one)
        best = f"{x['optimal_return']:g}"
        if not x["optimum_exact"]:  # a plan and a proven bound (docs/RULES.md section 6.4)
            bound = x.get("optimal_bound")
            best = f"at most {bound:g}, a plan of {best}" if bound is not None else f"{best}, bound"
        ceiling = _ceiling_return(x, gamma)
        returns = x.get("greedy_returns")  # absent from results written before 0.2
        at = "-"
        if ceiling is not None and returns is not None:
            at = f"{sum(r >= ceiling - 1e-9 for r in returns)} of {x['simulations']}"
        lines.append(
            f"| {x['id']} | {x['map']} | {x['robots']} | {x['agent']} | "
            f"{x['optimally_performed']} of {x['simulations']} | {at} | "
            f"{x['greedy_mean_return']:.1f} ({best}, "
            f"{_ceiling_cell(x, gamma)}) | "
            f"{x['greedy_mean_makespan']:.1f} ({x['optimal_makespan']}) | "
            f"{x['final_mean_return']:.1f} | {x['final_robot_blocks_per_episode']:.1f} / "
            f"{x['greedy_mean_robot_blocks']:.1f} | {x['mean_time_per_simulation_s']:.1f} |"
        )
    lines += ["", "Greedy fleet Table 3.1 result of each simulation:", ""]
    lines += _grades(results, lambda x: x["agent"])
    lines += [
        "",
        "The greedy episode is one episode of every robot's argmax "
        f"{_policy_weights(results)}; makespan is its steps until the last robot left. Robot "
        "blocks count the "
        "moves refused because of another robot, summed over the robots. The gamma ceiling is "
        "the team return of the joint plan exactly optimal for the discounted team return at "
        "the row's learner's gamma (`warehouse solve MAP --gamma G`; the actor-critics train "
        "with their own); at the ceiling counts the simulations whose greedy team return "
        "reaches it.",
        "",
        "![mean team return per episode](figure_returns.png)",
        "",
        "![exploration rate](figure_epsilon.png)",
        "",
    ]
    return "\n".join(lines)


def _policy_weights(results: dict) -> str:
    """Which weights a simulation's greedy episode plays (``greedy_every`` in its settings)."""
    every = results.get("settings", {}).get("agent", {}).get("greedy_every", 0)
    if not every:
        return "after the last training episode"
    actor_critics = any(x["agent"] in ("ippo", "mappo") for x in results["experiments"])
    return (
        f"with the better of the final weights and the best of those played greedily every "
        f"{every} episodes (`greedy_every`; training unchanged; `selected_after_episode` in a "
        f"simulation's file names a kept one)"
        + ("; the actor-critics' rows play their final weights" if actor_critics else "")
    )


def _label(x: dict) -> str:
    if x.get("robots", 1) > 1:
        return f"exp {x['id']}: {x['agent']}"
    return f"exp {x['id']}: {'3x3 vision' if x['vision'] else 'no vision'}"


def plot_figures(results: dict, options: ReproduceOptions, out: Path) -> None:
    """``figure_returns.png`` (Figs. 5.2-5.3: mean return per episode with standard-error bands,
    one panel per map, vision and none) and ``figure_epsilon.png`` (Fig. 5.1)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    if results.get("suite") == "generated":
        _plot_generated(results, out, plt)
        return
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
            label = _label(x)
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
    # the learners that explore by epsilon (the actor-critics' is 0 throughout, and their
    # rows may run longer: the larger fleets' 2,000 episodes would squash the others')
    explorers = [x for x in results["experiments"] if x["agent"] not in PPO_AGENTS]
    for x in explorers or results["experiments"]:
        eps = x["mean_epsilon_per_episode"]
        ax.plot(np.arange(1, len(eps) + 1), eps, linewidth=1.2, label=_label(x))
    ax.set_xlabel("episode")
    ax.set_ylabel("exploration rate (mean over simulations)")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=8, ncol=2)
    figure.tight_layout()
    figure.savefig(out / "figure_epsilon.png", dpi=100)
    plt.close(figure)


def _plot_generated(results: dict, out: Path, plt) -> None:
    """The generated suite's figures: the mean over maps of return / optimum per episode,
    and the mean exploration rate, one line per vision."""
    groups = {}
    for x in results["experiments"]:
        groups.setdefault(x["vision"], []).append(x)
    for name, key, ylabel in (
        ("figure_returns.png", "mean_return_per_episode", "mean return / optimum"),
        ("figure_epsilon.png", "mean_epsilon_per_episode", "exploration rate (mean)"),
    ):
        figure, ax = plt.subplots(figsize=(7, 4))
        for vision, group in sorted(groups.items(), reverse=True):
            scale = [x["optimal_return"] if key.startswith("mean_return") else 1 for x in group]
            curve = np.mean([np.array(x[key]) / s for x, s in zip(group, scale)], axis=0)
            label = f"{'3x3 vision' if vision else 'no vision'} ({len(group)} maps)"
            ax.plot(np.arange(1, len(curve) + 1), curve, linewidth=1.2, label=label)
        if key.startswith("mean_return"):
            ax.axhline(1, color="k", linestyle=":", linewidth=1, label="optimum")
            ax.set_ylim(-1, 1.1)
        else:
            ax.set_ylim(0, 1.05)
        ax.set_xlabel("episode")
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8, loc="lower right")
        figure.tight_layout()
        figure.savefig(out / name, dpi=100)
        plt.close(figure)
