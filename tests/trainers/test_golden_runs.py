"""Whole runs stay bit-identical to the ones made before the stepper protocol.

``tests/data/golden/runs_ecc7e3a.json`` holds ``metrics.csv`` (without wall times) and a
SHA-256 of the final network weights of four short runs made by ``warehouse train`` at commit
ecc7e3a, the last one before the world's paths were put under one stepper protocol: one robot
and a fleet, each through the PettingZoo engine and the batched engine (QMIX for the fleet).
The same settings must give the same episodes and the same weights, bit for bit.
"""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import pytest
import torch

from trainers import TrainConfig, train

GOLDEN = json.loads(
    (Path(__file__).resolve().parents[1] / "data" / "golden" / "runs_ecc7e3a.json").read_text()
)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(GOLDEN["runs"]))
def test_a_run_matches_the_run_before_the_stepper_protocol(name, tmp_path):
    golden = GOLDEN["runs"][name]
    out = tmp_path / name
    train(TrainConfig(**golden["settings"], quiet=True, out=str(out)))
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    for row in rows:
        row.pop("wall_s")
    assert rows == golden["metrics"]
    net = torch.load(out / "checkpoint.pt", weights_only=False)["network"]
    weights = b"".join(net[k].detach().contiguous().numpy().tobytes() for k in sorted(net))
    assert hashlib.sha256(weights).hexdigest() == golden["weights_sha256"]
