"""``warehouse reproduce --suite generated``: maps nobody tuned for, and their summary."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

import warehouse
from trainers import ConfigError
from trainers.experiments.thesis import GENERATED_SEED, ReproduceOptions, generated_maps, suite


def test_the_suite_is_each_generated_map_with_vision_and_without():
    table = suite("generated", 6)
    assert list(table) == list(range(1, 13))
    names = generated_maps(6)
    for i, name in enumerate(names):
        assert (table[2 * i + 1].map, table[2 * i + 1].vision) == (name, 3)
        assert (table[2 * i + 2].map, table[2 * i + 2].vision) == (name, 0)
        rows, cols, pieces, robots, _, seed = re.fullmatch(
            r"generated-(\d+)x(\d+)-p(\d+)-r(\d+)-w([0-9.]+)-s(\d+)", name
        ).groups()
        assert int(seed) == GENERATED_SEED + i, "test maps start at seed 1000, past the tuning"
        layout = warehouse.load_map(name)  # by name, without a file
        assert layout.shape == (int(rows), int(cols)) and 5 <= layout.height <= 10
        assert 5 <= layout.width <= 10 and 1 <= layout.n_pieces == int(pieces) <= 5
        assert layout.n_robots == int(robots) == 1
        assert warehouse.solve(layout).pieces == layout.n_pieces, "solvable with every piece"
    assert generated_maps(3) == names[:3], "map i does not depend on how many are asked for"


def test_the_sizes_and_piece_counts_cover_the_stated_ranges():
    layouts = [warehouse.load_map(n) for n in generated_maps(60)]
    assert {x.height for x in layouts} == set(range(5, 11))
    assert {x.width for x in layouts} == set(range(5, 11))
    assert {x.n_pieces for x in layouts} == set(range(1, 6))


def test_generated_names_load_and_names_that_are_not_refuse():
    layout = warehouse.generate_map(6, 7, 2, walls=0.1, seed=5)
    again = warehouse.load_map(layout.name)
    assert again.rows == layout.rows and again.name == layout.name
    with pytest.raises(warehouse.MapError, match="the generator calls it"):
        warehouse.load_map(layout.name.replace("w0.1", "w0.10"))
    with pytest.raises(warehouse.MapError, match="not a map the generator can make"):
        warehouse.load_map("generated-1x9-p2-r1-w0.2-s0")


def test_maps_is_for_the_generated_suite_only(cli, tmp_path):
    with pytest.raises(ConfigError, match="maps is for the generated suite"):
        ReproduceOptions(suite="thesis", maps=3).validate()
    with pytest.raises(ConfigError, match="maps must be an integer >= 1"):
        ReproduceOptions(suite="generated", maps=0).validate()
    code, _, err = cli("reproduce", "--maps", "3", "--out", tmp_path / "r")
    assert code == 2 and "maps is for the generated suite" in err
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_a_generated_reproduction_reports_fractions_from_its_simulations(tmp_path, cli):
    out = tmp_path / "g"
    code, stdout, err = cli("reproduce", "--suite", "generated", "--maps", "2", "--seeds", "2",
                            "--episodes", "3", "--jobs", "1", "--out", out)  # fmt: skip
    assert code == 0, err
    results = json.loads((out / "results.json").read_text())
    assert [x["id"] for x in results["experiments"]] == [1, 2, 3, 4]
    sims = {
        (e, s): json.loads((out / "simulations" / f"exp{e}-seed{s}.json").read_text())
        for e in range(1, 5)
        for s in range(2)
    }
    for vision, ids in ((3, (1, 3)), (0, (2, 4))):
        optimal = sum(sims[e, s]["greedy"]["result"] == "optimally performed"
                      for e in ids for s in range(2))  # fmt: skip
        fractions = [
            np.mean([sims[e, s]["greedy"]["return"] for s in range(2)])
            / warehouse.solve(suite("generated", 2)[e].map).total_return
            for e in ids
        ]
        label = "3x3" if vision else "none"
        row = next(line for line in stdout.splitlines() if line.startswith(f"| {label} | 2 |"))
        assert f"| {optimal} of 4 (" in row
        assert f"| {np.mean(fractions):.3f} |" in row
    assert "Settings: the thesis's." in stdout
    for name in ("results.md", "figure_returns.png", "figure_epsilon.png"):
        assert (out / name).exists()
    code, again, _ = cli("reproduce", "--suite", "generated", "--maps", "2", "--seeds", "2",
                         "--episodes", "3", "--jobs", "1", "--out", out)  # fmt: skip
    assert code == 0 and "8 already finished, 0 to run" in again
    assert again.split("\n", 1)[1] == stdout.split("\n", 1)[1], "the same table from the files"
