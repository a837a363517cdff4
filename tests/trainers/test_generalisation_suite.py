"""``warehouse reproduce --suite generalisation`` and a small agent that generalises."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import warehouse
from trainers import TrainConfig
from trainers.config import ConfigError
from trainers.experiments.generalisation import (
    DISTRIBUTION,
    TEST_LAYOUTS,
    GeneralisationOptions,
    reproduce_generalisation,
)
from trainers.experiments.report import build_report
from trainers.heldout import evaluate_layouts, heldout_layouts
from trainers.kinds import load_agent
from trainers.training import train
from warehouse.layouts import layout_source

from .helpers import FOUR_BY_FOUR

SMALL = dict(envs=8, buffer_size=400, batch_size=32, hidden=32, hidden_layers=1)


def small_options(out, **changes) -> GeneralisationOptions:
    agent = TrainConfig.preset("general", **SMALL)
    fields = dict(agent=agent, seeds=1, episodes=24, out=out, jobs=1, rows=("k10", "unlimited"))
    return GeneralisationOptions(**{**fields, **changes})


@pytest.mark.slow
def test_the_suite_runs_resumes_and_reports(tmp_path):
    out = tmp_path / "suite"
    lines: list[str] = []
    results = reproduce_generalisation(small_options(out), progress=lines.append)
    assert lines[0] == "2 runs: 0 already finished, 2 to run"
    rows = {row["key"]: row for row in results["rows"]}
    assert set(rows) == {"k10", "unlimited"}
    assert rows["k10"]["episodes"] == rows["unlimited"]["episodes"] == 24
    assert rows["k10"]["runs"][0]["training"]["episodes"] == 10  # its ten training levels
    run = rows["k10"]["runs"][0]
    assert run["heldout"]["episodes"] == TEST_LAYOUTS
    config = json.loads((out / "runs" / "k10-seed0" / "config.json").read_text())["config"]
    assert config["layouts"] == DISTRIBUTION + ":n10"
    # the grade in results.json is the held-out evaluation of the run's own network
    network = load_agent(out / "runs" / "unlimited-seed0").network
    again = evaluate_layouts(
        network,
        TrainConfig.from_saved(
            json.loads((out / "runs" / "unlimited-seed0" / "config.json").read_text())["config"]
        ),
        layout_source(DISTRIBUTION).first(TEST_LAYOUTS, "test"),
    )
    assert rows["unlimited"]["optimal_fraction"] == again["optimal_fraction"]
    assert rows["unlimited"]["return_ratio"] == pytest.approx(again["return_ratio"])
    assert rows["k10"]["zero_shot_fits"]["simple_3"]
    assert not rows["k10"]["zero_shot_fits"]["warehouse_10x12"]  # 10x12 > 7x7
    assert (out / "figure_generalisation.png").stat().st_size > 0
    markdown = (out / "results.md").read_text()
    assert "| K = 10 | 24 |" in markdown and "| unlimited | 24 |" in markdown
    # a rerun finds both runs finished; other settings in the same folder are refused
    lines.clear()
    reproduce_generalisation(small_options(out), progress=lines.append)
    assert lines[0] == "2 runs: 2 already finished, 0 to run"
    with pytest.raises(ConfigError, match="holds a suite with other settings"):
        reproduce_generalisation(small_options(out, seeds=2), progress=lines.append)
    text = build_report([("general", out)], tmp_path / "GENERALISATION.md", title="G")
    assert "## general" in text and "reproduction/general/figure_generalisation.png" in text
    assert (tmp_path / "reproduction" / "general" / "figure_generalisation.png").exists()


@pytest.mark.slow
def test_a_small_agent_beats_a_random_policy_on_held_out_layouts(tmp_path):
    """4x4 maps with one piece and no walls, a new layout every episode: after 1,500 episodes
    the greedy policy earns more of the optimum on 100 held-out layouts than random moves."""
    config = TrainConfig(
        **FOUR_BY_FOUR,
        envs=16,
        episodes=1500,
        buffer_size=2000,
        batch_size=64,
        hidden=64,
        eps_decay=0.997,
        eps_min=0.05,
        target="hard",
        out=str(tmp_path / "run"),
    )
    run = train(config).run_dir
    test = heldout_layouts(layout_source(config.layouts), "test", 100)
    trained = evaluate_layouts(load_agent(run).network, config, test)

    class Random(torch.nn.Module):  # random values: a uniformly random action per step
        generator = torch.Generator().manual_seed(0)

        def forward(self, x):
            return torch.rand(x.shape[0], warehouse.N_ACTIONS, generator=self.generator)

    random = evaluate_layouts(Random(), config, test)
    assert trained["return_ratio"] > random["return_ratio"] + 0.5, (trained, random)
    assert trained["optimal_fraction"] > max(0.2, 2 * random["optimal_fraction"])
    assert np.isfinite(trained["return_ratio"])


@pytest.mark.slow
def test_the_suite_trains_the_supervised_ceiling_without_the_moving_pieces_row(tmp_path):
    """The representation ceiling through the suite: every row but the moving pieces' (no
    exact values there), each graded on the test layouts as the RL rows are."""
    agent = TrainConfig.preset("general", agent="supervised", buffer_size=400, batch_size=32,
                               hidden=32, hidden_layers=1, update_every=8)  # fmt: skip
    options = small_options(tmp_path / "ceiling", agent=agent, rows=None)
    assert "motion" not in [row.key for row in options.chosen_rows()]
    with pytest.raises(ConfigError, match="rows: motion moves the pieces"):
        small_options(tmp_path / "x", agent=agent, rows=("motion",)).chosen_rows()
    results = reproduce_generalisation(
        small_options(tmp_path / "ceiling", agent=agent, rows=("k10",)),
        progress=lambda line: None,
    )
    rows = {row["key"]: row for row in results["rows"]}
    assert set(rows) == {"k10"}
    assert rows["k10"]["runs"][0]["heldout"]["episodes"] == TEST_LAYOUTS
    assert load_agent(tmp_path / "ceiling" / "runs" / "k10-seed0").kind == "supervised"


@pytest.mark.slow
def test_the_suite_runs_a_curriculum_agent(tmp_path):
    """``curriculum = "plr"`` in the suite's agent settings: the row's run replays its K
    levels by PLR and is graded as any."""
    agent = TrainConfig.preset("general", **SMALL, curriculum="plr")
    options = small_options(tmp_path / "plr", agent=agent, rows=("k10",))
    results = reproduce_generalisation(options, progress=lambda line: None)
    for row in results["rows"]:
        (run,) = row["runs"]
        assert "Robust PLR" in run["levels"], run
        assert run["heldout"]["episodes"] == TEST_LAYOUTS
