"""How a reproduction's cost grows with its work: simulations per batch, episodes, robots.

    python benchmarks/bench_cost_growth.py [--sizes 1,10,40,80,160] [--episodes 100,250,500]
        [--robots-episodes 100] [--figure docs/figures/cost_growth.png] [--json FILE]

Three series, each point one ``warehouse reproduce`` (``trainers.experiments.reproduce``)
into a temporary folder, in this process (one batch, no pool: ``jobs = 1``), thesis settings
unless said:

- **simulations per batch**: experiment 1 (simple_1, 3x3 vision, 500 episodes) with S seeds
  trained as one batch of S, for each S of ``--sizes``;
- **episodes**: the same experiment, one batch of 40 simulations, for each of ``--episodes``;
- **robots**: the fleets suite's QMIX rows (the fleets preset, 5x5 vision) on fleet_corridor
  (2 robots), fleet_3 (3) and fleet_4 (4), one batch of 10 simulations of
  ``--robots-episodes`` episodes each.

Prints a table per series (wall time, time per simulation, env steps per simulation), the
machine, and draws the three curves into ``--figure``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from trainers.runs.provenance import machine

ROOT = Path(__file__).resolve().parent.parent
FLEETS = (("fleet_corridor", 2), ("fleet_3", 3), ("fleet_4", 4))


def _point(suite: str, experiment: int, seeds: int, episodes: int, agent) -> dict:
    from trainers.experiments.reproduce import reproduce
    from trainers.experiments.thesis import ReproduceOptions

    with tempfile.TemporaryDirectory() as tmp:
        options = ReproduceOptions(
            [experiment], suite=suite, seeds=seeds, episodes=episodes, out=Path(tmp) / "r",
            agent=agent, jobs=1, simulations_per_batch=seeds,
        )  # fmt: skip
        start = time.perf_counter()
        reproduce(options, progress=lambda line: None)
        wall = time.perf_counter() - start
        sims = [json.loads(p.read_text()) for p in (Path(tmp) / "r/simulations").glob("*.json")]
    steps = sum(s["env_steps"] for s in sims) / len(sims)
    return {"wall_s": wall, "per_simulation_s": wall / seeds, "env_steps": steps}


def _table(title: str, key: str, points: list[dict]) -> None:
    print(f"\n{title}\n")
    print(f"| {key} | wall s | s per simulation | env steps per simulation |")
    print("| --- | --- | --- | --- |")
    for p in points:
        print(
            f"| {p[key]} | {p['wall_s']:.1f} | {p['per_simulation_s']:.2f} | "
            f"{p['env_steps']:,.0f} |"
        )


def _figure(series: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, (key, label, points) in zip(
        axes,
        [
            ("simulations", "simulations per batch", series["sizes"]),
            ("episodes", "episodes per simulation (40 simulations)", series["episodes"]),
            ("robots", "robots (QMIX, 10 simulations)", series["robots"]),
        ],
    ):
        xs = [p[key] for p in points]
        ax.plot(xs, [p["wall_s"] for p in points], "o-", label="wall s")
        ax.plot(xs, [p["per_simulation_s"] for p in points], "s--", label="s per simulation")
        ax.set_xlabel(label)
        ax.set_ylabel("seconds")
        if key == "simulations":
            ax.set_xscale("log")
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Cost of a reproduction against its work (benchmarks/bench_cost_growth.py)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", default="1,10,40,80,160")
    parser.add_argument("--episodes", default="100,250,500")
    parser.add_argument("--robots-episodes", type=int, default=100)
    parser.add_argument("--figure", default=str(ROOT / "docs" / "figures" / "cost_growth.png"))
    parser.add_argument("--json", help="also write the points to this file")
    args = parser.parse_args()
    from trainers import TrainConfig
    from trainers.experiments.thesis import suite
    from trainers.presets import preset_fields

    thesis = TrainConfig()
    sizes = [
        {"simulations": s, **_point("thesis", 1, s, 500, thesis)}
        for s in (int(x) for x in args.sizes.split(","))
    ]
    _table("Experiment 1 (simple_1, 3x3), 500 episodes, one batch", "simulations", sizes)
    episodes = [
        {"episodes": e, **_point("thesis", 1, 40, e, thesis)}
        for e in (int(x) for x in args.episodes.split(","))
    ]
    _table("Experiment 1, one batch of 40 simulations", "episodes", episodes)
    fleets = TrainConfig(**preset_fields("fleets"))
    table = suite("fleets")
    robots = []
    for name, n in FLEETS:
        (experiment,) = [e for e, x in table.items() if x.map == name and x.agent == "qmix"]
        point = _point("fleets", experiment, 10, args.robots_episodes, fleets)
        robots.append({"robots": n, "map": name, **point})
    _table(
        f"Fleets suite, QMIX, fleets preset, 10 simulations x {args.robots_episodes} episodes "
        "(fleet_corridor, fleet_3, fleet_4)",
        "robots",
        robots,
    )
    print(f"\nmachine: {json.dumps(machine())}")
    series = {"sizes": sizes, "episodes": episodes, "robots": robots, "machine": machine()}
    if args.json:
        Path(args.json).write_text(json.dumps(series, indent=1))
    _figure(series, Path(args.figure))
    print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
