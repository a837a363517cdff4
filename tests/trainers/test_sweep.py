"""A real local Ray sweep: trials, results, restart, failures, and Ray missing."""

from __future__ import annotations

import csv
import json
import os
import sys
import time
from pathlib import Path

import pytest

import warehouse.cli
from trainers import ConfigError, TrainConfig, train
from trainers.experiments.sweep import load_grid, sweep

GRID = """
map = "simple_1"
episodes = 4
buffer_size = 200
batch_size = 16
max_steps = 60
seeds = 2

[grid]
lr = [0.005, 0.01]
"""


def _grid(tmp_path, text=GRID):
    path = tmp_path / "grid.toml"
    path.write_text(text)
    return path


EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "grids"

#: Local Ray clusters are started one at a time (pytest-xdist runs this file on one worker).
pytestmark = pytest.mark.xdist_group("ray")


def test_example_grids_load():
    thesis = load_grid(EXAMPLES / "table_4_1.toml")
    assert len(thesis.trials(Path("x"))) == 960
    assert thesis.fixed["map"] == "complex_4" and thesis.fixed["vision"] == 3
    for name in ("ablation_thesis_maps.toml", "ablation_generated.toml"):
        trials = load_grid(EXAMPLES / name).trials(Path("x"))
        assert len(trials) == 8
        assert {(t.config["gamma"], t.config["updates_per_step"]) for t in trials} == {
            (0.95, 1), (0.95, 4), (0.98, 1), (0.98, 4)
        }  # fmt: skip
        # the strong preset's first form, whatever the preset is now (docs/SCIENCE.md)
        assert all(t.config["double"] and t.config["warmup_episodes"] == 100 for t in trials)
        assert {(t.config["batch_size"], t.config["lr"], t.config["target_interval"])
                for t in trials} == {(100, 0.005, 100)}  # fmt: skip
    for name in ("ablation_strong_thesis_maps.toml", "ablation_strong_generated.toml"):
        trials = load_grid(EXAMPLES / name).trials(Path("x"))
        assert len(trials) == 16  # the strong preset now: its knobs, each back to the thesis's
        knobs = {(t.config["gamma"], t.config["batch_size"], t.config["lr"]) for t in trials}
        assert knobs == {
            (g, b, lr) for g in (0.95, 0.98) for b in (100, 400) for lr in (0.005, 0.02)
        }
        assert all(TrainConfig(**t.config).target_interval == 25 for t in trials)
    import re

    from trainers.config import command_line_values
    from trainers.experiments.thesis import ReproduceOptions, agent_config
    from trainers.presets import SUITE_PRESETS

    for path in sorted(EXAMPLES.glob("*.toml")):  # every sweep grid: its trials validate
        for trial in load_grid(path).trials(Path("x"))[:4]:
            TrainConfig(**trial.config).validate()
    for path in sorted((EXAMPLES / "search").glob("*.toml")):
        # each a reproduction's --config: valid for the suite and experiments its comment names
        text = path.read_text()
        name = "fleets" if "--suite fleets" in text else "thesis"
        experiments = [int(x) for x in re.findall(r"--experiments (\d+)", text)] or None
        _, values = command_line_values(None, path, SUITE_PRESETS.get(name))
        options = ReproduceOptions(experiments, suite=name, agent=agent_config(values, path))
        options.validate()


@pytest.mark.slow
def test_a_ray_sweep_restarts_and_resumes(tmp_path, ray_address):
    out = tmp_path / "sweep"
    lines = []
    grid = load_grid(EXAMPLES / "small.toml")
    # One trial as if killed after its last checkpoint (trained here, its summary deleted), so
    # the one sweep both starts trials and resumes one: a Ray cluster costs seconds to start.
    interrupted = grid.trials(out)[0]
    train(TrainConfig(**interrupted.config))
    (Path(interrupted.config["out"]) / "summary.json").unlink()
    results = sweep(grid, out, address=ray_address, progress=lines.append)
    assert lines[0] == "4 trials: 0 finished, 1 to resume, 3 to start"
    assert sum("finished in" in line for line in lines) == 4
    assert (Path(interrupted.config["out"]) / "summary.json").exists()
    trials = sorted(p.name for p in (out / "trials").iterdir())
    assert len(trials) == 4 and all("seed" in t for t in trials)
    for name in trials:
        for file in ("config.json", "metrics.csv", "checkpoint.pt", "summary.json"):
            assert (out / "trials" / name / file).exists()
    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [float(r["lr"]) for r in rows] and len(rows) == 2
    ranks = [(float(r["optimal_rate"]), float(r["greedy_return_mean"])) for r in rows]
    assert ranks == sorted(ranks, reverse=True), "best greedy result first"
    for row in rows:
        for value in row.values():
            assert len(value) < 12, f"no float noise in the CSV: {value}"
    means = [float(r["greedy_return_mean"]) for r in rows]
    assert all(r["trials"] == "2" for r in rows)
    assert (out / "results.md").read_text().startswith("# Sweep results")
    assert (out / "results.png").read_bytes()[:4] == b"\x89PNG"
    assert results["combinations"][0]["greedy_return_mean"] == means[0]
    assert sum(line.startswith("[1/4, ") for line in lines) == 1, "trials done of total"
    assert any("ETA" in line for line in lines)

    stamps = {n: os.stat(out / "trials" / n / "summary.json").st_mtime_ns for n in trials}
    lines.clear()
    sweep(grid, out, address=ray_address, progress=lines.append)
    assert lines == ["4 trials: 4 finished, 0 to resume, 0 to start"]
    assert stamps == {
        n: os.stat(out / "trials" / n / "summary.json").st_mtime_ns for n in trials
    }, "finished trials are not rerun"

    from trainers.experiments.report import build_report

    text = build_report([("ablation", out)], tmp_path / "docs" / "SCIENCE.md", title="Science")
    table = [line for line in text.splitlines() if line.startswith("| ")]
    assert table[0] == "| lr | all |"
    for lr in (0.005, 0.01):
        summaries = [
            json.loads((out / "trials" / n / "summary.json").read_text())
            for n in trials
            if json.loads((out / "trials" / n / "config.json").read_text())["config"]["lr"] == lr
        ]
        optimal = sum(x["greedy"]["result"] == "optimally performed" for x in summaries)
        mean = sum(x["greedy"]["return"] for x in summaries) / len(summaries)
        assert f"| {lr:g} | {optimal} of 2 ({mean:.4g}) |" in table, table
        at_ceiling = sum(x["greedy"]["return"] >= x["ceiling"]["return"] for x in summaries)
        (row,) = [r for r in rows if float(r["lr"]) == lr]
        assert float(row["ceiling_rate"]) == at_ceiling / 2
    assert (tmp_path / "docs" / "reproduction" / "ablation" / "grid.json").exists()


@pytest.mark.slow
def test_a_failing_trial_is_reported_and_the_others_finish(tmp_path, ray_address):
    text = GRID.replace("lr = [0.005, 0.01]", "lr = [0.005, 1e38]").replace(
        "seeds = 2", "seeds = 1"
    )
    text = text.replace('map = "simple_1"', 'map = "simple_1"\ngamma = 1.0\ncheckpoint_every = 1')
    text = text.replace("episodes = 4", "episodes = 12")
    out = tmp_path / "sweep"
    lines = []
    results = sweep(
        load_grid(_grid(tmp_path, text)), out, address=ray_address, progress=lines.append
    )
    assert any("failed: NonFiniteLoss" in line for line in lines), lines
    assert any("finished in" in line for line in lines)
    assert len(results["failed"]) == 1 and "non-finite" in results["failed"][0]
    assert "Failed trials:" in (out / "results.md").read_text()
    status = json.loads((out / "status.json").read_text())
    assert sorted(v["status"] for v in status.values()) == ["failed", "finished"]
    from trainers.cli import sweep_exit_status

    assert sweep_exit_status(results) == 1, "a sweep with failed trials exits non-zero"
    assert sweep_exit_status({**results, "failed": []}) == 0


@pytest.mark.parametrize(
    "text, message",
    [
        ("seeds = 1\n", "needs a [grid] table"),
        ("[grid]\nlearning = [1]\n", "unknown config field 'learning'"),
        ("[grid]\nlr = []\n", "grid.lr must be a non-empty list"),
        ("[grid]\nlr = [0.1, -1.0]\n", "combination {'lr': -1.0}: lr must be a number"),
        ("lr = 0.1\n[grid]\nlr = [0.2]\n", "'lr' is both fixed and in the grid"),
        ("seeds = 0\n[grid]\nlr = [0.1]\n", "seeds must be an integer >= 1"),
        ('[grid]\nmap = ["simple_1", "nosuchmap"]\n', "{'map': 'nosuchmap'}: map: nosuchmap"),
        ('[grid]\nagent = ["dqn", "qmix"]\n', "{'agent': 'qmix'}: agent = qmix learns a team"),
    ],
)
def test_bad_grid_files(tmp_path, text, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("{", r"\{")):
        load_grid(_grid(tmp_path, text))


def test_without_ray_the_command_says_how_to_install_it(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    code = warehouse.cli.main(["sweep", str(_grid(tmp_path)), "--out", str(tmp_path / "s")])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "pip install -e '.[distributed]'" in err[0]


def test_no_cluster_at_the_address_is_one_line_and_exit_2(tmp_path, cli):
    code, _, err = cli("sweep", _grid(tmp_path), "--out", tmp_path / "s", "--address", "auto")
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert "cannot start or reach a Ray cluster at auto" in lines[0]


def test_a_cluster_that_does_not_answer_is_given_up_in_bounded_time(tmp_path, cli, monkeypatch):
    """The wait for Ray is bounded (an unreachable address once hung for 10 minutes): with a
    limit shorter than Ray takes to start, the driver is killed and the sweep says so."""
    monkeypatch.setenv("WAREHOUSE_RAY_CONNECT_S", "0.5")
    start = time.monotonic()
    code, _, err = cli(
        "sweep", _grid(tmp_path), "--out", tmp_path / "s", "--address", "127.0.0.1:1"
    )
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    # no answer within the wait, or Ray's client refusing first (token authentication, where
    # RAY_AUTH_MODE is unset): either way one line, well within the bound
    assert "cannot start or reach a Ray cluster at 127.0.0.1:1: " in lines[0]
    assert time.monotonic() - start < 30


def test_a_damaged_status_file_is_one_line_before_any_trial_runs(tmp_path, cli):
    out = tmp_path / "s"
    out.mkdir()
    for damage in ("{not json", "[1, 2]"):
        (out / "status.json").write_text(damage)
        code, _, err = cli("sweep", _grid(tmp_path), "--out", out)
        assert code == 2 and err.count("\n") == 1, err
        assert f"{out / 'status.json'}: not a sweep's status file" in err
        assert not list((out / "trials").glob("*/config.json")), "no trial started"


def test_a_driver_that_fails_under_the_work_is_one_line_and_status_1(tmp_path, cli, monkeypatch):
    """A Ray driver that stops with an error becomes ``ClusterFailure`` with the driver's last
    line (here a real driver whose task file is missing); ``warehouse sweep`` and ``warehouse
    reproduce --address`` print it as one line and exit 1 (a raylet that died under a sweep
    printed a traceback)."""
    import trainers.experiments.reproduce
    import trainers.experiments.sweep
    from trainers.experiments.ray_cluster import ClusterFailure, run_driver

    with pytest.raises(ClusterFailure, match=r"status 1: FileNotFoundError: .*ray-tasks\.json"):
        run_driver("trainers.experiments.ray_tasks", tmp_path, "127.0.0.1:1", None, print)

    def raylet_died(*args, **kwargs):
        raise ClusterFailure("the Ray driver stopped with status 1: ray.exceptions."
                             "LocalRayletDiedError: The task's local raylet died.")  # fmt: skip

    monkeypatch.setattr(trainers.experiments.sweep, "run_driver", raylet_died)
    monkeypatch.setattr(trainers.experiments.reproduce, "run_tasks", raylet_died)
    for command in (
        ["sweep", _grid(tmp_path), "--out", tmp_path / "s"],
        ["reproduce", "--experiments", "1", "--seeds", "1", "--episodes", "2", "--out",
         tmp_path / "r", "--address", "127.0.0.1:1"],
    ):  # fmt: skip
        code, _, err = cli(*command)
        errors = [line for line in err.splitlines() if line.startswith("warehouse:")]
        assert code == 1 and len(errors) == 1 and "Traceback" not in err, err  # and progress
        assert "LocalRayletDiedError" in errors[0] and "what finished is kept" in errors[0]


def test_a_private_clusters_sockets_fit_whatever_the_out_folder():
    """A private cluster keeps its files in ``out/.ray`` when Ray's sockets fit there, else in
    a short folder under the system's temporary one. Either way Ray's own check passes on its
    longest socket path: the plasma store's (with an index), in a session folder named by the
    date to the microsecond and a 7-digit pid (``ray/_private/node.py``)."""
    import datetime
    import shutil
    import tempfile

    from ray._private.utils import validate_socket_filepath

    from trainers.experiments.ray_cluster import ray_temp_dir

    when = datetime.datetime(2026, 12, 21, 17, 46, 34, 193222).strftime("%Y-%m-%d_%H-%M-%S_%f")
    session = f"session_{when}_4194304"
    base = Path(tempfile.mkdtemp(prefix="w-"))  # short: every length from here on is tried
    made = []
    try:
        inside = 0
        for extra in range(90):
            out = base / ("o" * (extra + 1))
            temp = ray_temp_dir(out)
            if temp == str((out / ".ray").resolve()):
                inside += 1
            else:
                made.append(temp)
            validate_socket_filepath(f"{temp}/{session}/sockets/plasma_store.1")
        assert inside > 0 and made, "both the sweep's own folder and the fallback were used"
    finally:
        shutil.rmtree(base)
        for temp in made:
            shutil.rmtree(temp, ignore_errors=True)


@pytest.mark.slow
def test_ctrl_c_stops_the_sweep_with_one_line_and_status_130(tmp_path):
    import signal
    import subprocess
    import tempfile
    import time

    text = GRID.replace("episodes = 4", "episodes = 200").replace("seeds = 2", "seeds = 4")
    token = Path.home() / ".ray" / "auth_token"
    had_token = token.exists()
    fallbacks = set(Path(tempfile.gettempdir()).glob("wh-ray-*"))
    process = subprocess.Popen(
        [sys.executable, "-m", "warehouse", "sweep", str(_grid(tmp_path, text)), "--out",
         str(tmp_path / "s"), "--cpus", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        # a shell that starts jobs in the background hands them SIGINT ignored; a user's
        # terminal does not: restore the default so Python turns Ctrl-C into KeyboardInterrupt
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    start = time.time()
    while not list((tmp_path / "s" / "trials").glob("*/metrics.csv")):
        assert process.poll() is None and time.time() - start < 120
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGINT)  # Ctrl-C reaches the whole foreground group
    out, err = process.communicate(timeout=120)
    assert process.returncode == 130, err
    assert err.strip().splitlines() == ["warehouse: interrupted"], err
    assert "Traceback" not in out + err
    # the private local cluster (no --address) keeps its files in the sweep, none at home
    sweep_dir = tmp_path / "s"
    from trainers.experiments.ray_cluster import MAX_RAY_TEMP

    in_sweep = len(str((sweep_dir / ".ray").resolve()).encode()) <= MAX_RAY_TEMP
    assert (sweep_dir / ".ray").is_dir() or not in_sweep
    # a short temporary folder used instead (a deep sweep folder) is gone with the cluster
    assert set(Path(tempfile.gettempdir()).glob("wh-ray-*")) <= fallbacks
    assert had_token or not token.exists(), "nothing is written under the home directory"


def test_the_sweep_driver_starts_without_torch():
    """The driver only hands trials to Ray; torch is imported by the trials, in the workers
    (a driver that imported it spent seconds of every sweep's start on it)."""
    import subprocess

    code = (
        "import sys, trainers.experiments.ray_driver, trainers.experiments.sweep\n"
        "print(sorted(m for m in ('torch', 'torchrl', 'tensordict') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
