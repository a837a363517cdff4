"""Wall time of a small reproduction on a pool of two workers, from a fresh interpreter:
what starting the pool costs one command (its workers import torch and TorchRL).

    python benchmarks/bench_pool_start.py [--runs 3] [--checkout DIR]

Runs ``warehouse reproduce --experiments 1,2 --seeds 2 --episodes 5 --jobs 2`` ``--runs``
times into a temporary folder, with the package of ``--checkout`` (default: this one, through
``PYTHONPATH``), and prints the machine and a table of seconds per run.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMMAND = ["reproduce", "--experiments", "1,2", "--seeds", "2", "--episodes", "5", "--jobs", "2"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--checkout", default=str(Path(__file__).resolve().parents[1]))
    args = parser.parse_args()
    from trainers.runs.provenance import machine

    m = machine()
    checkout = Path(args.checkout).resolve()
    env = {**os.environ, "PYTHONPATH": str(checkout), "OMP_NUM_THREADS": "1"}
    print(f"machine: {m['cpu']}, {m['cores']} cores; checkout {checkout}")
    print(f"command: warehouse {' '.join(COMMAND)}")
    print("| run | s |\n| --- | --- |")
    for run in range(1, args.runs + 1):
        with tempfile.TemporaryDirectory() as folder:
            start = time.perf_counter()
            subprocess.run(
                [sys.executable, "-m", "warehouse", *COMMAND, "--out", f"{folder}/r"],
                cwd=checkout, env=env, check=True, capture_output=True,
            )  # fmt: skip
            print(f"| {run} | {time.perf_counter() - start:.2f} |")


if __name__ == "__main__":
    main()
