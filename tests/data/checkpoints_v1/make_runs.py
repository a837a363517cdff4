"""Write ``runs_f66acf0.json`` and ``runs/<name>/``: one short run of every engine kind whose
checkpoint is in layout version 1 (run once, at commit f66acf0, the last commit that wrote it).

For each run: the folder of a 6-episode run as ``warehouse train`` wrote it (its version-1
checkpoint included), and the ``metrics.csv`` (less wall times) and SHA-256 of the final
policy (the network's tensors, or the Q-table) of the same run made uninterrupted to 12
episodes. ``tests/trainers/test_checkpoint_layout.py`` extends each old folder to 12 episodes
with the current code and compares, so every version-1 checkpoint keeps loading, resuming and
reproducing bit-identically after its upgrade (``trainers/runs/checkpoint.py``).

The ``pettingzoo`` and ``batched`` kinds have older version-1 checkpoints already
(``tests/data/golden/old_runs``, commit 06da1d0, before ``kind``); here are the other three,
and a many-maps fleet and an actor-critic over batched worlds.

Usage (from the repository root, at that commit): ``python tests/data/checkpoints_v1/make_runs.py``.
"""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
import subprocess
from pathlib import Path

import torch

from trainers import TrainConfig, train

HERE = Path(__file__).resolve().parent
SHORT, LONG = 6, 12
SMALL = {"max_steps": 40, "quiet": True}
MEMORY = {"buffer_size": 120, "batch_size": 16}
RUNS = {
    "many_maps_dqn_layouts": dict(
        agent="dqn", layouts="generated:4x4:p1:w0", observation="agnostic",
        observation_max="4x4:p1", update_every=4, envs=2, **SMALL, **MEMORY,
    ),
    "many_maps_qmix_fleet": dict(agent="qmix", map="fleet_corridor", envs=2, **SMALL, **MEMORY),
    "ppo_pettingzoo": dict(agent="ippo", map="simple_1", frames_per_batch=40, **SMALL),
    "ppo_batched_mappo": dict(
        agent="mappo", map="fleet_corridor", envs=2, frames_per_batch=40, **SMALL
    ),
    "tabular": dict(agent="tabular", map="simple_1", **SMALL, buffer_size=120),
}  # fmt: skip


def policy_sha256(run: Path) -> str:
    """SHA-256 of a run's final policy: its network's tensors in key order, or its Q-table."""
    data = torch.load(run / "checkpoint.pt", weights_only=True)
    state = data["network"] if "network" in data else {"q_table": data["q_table"]}
    raw = b"".join(state[k].detach().contiguous().numpy().tobytes() for k in sorted(state))
    return hashlib.sha256(raw).hexdigest()


def metrics(run: Path) -> list[dict[str, str]]:
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    for row in rows:
        row.pop("wall_s")
    return rows


def main() -> None:
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    out = {"commit": commit, "short": SHORT, "long": LONG, "runs": {}}
    scratch = HERE / "scratch"
    for name, settings in RUNS.items():
        folder = HERE / "runs" / name
        shutil.rmtree(folder, ignore_errors=True)
        train(TrainConfig(**settings, episodes=SHORT, seed=3, out=str(folder)))
        (folder / "learning_curve.png").unlink(missing_ok=True)
        shutil.rmtree(scratch, ignore_errors=True)
        train(TrainConfig(**settings, episodes=LONG, seed=3, out=str(scratch)))
        out["runs"][name] = {
            "settings": settings,
            "metrics": metrics(scratch),
            "policy_sha256": policy_sha256(scratch),
        }
    shutil.rmtree(scratch, ignore_errors=True)
    (HERE / f"runs_{commit}.json").write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
