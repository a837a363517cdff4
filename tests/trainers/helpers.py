"""Helpers of the trainer tests (test files never import each other)."""

from __future__ import annotations

import csv
from pathlib import Path

#: A run that fills a small memory early and learns for a while: seconds, not minutes. No
#: learning curve is drawn (its 0.1 s was a fifth of such a run); the CLI smoke test draws it.
TINY = dict(
    map="simple_1", episodes=6, buffer_size=300, batch_size=32, max_steps=100, quiet=True,
    plot=False,
)  # fmt: skip


def tiny_flags(plot: bool = False) -> list[str]:
    """:data:`TINY` as ``warehouse train`` flags, without ``--quiet``; ``--no-plot`` unless
    ``plot``."""
    flags = sum(
        ([f"--{k.replace('_', '-')}", str(v)] for k, v in TINY.items() if type(v) is not bool), []
    )
    return flags + ([] if plot else ["--no-plot"])


#: A many-maps run on 4x4 maps with one piece and no walls, a new layout every episode.
FOUR_BY_FOUR = dict(
    layouts="generated:4x4:p1:w0",
    observation="agnostic",
    observation_max="4x4:p1",
    max_steps=30,
    update_every=4,
    activation="relu",
    lr=0.001,
    quiet=True,
)


def read_metrics(run_dir: str | Path) -> list[dict[str, str]]:
    with open(Path(run_dir) / "metrics.csv", newline="") as handle:
        return list(csv.DictReader(handle))


def metrics_without_wall(run_dir: str | Path) -> list[list[str]]:
    """``metrics.csv`` less its wall-time column."""
    lines = (Path(run_dir) / "metrics.csv").read_text().splitlines()
    return [line.split(",")[:-1] for line in lines]


def checkpoint_tensors(tree, prefix: str = "") -> dict:
    """Every tensor of a nested checkpoint (dicts, lists, tuples), by its path."""
    import torch

    if torch.is_tensor(tree):
        return {prefix: tree}
    items = tree.items() if isinstance(tree, dict) else enumerate(tree) if isinstance(
        tree, (list, tuple)) else ()  # fmt: skip
    found = {}
    for key, value in items:
        found.update(checkpoint_tensors(value, f"{prefix}/{key}"))
    return found


def extended_run_equals_whole(fields: dict, tmp_path: Path, short: int, total: int) -> Path:
    """Train ``fields`` for ``total`` episodes, and for ``short`` then ``--resume --episodes
    total``; assert both runs wrote the same metrics (wall time aside) and the same weights
    and learner tensors. Returns the whole run's directory."""
    import torch

    from trainers import TrainConfig
    from trainers.runs.checkpoint import load_checkpoint
    from trainers.training import resume, train

    whole = train(TrainConfig(**fields, episodes=total, out=str(tmp_path / "a"))).run_dir
    part = train(TrainConfig(**fields, episodes=short, out=str(tmp_path / "s"))).run_dir
    resume(part, episodes=total)
    assert metrics_without_wall(part) == metrics_without_wall(whole)
    expected = checkpoint_tensors(load_checkpoint(whole))
    got = checkpoint_tensors(load_checkpoint(part))
    assert expected.keys() == got.keys() and len(expected) > 10
    for key, value in expected.items():
        assert torch.equal(value, got[key]), key
    return whole


def assert_member_is_its_run(result, run_dir: Path, greedy: dict) -> None:
    """A batch member's result (``SimulationResult``) has the episodes, env steps and greedy
    result (``greedy``: the run's summary entry) of the run in ``run_dir``, and its weights
    to float rounding."""
    import torch

    rows = read_metrics(run_dir)
    assert [r.total_return for r in result.rows] == [float(r["return"]) for r in rows]
    assert [r.steps for r in result.rows] == [int(r["steps"]) for r in rows]
    assert [r.env_steps for r in result.rows] == [int(r["env_steps"]) for r in rows]
    assert result.greedy == greedy
    network = torch.load(Path(run_dir) / "checkpoint.pt", weights_only=True)["network"]
    for key, value in network.items():
        torch.testing.assert_close(result.network[key], value, rtol=1e-4, atol=1e-5)
