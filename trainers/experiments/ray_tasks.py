"""The Ray driver of ``warehouse reproduce --address``, run in a fresh interpreter:
``python -m trainers.experiments.ray_tasks OUT --address A``.

It reads the tasks of ``OUT/ray-tasks.json`` (written by
:func:`~trainers.experiments.ray_cluster.run_tasks`): each ``{"function": "module:name",
"args": [...]}``, a function of the suites that runs one piece of work (a batch of
simulations, a run) exactly as a process of the local pool does. It runs each as a Ray
task (one CPU) and prints one JSON line per finished task: the function's result, a dict.
"""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

from .ray_cluster import NO_CLUSTER, TASKS_FILE, connect, disconnect, driver_main


def run_task(function: str, args: list) -> dict:
    """``function(*args)`` in a Ray worker, on one compute thread."""
    import torch

    torch.set_num_threads(1)
    module, name = function.split(":")
    return getattr(importlib.import_module(module), name)(*args)


def drive(out: Path, address: str | None, cpus: int | None) -> int:
    """Run every task of ``out``'s task file on the cluster; returns the exit status (1 when
    a task failed: its error is the last line on stderr)."""
    import ray

    tasks = json.loads((out / TASKS_FILE).read_text())
    if not connect(out, address, cpus):
        return NO_CLUSTER
    try:
        remote = ray.remote(num_cpus=1)(run_task)
        pending = [remote.remote(t["function"], t["args"]) for t in tasks]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            try:
                result = ray.get(ready[0])
            except ray.exceptions.RayTaskError as error:
                cause = error.cause if error.cause is not None else error
                print(f"a task failed: {type(cause).__name__}: {cause}", file=sys.stderr)
                return 1
            print(json.dumps(result), flush=True)
    except KeyboardInterrupt:
        return 130  # the caller says "interrupted"; what finished is kept
    finally:
        disconnect()
    return 0


if __name__ == "__main__":
    driver_main(drive)
