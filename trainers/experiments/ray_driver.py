"""The Ray driver of ``warehouse sweep``, run in a fresh interpreter:
``python -m trainers.experiments.ray_driver SWEEP_DIR [--address A] [--cpus N]``.

Ray reads its settings when it is imported, so the driver gets an interpreter of its own; it
runs the unfinished trials of ``SWEEP_DIR/grid.json`` as Ray tasks (one CPU each) and prints
one line per finished trial.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from ..config import TrainConfig
from ..runs.files import write_json
from .sweep import Grid, ray_temp_dir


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
    except Exception as error:  # noqa: BLE001 - a failed trial must not stop the sweep
        return {
            "status": "failed",
            "error": f"{type(error).__name__}: {error}",
            "wall_s": time.perf_counter() - start,
        }


def drive(out: Path, address: str | None, cpus: int | None) -> None:
    """The Ray driver: run the unfinished trials of ``out/grid.json`` as Ray tasks."""
    import ray

    data = json.loads((out / "grid.json").read_text())
    grid = Grid(data["fixed"], data["grid"], data["seeds"])
    todo = [t for t in grid.trials(out) if not (Path(t.config["out"]) / "summary.json").exists()]
    status_file = out / "status.json"
    status = json.loads(status_file.read_text()) if status_file.exists() else {}
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(
            num_cpus=cpus or os.cpu_count(),
            include_dashboard=False,
            _node_ip_address="127.0.0.1",
            _temp_dir=ray_temp_dir(out),
            log_to_driver=False,
            configure_logging=False,
        )
    try:
        task = ray.remote(num_cpus=1)(run_trial)
        pending = {task.remote(t.config): t for t in todo}
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            trial = pending.pop(ready[0])
            outcome = ray.get(ready[0])
            status[trial.name] = {k: v for k, v in outcome.items() if k != "summary"}
            write_json(status_file, status)
            if outcome["status"] == "failed":
                print(f"{trial.name} failed: {outcome['error']}", flush=True)
            else:
                greedy = outcome["summary"]["greedy"]
                print(
                    f"{trial.name} finished in {outcome['wall_s']:.1f} s, greedy episode "
                    f"{greedy['result']} (return {greedy['return']:g})",
                    flush=True,
                )
    finally:
        ray.shutdown()


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="The Ray driver of warehouse sweep (internal).")
    parser.add_argument("out")
    parser.add_argument("--address")
    parser.add_argument("--cpus", type=int)
    options = parser.parse_args()
    drive(Path(options.out), options.address, options.cpus)
