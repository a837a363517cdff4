"""What a newcomer meets first: no silent no-op, no traceback, runs that travel, runs that
extend, evaluation that says what it does."""

from __future__ import annotations

import importlib.util
import json

import pytest
import torch

from trainers import TrainConfig, train

from .helpers import TINY, metrics_without_wall, tiny_flags


@pytest.mark.slow
def test_a_run_that_never_learns_says_so_with_the_fix(tmp_path, cli):
    out = tmp_path / "r"
    code, stdout, err = cli("train", "--map", "simple_1", "--episodes", "2", "--out", out)
    assert code == 0
    lines = err.strip().splitlines()
    # before the run: too short for its schedule; after it: what that cost, each with the fix
    assert len(lines) == 2, lines
    assert "is short for this schedule" in lines[0] and "--buffer-size" in lines[0]
    assert "no learning updates" in lines[1] and "--buffer-size" in lines[1]
    assert json.loads((out / "summary.json").read_text())["updates"] == 0
    assert "2 episodes" in stdout and "0 learning updates" in stdout
    assert "settings: the thesis's" in stdout
    fits = ["--warmup-episodes", "1", "--eps-decay", "0.5"]  # a schedule 6 episodes fit
    code, stdout, err = cli("train", *tiny_flags(), *fits, "--out", tmp_path / "ok")
    assert code == 0 and "warning" not in err, "a run that learns gets no warning"


@pytest.mark.parametrize("command", [["train"], ["evaluate", "x"], ["reproduce"]])
def test_without_the_train_extra_each_command_says_what_to_install(monkeypatch, cli, command):
    real = importlib.util.find_spec

    def missing_torch(name, *args, **kwargs):
        return None if name == "torch" else real(name, *args, **kwargs)

    monkeypatch.setattr(importlib.util, "find_spec", missing_torch)
    code, _, err = cli(*command)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "needs torch" in lines[0] and "pip install -e '.[train]'" in lines[0]


def test_a_run_keeps_its_map_and_says_when_the_file_changed(tmp_path, cli, monkeypatch):
    maps = tmp_path / "maps"
    maps.mkdir()
    (maps / "mine.txt").write_text("S.P\n...\n..G\n")
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "run"
    code, _, err = cli("train", *tiny_flags()[2:], "--map", "maps/mine.txt", "--out", out)
    assert code == 0, err
    assert (out / "map.txt").read_text().splitlines()[-3:] == ["S.P", "...", "..G"]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # the relative path no longer resolves
    code, stdout, err = cli("evaluate", out)
    assert code == 0 and "of 1 piece;" in stdout and err == "", err
    monkeypatch.chdir(tmp_path)
    (maps / "mine.txt").write_text("S..\n.P.\nP.G\n")  # edited: 2 pieces now
    code, stdout, err = cli("evaluate", out)
    assert code == 0 and "of 1 piece;" in stdout, "the kept copy is what is replayed"
    assert "has changed since this run started" in err and str(out / "map.txt") in err


@pytest.mark.parametrize("engine", ["pettingzoo", "batched"])
@pytest.mark.parametrize("change", ["piece moved", "piece added", "file moved"])
@pytest.mark.slow
def test_resume_trains_and_grades_on_the_kept_map_whatever_became_of_the_file(
    tmp_path, cli, monkeypatch, engine, change
):
    """Both engines resume on the run's kept ``map.txt``: after the map file is edited (a piece
    moved, a piece added) or moved away, the resumed run ends exactly as an uninterrupted run
    on the original map, and its summary grades against that map's optimum."""
    monkeypatch.chdir(tmp_path)
    original = "S.P.\n....\n...G\n"
    (tmp_path / "mine.txt").write_text(original)
    (tmp_path / "same.txt").write_text(original)
    base = {**TINY, "engine": engine, "checkpoint_every": 2, "episodes": 4}
    base.pop("map")
    whole = train(TrainConfig(**{**base, "episodes": 8}, map="same.txt", out=str(tmp_path / "w")))
    run = train(TrainConfig(**base, map="mine.txt", out=str(tmp_path / "r"))).run_dir
    if change == "piece moved":
        (tmp_path / "mine.txt").write_text("S...\n..P.\n...G\n")
    elif change == "piece added":
        (tmp_path / "mine.txt").write_text("S.P.\n.P..\n...G\n")
    else:
        (tmp_path / "mine.txt").rename(tmp_path / "elsewhere.txt")
    code, stdout, err = cli("train", "--resume", run, "--episodes", "8")
    assert code == 0, err
    assert f"resuming {run} after episode 4, up to episode 8" in stdout
    assert ("has changed since this run started" in err) == (change != "file moved"), err
    assert metrics_without_wall(run) == metrics_without_wall(whole.run_dir)
    ours = json.loads((run / "summary.json").read_text())
    theirs = json.loads((whole.run_dir / "summary.json").read_text())
    for key in ("optimal", "ceiling", "greedy"):
        assert ours[key] == theirs[key], key


#: A QMIX fleet whose replay memory is full at the checkpoint (a fleet's team rows were once
#: taken for a 0.1.0 one-robot memory on load: KeyError 'mask').
QMIX_FLEET = dict(TINY, map="fleet_corridor", agent="qmix", max_steps=60)


@pytest.mark.parametrize("agent", ["dqn", "qmix", "tabular"])
@pytest.mark.slow
def test_resume_with_more_episodes_extends_a_finished_run_exactly(tmp_path, cli, agent):
    base = {"dqn": TINY, "qmix": QMIX_FLEET, "tabular": dict(agent="tabular", map="simple_1")}
    base = base[agent]
    base = {**base, "episodes": 8, "checkpoint_every": 3, "quiet": True}
    longer = train(TrainConfig(**{**base, "episodes": 12}, out=str(tmp_path / "long")))
    short = train(TrainConfig(**base, out=str(tmp_path / "short"))).run_dir
    code, stdout, err = cli("train", "--resume", short, "--episodes", "12")
    assert code == 0, err
    assert metrics_without_wall(short) == metrics_without_wall(longer.run_dir)
    a = torch.load(short / "checkpoint.pt", weights_only=True)
    b = torch.load(longer.run_dir / "checkpoint.pt", weights_only=True)
    key = "q_table" if agent == "tabular" else "network"
    if agent != "tabular":
        assert all(torch.equal(a[key][k], b[key][k]) for k in a[key])
    else:
        assert torch.equal(a[key], b[key])
    assert json.loads((short / "config.json").read_text())["config"]["episodes"] == 12
    code, _, err = cli("train", "--resume", short, "--episodes", "5")
    assert code == 2 and "can only extend it" in err


@pytest.mark.slow
def test_evaluate_says_greedy_repeats_offers_epsilon_and_draws_every_step(tmp_path, cli):
    from PIL import Image

    run = train(TrainConfig(**TINY, out=str(tmp_path / "r"))).run_dir
    code, stdout, _ = cli("evaluate", run, "--episodes", "3")
    assert code == 0 and "the 3 episodes are the same" in stdout
    episodes = [line for line in stdout.splitlines() if line.startswith("episode")]
    assert len(episodes) == 3 and len({e.split(":", 1)[1] for e in episodes}) == 1
    gif = tmp_path / "a.gif"
    code, stdout, _ = cli(
        "evaluate", run, "--episodes", "2", "--epsilon", "0.5", "--seed", "3", "--gif", gif,
        "--scale", "3",
    )  # fmt: skip
    assert code == 0 and "are the same" not in stdout
    steps = [int(line.split(" in ")[1].split()[0]) for line in stdout.splitlines()
             if line.startswith("episode")]  # fmt: skip
    image = Image.open(gif)
    assert image.n_frames == sum(s + 1 for s in steps), "one frame per step, every episode"
    assert image.size[0] >= 5 * 24 * 3 and image.size[1] > 5 * 24 * 3
    code, again, _ = cli("evaluate", run, "--episodes", "2", "--epsilon", "0.5", "--seed", "3")
    assert [x for x in again.splitlines() if x.startswith("episode")] == [
        x for x in stdout.splitlines() if x.startswith("episode")
    ], "seeded"
    for args, message in [
        (["--epsilon", "2"], "--epsilon must be in [0, 1]"),
        (["--scale", "0"], "--scale must be an integer from 1 to 16"),
    ]:
        code, _, err = cli("evaluate", run, *args)
        assert code == 2 and message in err


@pytest.mark.slow
def test_evaluate_can_be_watched_live_and_paced(tmp_path, cli, monkeypatch):
    """``--render human`` plays the episode in the env's own live view (here the text grid:
    no matplotlib), one frame per step; ``--render ansi --fps F`` waits 1/F s per frame."""
    import sys
    import time

    run = train(TrainConfig(**TINY, out=str(tmp_path / "r"))).run_dir
    monkeypatch.setitem(sys.modules, "matplotlib.pyplot", None)  # the text view
    code, stdout, err = cli("evaluate", run, "--render", "human")
    assert code == 0, err
    steps = int(stdout.split(" in ")[1].split()[0])
    assert stdout.count("\n\n") >= steps, "a grid per step, blank lines between"
    naps = []
    monkeypatch.setattr(time, "sleep", naps.append)
    code, stdout, _ = cli("evaluate", run, "--render", "ansi", "--fps", "8")
    assert code == 0 and naps and all(n == 1 / 8 for n in naps) and len(naps) == steps + 1
    code, _, err = cli("evaluate", run, "--fps", "0")
    assert code == 2 and "--fps must be a number in (0, 1000]" in err


def test_a_map_beyond_the_exact_solver_says_so_before_training_and_finishes(tmp_path, cli):
    """A map of 1,835,008 single-robot states (over the solver's 1,048,576): one warning
    line before any episode, then the run finishes, summary.json says the optimum is
    unknown, and evaluate and resume work on it."""
    from warehouse import generate_map
    from warehouse.maps import format_layout

    big = tmp_path / "big.txt"
    big.write_text(format_layout(generate_map(12, 12, 14, seed=2)))
    out = tmp_path / "run"
    code, stdout, err = cli("train", "--map", big, "--episodes", "2", "--max-steps", "10",
                            "--quiet", "--out", out)  # fmt: skip
    assert code == 0, err
    warnings = [line for line in err.splitlines() if "beyond" in line or "states" in line]
    assert len(warnings) == 1 and "1,835,008 single-robot states" in warnings[0]
    assert "graded without an optimum" in warnings[0]
    summary = json.loads((out / "summary.json").read_text())
    assert "1,048,576 allowed" in summary["optimal"]["unknown"] and summary["ceiling"] is None
    assert summary["greedy"]["result"] in ("failed", "partially performed")
    assert "optimum unknown" in stdout
    code, stdout, err = cli("evaluate", out)
    assert code == 0 and "optimum unknown" in stdout, err
    code, _, err = cli("train", "--resume", out, "--episodes", "3")
    assert code == 0, err


def test_every_piece_on_a_map_beyond_the_solver_is_performed_with_the_optimum_unknown():
    from warehouse import TaskResult, classify

    assert classify(True, 14, 300, 14, optimum_unknown=True) is TaskResult.PERFORMED
    assert classify(True, 3, 300, 14, optimum_unknown=True) is TaskResult.PARTIALLY
    assert classify(False, 14, 300, 14, optimum_unknown=True) is TaskResult.FAILED
    assert classify(True, 14, 300, 14, 300, optimum_unknown=True) is TaskResult.OPTIMALLY
    with pytest.raises(TypeError, match="needs min_steps"):
        classify(True, 14, 300, 14)


def test_a_refusal_found_once_the_folder_exists_leaves_nothing_behind(tmp_path, monkeypatch):
    """An engine that refuses its config after ``train`` made the run folder (here one made
    to refuse) takes the folder's files with it, so the same ``--out`` works again; a run
    that has logged episodes is kept for ``resume``."""
    import trainers.training
    from trainers import ConfigError
    from trainers.runs.rundir import RunDir

    def refuse(config, run, world, resume=None):
        assert (run.path / "config.json").exists(), "the folder was written first"
        raise ConfigError("refused once the parts were built")

    out, empty = tmp_path / "run", tmp_path / "empty"
    empty.mkdir()
    monkeypatch.setattr(trainers.training, "_run", refuse)
    for folder in (out, empty):
        with pytest.raises(ConfigError, match="refused once"):
            train(TrainConfig(**TINY, out=str(folder)))
    assert not out.exists(), "a folder it made is removed"
    assert empty.is_dir() and not any(empty.iterdir()), "a folder that was there stays, empty"
    monkeypatch.undo()
    finished = train(TrainConfig(**TINY, out=str(out))).run_dir
    before = sorted(p.name for p in finished.iterdir())
    assert (
        not RunDir(finished).undo_create() and sorted(p.name for p in finished.iterdir()) == before
    )
