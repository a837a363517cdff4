"""docs/FILES.md names every field of the files a run and a reproduction write."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import pytest
import torch

from trainers import TrainConfig, train
from trainers.experiments.reproduce import reproduce
from trainers.experiments.thesis import ReproduceOptions

from .helpers import TINY

DOC = (Path(__file__).resolve().parents[2] / "docs" / "FILES.md").read_text()
NAMED = set(re.findall(r"`([a-z_0-9]+)`", DOC))


def _undocumented(keys) -> set[str]:
    return {k for k in keys if k not in NAMED}


@pytest.mark.slow
def test_every_field_of_a_runs_files_is_named_in_files_md(tmp_path):
    short = dict(episodes=2, max_steps=10, quiet=True)
    runs = [
        train(TrainConfig(map="simple_1", **short, out=str(tmp_path / "one"))),
        train(TrainConfig(map="fleet_corridor", **short, out=str(tmp_path / "fleet"))),
        train(TrainConfig(map="simple_1", agent="tabular", **short, out=str(tmp_path / "tab"))),
        train(TrainConfig(map="simple_1", engine="batched", **short, out=str(tmp_path / "b"))),
        train(TrainConfig(**{**TINY, "episodes": 12, "greedy_every": 2}, out=str(tmp_path / "g"))),
        train(
            TrainConfig.preset(
                "general",
                envs=4,
                episodes=3,
                buffer_size=50,
                batch_size=8,
                hidden=8,
                max_steps=10,
                quiet=True,
                out=str(tmp_path / "many"),
            )
        ),  # fmt: skip
    ]
    engines = []
    for run in runs:
        summary = json.loads((run.run_dir / "summary.json").read_text())
        engines.append(summary["engine"])
        assert not _undocumented(summary), run.run_dir
        for part in ("greedy", "ceiling", "optimal", "validation"):
            assert not _undocumented(summary.get(part) or {}), (run.run_dir, part)
        header = next(csv.reader((run.run_dir / "metrics.csv").open()))
        assert not _undocumented(header)
        assert not _undocumented(json.loads((run.run_dir / "config.json").read_text()))
        checkpoint = torch.load(run.run_dir / "checkpoint.pt", weights_only=False)
        assert not _undocumented(checkpoint), (run.run_dir, sorted(checkpoint))
    # each summary names the engine that ran (a tabular run used to say "pettingzoo")
    assert engines == ["pettingzoo", "pettingzoo", "tabular", "batched", "pettingzoo", "many-maps"]
    assert "selected_after_episode" in runs[4].summary["greedy"], "a greedy pick is named too"


def test_every_field_of_a_reproductions_results_is_named_in_files_md(tmp_path):
    options = ReproduceOptions(
        [1], seeds=2, episodes=2, out=tmp_path / "r", agent=TrainConfig(max_steps=10), jobs=1
    )
    results = reproduce(options, progress=lambda line: None)
    assert not _undocumented(results)
    assert not _undocumented(results["settings"])
    for experiment in results["experiments"]:
        assert not _undocumented(experiment)
        assert not _undocumented(experiment["thesis"])
    names = {p.name for p in (tmp_path / "r").iterdir()}
    for name in names:  # every file and folder of the reproduction, by its name
        assert f"`{name}`" in DOC or f"`{name}/`" in DOC, name


@pytest.mark.slow
def test_every_field_of_the_generalisation_suites_results_is_named_in_files_md(tmp_path):
    from trainers.experiments.generalisation import (
        GeneralisationOptions,
        reproduce_generalisation,
    )

    agent = TrainConfig.preset("general", envs=4, buffer_size=50, batch_size=8, hidden=8)
    options = GeneralisationOptions(
        agent, seeds=1, episodes=4, out=tmp_path / "g", jobs=1, rows=("k10",)
    )
    results = reproduce_generalisation(options, progress=lambda line: None)
    assert not _undocumented(results)
    for row in results["rows"]:
        assert not _undocumented(row)
        for run in row["runs"]:
            assert not _undocumented(run)
    for name in {p.name for p in (tmp_path / "g").iterdir()}:
        assert f"`{name}`" in DOC or f"`{name}/`" in DOC, name
