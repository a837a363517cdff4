"""Random-action steps per second of the world, beside MiniGrid in the same run.

    python benchmarks/bench_env.py [--steps N] [--repeat R]

Prints the machine and a table; each figure is the best of ``R`` timed runs (default 3). Rows:

* ``warehouse MAP`` with 1 robot: the PettingZoo env on its default backend (compiled tables);
  with 2 and 4 robots: the PettingZoo env on its default backend, the fleet lookups of
  ``warehouse/fleet_tables.py``.
* ``... backend rules``: the PettingZoo env forced onto :func:`warehouse.rules.step`.
* ``rware-tiny-2ag-v2`` / ``rware-tiny-4ag-v2``, and ``rware-small-`` / ``rware-medium-`` with 6
  and 8 agents: RWARE (``pip install rware``), random actions through its Gymnasium env
  without the checker, as many agents as the fleet rows; fleet rows show ``x RWARE`` against
  the RWARE row with as many agents (tiny for 2 and 4, small for 6 and 8).
* ``rules.step MAP, B worlds``: :func:`warehouse.rules.step` called directly on a batch of B
  worlds; steps/s counts world-steps (B per call).

A second table (``--vector`` prints only it): ``warehouse.vector_env`` with 1,024 worlds on
one core, random actions, observations and Gymnasium's autoreset, beside
``gymnasium.vector.SyncVectorEnv`` over 1,024 ``PieceCollectEnv`` with the same arguments, and
the ratio. ``new layout`` rows draw every episode's layout from a seeded pool of 1,024
generated levels (``generated:5-7x5-7:p1-3:w0.2:n1024``), made once when the env is built and
not timed; the resets and the draws are timed. The ``every level`` row reads the spec without
``:n``: every reset generates a new level (both sides), which the vector env plays in the
world's slot of a ``LayoutSlots``. Targets: at least 1 M steps/s and at least 50x
SyncVectorEnv.

The targets (docs/PERFORMANCE.md): at least 20 times MiniGrid's ``MiniGrid-Empty-5x5-v0`` rate
for one robot on ``complex_4`` with vision; at least 20 times RWARE's rate with 2 and 4 robots.
Every figure is the steady rate of a process that has stepped the map before (the fleet
lookups are memoised on first use; the first run of a row warms them and is kept only if it
is the fastest).
"""

from __future__ import annotations

import argparse
import os
import platform
import time
from collections.abc import Callable

import numpy as np

import warehouse
from warehouse import rules


def machine() -> str:
    """CPU, cores and versions, as one line."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as handle:
            cpu = next(line.split(":", 1)[1].strip() for line in handle if "model name" in line)
    except (OSError, StopIteration):
        pass
    return (
        f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"numpy {np.__version__}, warehouse {warehouse.__version__}"
    )


def best_rate(repeat: int, run: Callable[..., float], *args: object) -> float:
    """The highest rate of ``repeat`` calls ``run(*args)``: the least disturbed run."""
    return max(run(*args) for _ in range(repeat))


def warehouse_rate(map_name: str, n_robots: int, steps: int, backend: str = "auto") -> float:
    env = warehouse.parallel_env(map=map_name, n_robots=n_robots, vision=3, backend=backend)
    names = env.possible_agents
    actions = np.random.default_rng(0).integers(0, 4, size=(steps, n_robots)).tolist()
    env.reset(seed=0)
    start = time.perf_counter()
    if n_robots == 1:
        for (a,) in actions:
            env.step({"robot_0": a})
            if not env.agents:
                env.reset()
    else:
        for row in actions:
            live = env.agents
            env.step({name: row[i] for i, name in enumerate(names) if name in live})
            if not env.agents:
                env.reset()
    return steps / (time.perf_counter() - start)


def batched_rules_rate(map_name: str, n_robots: int, batch: int, calls: int) -> float:
    """World-steps per second of ``rules.step`` on ``batch`` worlds (no observations)."""
    layout = warehouse.load_map(map_name).with_robots(n_robots)
    actions = np.random.default_rng(0).integers(0, 4, size=(calls, batch, n_robots))
    start_state = rules.initial_state(layout, batch)
    state = start_state
    start = time.perf_counter()
    for a in actions:
        state, _ = rules.step(layout, state, a, max_steps=100)
        if not state.active.any():
            state = start_state
    return calls * batch / (time.perf_counter() - start)


VECTOR_ROWS = (
    ("fixed map complex_4, thesis obs", dict(map="complex_4")),
    ("new layout, thesis obs", dict(layouts="generated:5-7x5-7:p1-3:w0.2:n1024")),
    (
        "new layout, agnostic obs (7x7:p3)",
        dict(
            layouts="generated:5-7x5-7:p1-3:w0.2:n1024",
            observation="agnostic",
            observation_max=(7, 7, 3),
        ),
    ),
    (
        "every level, agnostic obs (7x7:p3)",
        dict(
            layouts="generated:5-7x5-7:p1-3:w0.2",
            observation="agnostic",
            observation_max=(7, 7, 3),
        ),
    ),
)


def vector_rate(kwargs: dict, envs: int, calls: int) -> float:
    """World-steps per second of ``warehouse.vector_env`` (autoreset included)."""
    return _timed_steps(warehouse.vector_env(envs, **kwargs), envs, calls)


def sync_rate(kwargs: dict, envs: int, calls: int) -> float:
    """World-steps per second of ``SyncVectorEnv`` over ``PieceCollectEnv``."""
    import gymnasium

    vec = gymnasium.vector.SyncVectorEnv(
        [lambda: warehouse.PieceCollectEnv(**kwargs) for _ in range(envs)]
    )
    return _timed_steps(vec, envs, calls)


def _timed_steps(vec, envs: int, calls: int) -> float:
    actions = np.random.default_rng(0).integers(0, 4, size=(calls, envs))
    vec.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        vec.step(a)
    return calls * envs / (time.perf_counter() - start)


def vector_table(repeat: int, envs: int = 1024) -> None:
    print(f"{'vector env, ' + str(envs) + ' worlds':40} {'steps/s':>12} {'Sync steps/s':>13} "
          f"{'x Sync':>8}")  # fmt: skip
    for name, kwargs in VECTOR_ROWS:
        ours = best_rate(repeat, vector_rate, kwargs, envs, 300)
        theirs = best_rate(max(repeat - 1, 1), sync_rate, kwargs, envs, 10)
        print(f"{name:40} {ours:>12,.0f} {theirs:>13,.0f} {ours / theirs:>7.0f}x")


def minigrid_rate(steps: int) -> float | None:
    try:
        import gymnasium
        import minigrid  # noqa: F401  (registers the envs)
    except ImportError:
        return None
    env = gymnasium.make("MiniGrid-Empty-5x5-v0")
    actions = np.random.default_rng(0).integers(0, 3, size=steps).tolist()
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def rware_rate(n_agents: int, steps: int, size: str = "tiny") -> float | None:
    """Random-action steps per second of ``rware-{size}-{n}ag-v2``; None without rware."""
    try:
        import gymnasium
        import rware  # noqa: F401  (registers the envs)
    except ImportError:
        return None
    env = gymnasium.make(f"rware-{size}-{n_agents}ag-v2", disable_env_checker=True).unwrapped
    actions = np.random.default_rng(0).integers(0, 5, size=(steps, n_agents)).tolist()
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200_000, help="steps per single-robot row")
    parser.add_argument("--repeat", type=int, default=3, help="timed runs per row, best kept")
    parser.add_argument("--vector", action="store_true", help="only the vector-env table")
    args = parser.parse_args()
    print(f"machine: {machine()}")
    if args.vector:
        vector_table(args.repeat)
        return
    few = max(args.steps // 10, 1000)  # the rules path is slower: fewer steps per row
    mini = minigrid_rate(few)  # None without minigrid
    if mini is not None and args.repeat > 1:
        mini = max(mini, best_rate(args.repeat - 1, minigrid_rate, few))
    sizes = {2: ("tiny",), 4: ("tiny",), 6: ("small", "medium"), 8: ("small", "medium")}
    rware_rows = {(n, s): rware_rate(n, few, s) for n, group in sizes.items() for s in group}
    if args.repeat > 1 and None not in rware_rows.values():
        rware_rows = {
            (n, s): max(rate, best_rate(args.repeat - 1, rware_rate, n, few, s))
            for (n, s), rate in rware_rows.items()
        }
    rware = {n: rware_rows[(n, group[0])] for n, group in sizes.items()}  # the x RWARE column
    rows = []
    fleet_steps = args.steps // 2
    for map_name, size in (("simple_3", "5x5"), ("complex_4", "7x7")):
        label = f"warehouse {map_name} ({size})"
        for n in (1, 2, 4):
            steps = args.steps if n == 1 else fleet_steps
            rows.append((label, n, best_rate(args.repeat, warehouse_rate, map_name, n, steps)))
        for n in (1, 2):
            rate = best_rate(args.repeat, warehouse_rate, map_name, n, few, "rules")
            rows.append((f"{label} backend rules", n, rate))
    for map_name in ("fleet_corridor", "fleet_split", "fleet_3", "fleet_4", "fleet_6", "fleet_8"):
        layout = warehouse.load_map(map_name)
        label = f"warehouse {map_name} ({layout.height}x{layout.width})"
        n = layout.n_robots
        rows.append((label, n, best_rate(args.repeat, warehouse_rate, map_name, n, fleet_steps)))
    for batch in (1, 1024):
        calls = few if batch == 1 else max(few // 100, 10)
        for n in (1, 2, 4):
            rate = best_rate(args.repeat, batched_rules_rate, "complex_4", n, batch, calls)
            worlds = f"{batch} world" + ("s" if batch > 1 else "")
            rows.append((f"rules.step complex_4, {worlds}", n, rate))
    if mini is not None:
        rows.append(("MiniGrid-Empty-5x5-v0", 1, mini))
    for (n, size), rate in rware_rows.items():
        if rate is not None:
            rows.append((f"rware-{size}-{n}ag-v2", n, rate))
    print(f"{'env':40} {'robots':>6} {'steps/s':>12} {'x MiniGrid':>11} {'x RWARE':>9}")
    for name, n, rate in rows:
        ratio = f"{rate / mini:10.1f}x" if mini else "       n/a"
        other = rware.get(n)
        versus = f"{rate / other:8.1f}x" if other else "      n/a"
        print(f"{name:40} {n:>6} {rate:>12,.0f} {ratio} {versus}")
    print()
    vector_table(args.repeat)


if __name__ == "__main__":
    main()
