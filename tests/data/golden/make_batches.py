"""Write ``batches_06da1d0.json`` and the ``old_runs/`` checkpoints (run once, at commit 06da1d0).

Commit 06da1d0 is the last one whose trainers stored a one-robot run's transitions in the flat
layout (before the batched env emitted the grouped robot layout for every robot count); its runs
are bit-identical to ecc7e3a's (``runs_ecc7e3a.json``). This script records, at that commit:

- ``batches``: whole batches of the batched engine (``train_simulations``) with several
  simulations, one robot on three maps and a fleet: every simulation's episodes and a SHA-256 of
  its final weights;
- ``old_runs/<engine>``: a 10-episode run of ``simple_1`` per engine, its folder as written
  (checkpoint included), so that the tests can extend it to 20 episodes with the current code and
  compare with the 20-episode golden run (old checkpoints keep resuming exactly).

Usage (from the repository root, at that commit): ``python tests/data/golden/make_batches.py``.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
from dataclasses import asdict
from pathlib import Path

import torch

from trainers import TrainConfig, train
from trainers.engines.batched import SimulationSpec, train_simulations
from trainers.worlds import WorldSpec

HERE = Path(__file__).resolve().parent
SETTINGS = {"episodes": 20, "max_steps": 60, "buffer_size": 200, "batch_size": 20}


def weights_sha256(state: dict[str, torch.Tensor]) -> str:
    """SHA-256 of a state dict's tensors, in key order."""
    data = b"".join(state[k].detach().contiguous().numpy().tobytes() for k in sorted(state))
    return hashlib.sha256(data).hexdigest()


BATCHES = {
    "one_robot_three_maps": {
        "specs": [("simple_1", 3), ("simple_3", 4), ("complex_2", 5)],
        "settings": SETTINGS,
    },
    "fleet_corridor_dqn_two_seeds": {
        "specs": [("fleet_corridor", 3), ("fleet_corridor", 4)],
        "settings": SETTINGS,
    },
}


def specs_of(batch: dict) -> list[SimulationSpec]:
    max_steps = batch["settings"]["max_steps"]
    return [SimulationSpec(WorldSpec(m, max_steps=max_steps), seed) for m, seed in batch["specs"]]


def main() -> None:
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    out = {"commit": commit, "batches": {}}
    for name, batch in BATCHES.items():
        results = train_simulations(
            specs_of(batch), TrainConfig(**batch["settings"]), leave_finished=False
        )
        out["batches"][name] = {
            **batch,
            "results": [
                {
                    "rows": [asdict(r) for r in result.rows],
                    "weights_sha256": weights_sha256(result.network),
                }
                for result in results
            ],
        }
    (HERE / f"batches_{commit}.json").write_text(json.dumps(out, indent=1) + "\n")
    for engine in ("pettingzoo", "batched"):
        folder = HERE / "old_runs" / engine
        shutil.rmtree(folder, ignore_errors=True)
        settings = {**SETTINGS, "episodes": 10, "seed": 3, "map": "simple_1"}
        train(TrainConfig(**settings, engine=engine, quiet=True, out=str(folder)))
        for extra in ("learning_curve.png",):
            (folder / extra).unlink(missing_ok=True)


if __name__ == "__main__":
    main()
