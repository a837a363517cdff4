"""The Ray driver of ``warehouse sweep``, run in a fresh interpreter:
``python -m trainers.experiments.ray_driver SWEEP_DIR [--address A] [--cpus N]``.

Ray reads its settings when it is imported, so the driver gets an interpreter of its own; it
runs the unfinished trials of ``SWEEP_DIR/grid.json`` as Ray tasks (one CPU each) and prints
one line per finished trial.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from ..config import TrainConfig
from ..runs.files import write_json
from .ray_cluster import NO_CLUSTER, connect, disconnect, driver_main
from .sweep import Grid, read_status


def run_trial(config: dict) -> dict:
    """One trial, in a Ray worker: train, or resume an interrupted run; never raises."""
    import torch

    from ..training import resume, train

    torch.set_num_threads(1)
    start = time.perf_counter()
    run_dir = Path(config["out"])
    try:
        if (run_dir / "config.json").exists():
            result = resume(run_dir)
        else:
            result = train(TrainConfig(**config))
        return {
            "status": "finished",
            "summary": result.summary,
            "wall_s": time.perf_counter() - start,
        }
    except Exception as error:  # a failed trial must not stop the sweep
        return {
            "status": "failed",
            "error": f"{type(error).__name__}: {error}",
            "wall_s": time.perf_counter() - start,
        }


def drive(out: Path, address: str | None, cpus: int | None) -> int:
    """The Ray driver: run the unfinished trials of ``out/grid.json`` as Ray tasks; prints one
    line per finished trial with the count done and an ETA. Returns the exit status."""
    import ray

    data = json.loads((out / "grid.json").read_text())
    grid = Grid(data["fixed"], data["grid"], data["seeds"])
    todo = [t for t in grid.trials(out) if not (Path(t.config["out"]) / "summary.json").exists()]
    status_file = out / "status.json"
    status = read_status(out)
    if not connect(out, address, cpus):
        return NO_CLUSTER
    start, done, total = time.perf_counter(), 0, len(todo)
    try:
        task = ray.remote(num_cpus=1)(run_trial)
        pending = {task.remote(t.config): t for t in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            trial = pending.pop(ready[0])
            outcome = ray.get(ready[0])
            status[trial.name] = {k: v for k, v in outcome.items() if k != "summary"}
            write_json(status_file, status)
            done += 1
            elapsed = time.perf_counter() - start
            eta = elapsed / done * (total - done)
            count = f"[{done}/{total}, {elapsed:.0f} s elapsed, ETA {eta:.0f} s]"
            if outcome["status"] == "failed":
                print(f"{count} {trial.name} failed: {outcome['error']}", flush=True)
            else:
                greedy = outcome["summary"]["greedy"]
                print(
                    f"{count} {trial.name} finished in {outcome['wall_s']:.1f} s, greedy "
                    f"episode {greedy['result']} (return {greedy['return']:g})",
                    flush=True,
                )
    except KeyboardInterrupt:
        return 130  # the caller says "interrupted"; finished trials are kept
    finally:
        disconnect()
    return 0


if __name__ == "__main__":
    driver_main(drive)
