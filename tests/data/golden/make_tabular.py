"""Write ``tabular_cc4a9e7.json`` (run once, at commit cc4a9e7).

Commit cc4a9e7 is the last one whose Q-table stepped one world, an episode at a time; since
then it steps E worlds (``envs``), and at E = 1 it must give the same runs. This script records
two short runs, one per ``tabular_init``: ``metrics.csv`` without its wall times, and a
SHA-256 of the final ``q_table`` and ``tried`` arrays (float64 and bool bytes, in that order).

Usage (from the repository root, at that commit):
``python tests/data/golden/make_tabular.py > tests/data/golden/tabular_cc4a9e7.json``.
"""

from __future__ import annotations

import csv
import hashlib
import json
import tempfile
from pathlib import Path

import torch

from trainers import TrainConfig, train

RUNS = {
    "complex_4_optimistic": dict(agent="tabular", map="complex_4", episodes=40, seed=1),
    "simple_3_zero": dict(
        agent="tabular", map="simple_3", episodes=120, seed=2, tabular_init="zero",
        buffer_size=400, eps_decay=0.97, tabular_lr=0.5,
    ),
}  # fmt: skip


def record(settings: dict) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        train(TrainConfig(**settings, quiet=True, plot=False, out=tmp))
        rows = list(csv.DictReader((Path(tmp) / "metrics.csv").open()))
        for row in rows:
            row.pop("wall_s")
        data = torch.load(Path(tmp) / "checkpoint.pt", weights_only=False)
        table = data["q_table"].numpy().tobytes() + data["tried"].numpy().tobytes()
    digest = hashlib.sha256(table).hexdigest()
    return {"settings": settings, "metrics": rows, "table_sha256": digest}


if __name__ == "__main__":
    runs = {name: record(settings) for name, settings in RUNS.items()}
    print(json.dumps({"made_by": "tests/data/golden/make_tabular.py at cc4a9e7", "runs": runs},
                     indent=1))  # fmt: skip
