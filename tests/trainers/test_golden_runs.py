"""Whole runs stay bit-identical to the ones made before the stepper protocol.

``tests/data/golden/runs_ecc7e3a.json`` holds ``metrics.csv`` (without wall times) and a
SHA-256 of the final network weights of four short runs made by ``warehouse train`` at commit
ecc7e3a, the last one before the world's paths were put under one stepper protocol: one robot
and a fleet, each through the PettingZoo engine and the batched engine (QMIX for the fleet).
The same settings must give the same episodes and the same weights, bit for bit.

They were recorded with ATen's AVX2 kernels, which ``tests/conftest.py`` selects on every
machine that has them; under its AVX-512 kernels some reductions round differently (a mean
loss moved in its ninth digit after four episodes). Where the AVX2 kernels are not in use (an
ARM machine, or ``ATEN_CPU_CAPABILITY`` set to something else), these tests are skipped and
say why.
"""

from __future__ import annotations

import csv
import hashlib
import json
import shutil
from dataclasses import asdict
from pathlib import Path

import pytest
import torch

from trainers import TrainConfig, resume, train

RECORDED_WITH = "AVX2"
pytestmark = pytest.mark.skipif(
    torch.backends.cpu.get_cpu_capability() != RECORDED_WITH,
    reason=f"the golden runs were recorded with ATen's {RECORDED_WITH} kernels; this process "
    f"uses {torch.backends.cpu.get_cpu_capability()}",
)

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "data" / "golden"
GOLDEN = json.loads((GOLDEN_DIR / "runs_ecc7e3a.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(GOLDEN["runs"]))
def test_a_run_matches_the_run_before_the_stepper_protocol(name, tmp_path):
    golden = GOLDEN["runs"][name]
    out = tmp_path / name
    train(TrainConfig(**golden["settings"], quiet=True, out=str(out)))
    _assert_run_matches(out, golden)


def _assert_run_matches(run: Path, golden: dict) -> None:
    """``run``'s metrics.csv (less the wall times) and final weights are ``golden``'s."""
    rows = list(csv.DictReader((run / "metrics.csv").open()))
    for row in rows:
        row.pop("wall_s")
    assert rows == golden["metrics"]
    net = torch.load(run / "checkpoint.pt", weights_only=False)["network"]
    weights = b"".join(net[k].detach().contiguous().numpy().tobytes() for k in sorted(net))
    assert hashlib.sha256(weights).hexdigest() == golden["weights_sha256"]


BATCHES = json.loads((GOLDEN_DIR / "batches_06da1d0.json").read_text())


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(BATCHES["batches"]))
def test_a_batch_of_simulations_matches_the_batch_before_the_grouped_layout(name):
    """Several simulations in one batch (one robot on three maps; a fleet with two seeds) give
    the episodes and weights they gave with the flat one-robot layout (commit 06da1d0), when
    finished members stay in the batch as they did then."""
    from tests.data.golden.make_batches import specs_of, weights_sha256
    from trainers.engines.batched import train_simulations

    golden = BATCHES["batches"][name]
    results = train_simulations(
        specs_of(golden), TrainConfig(**golden["settings"]), leave_finished=False
    )
    for result, expected in zip(results, golden["results"], strict=True):
        # as JSON text: a NaN mean loss (episodes before the first update) equals itself there
        assert json.dumps([asdict(r) for r in result.rows]) == json.dumps(expected["rows"])
        assert weights_sha256(result.network) == expected["weights_sha256"]


@pytest.mark.slow
@pytest.mark.parametrize("engine", ["pettingzoo", "batched"])
def test_a_checkpoint_of_the_flat_layout_resumes_exactly(engine, tmp_path):
    """A 10-episode run written at 06da1d0 (its checkpoint holds the flat one-robot memory),
    extended to 20 episodes by this code, ends as the uninterrupted 20-episode golden run."""
    run = tmp_path / engine
    shutil.copytree(GOLDEN_DIR / "old_runs" / engine, run)
    resume(run, episodes=20)
    _assert_run_matches(run, GOLDEN["runs"][f"simple_1_engine_{engine}"])
