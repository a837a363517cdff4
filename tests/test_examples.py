"""Every example runs as a user runs it."""

from __future__ import annotations

import importlib.util
import os
import re
import runpy
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def run_example(script: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    # One torch thread: the examples' networks are tiny, and on a busy 2-core machine a
    # second thread makes each call many times slower instead of faster.
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    out = subprocess.run(
        [sys.executable, str(EXAMPLES / script), *args],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=cwd,
        env=env,
    )
    assert out.returncode == 0, out.stderr
    return out


def run_example_here(script: str, *args: str, cwd: Path, monkeypatch, capsys) -> str:
    """Run ``script`` as ``__main__`` in this interpreter, with its own ``sys.argv`` and
    working directory; returns its stdout. The library examples run this way: this process
    has torch, TorchRL and SB3 imported already, and a fresh interpreter spends 4-5 s of CPU
    importing them again for each script."""
    monkeypatch.chdir(cwd)
    monkeypatch.setattr(sys, "argv", [str(EXAMPLES / script), *args])
    try:
        runpy.run_path(str(EXAMPLES / script), run_name="__main__")
    except SystemExit as stop:  # argparse or the script itself
        assert stop.code in (0, None), capsys.readouterr().err
    return capsys.readouterr().out


@pytest.mark.parametrize(
    "script, expected",
    [
        ("quickstart.py", "observation width: 32"),
        ("fleet.py", "returns:"),
        ("gymnasium_view.py", "replayed optimal return 774, terminated=True"),
    ],
)
@pytest.mark.slow
def test_example_runs(script, expected, tmp_path):
    assert expected in run_example(script, cwd=tmp_path).stdout


R = r"-?\d+(\.\d+)?"

# The library examples (the ``examples`` and ``train`` extras), each on a budget too small to
# learn: they check that the wiring runs end to end and what the last line says. The budgets
# they are meant for, and what those reach, are in each script's docstring.
# examples/benchmarl_task.py needs its own venv (examples/README.md) and is not run here.
LIBRARY_EXAMPLES = [
    ("sb3_dqn.py", ["--steps", "200"], "stable_baselines3", rf"greedy return {R}, optimum 188"),
    (
        "sb3_ppo.py",
        ["--steps", "1", "--n-steps", "64"],
        "stable_baselines3",
        rf"greedy return {R}, optimum 188",
    ),
    (
        "sb3_vector.py",
        ["--steps", "1", "--n-steps", "32"],
        "stable_baselines3",
        rf"greedy return {R}, optimum 188",
    ),
    (
        "supersuit_ppo_fleet.py",
        ["--steps", "1", "--n-steps", "32", "--max-steps", "50"],
        "supersuit",
        rf"greedy team return {R} \(robot_0 {R}, robot_1 {R}\), team optimum 776",
    ),
    (
        "ppo_vector.py",
        ["--total-steps", "2048", "--num-envs", "8", "--num-steps", "32", "--eval-episodes", "4"],
        "torch",
        r"held-out: optimally performed \d of 4, all pieces delivered \d of 4, return / "
        rf"optimum {R}",
    ),
    (
        "torchrl_mappo.py",
        ["--iters", "1", "--frames-per-batch", "100", "--critic", "world"],
        "torchrl",
        rf"greedy team return {R}, team optimum 773",
    ),
    (
        "torchrl_qmix_vdn.py",
        ["--iters", "1", "--frames-per-batch", "100", "--state", "world"],
        "torchrl",
        rf"greedy team return {R}, team optimum 773",
    ),
    (
        "torchrl_iql.py",
        ["--iters", "1", "--frames-per-batch", "100"],
        "torchrl",
        rf"greedy team return {R}, team optimum 776",
    ),
]


@pytest.mark.parametrize(
    "script, args, needs, last_line", LIBRARY_EXAMPLES, ids=[e[0] for e in LIBRARY_EXAMPLES]
)
@pytest.mark.slow
def test_library_example_runs(script, args, needs, last_line, tmp_path, monkeypatch, capsys):
    if importlib.util.find_spec(needs) is None:
        pytest.skip(f"{needs} is not installed (pip install -e '.[dev]')")
    out = run_example_here(script, *args, cwd=tmp_path, monkeypatch=monkeypatch, capsys=capsys)
    lines = out.strip().splitlines()
    assert lines and re.fullmatch(last_line, lines[-1]), lines[-1:]


def test_the_sb3_adapter_equals_sb3s_own_vec_env_over_the_single_env():
    """``examples/sb3_vector.py``'s ``WarehouseVecEnv`` steps as SB3's ``DummyVecEnv`` over
    ``PieceCollectEnv`` does: observations, rewards, dones, terminal observations and
    time-limit flags, through resets, on a new layout every episode."""
    pytest.importorskip("stable_baselines3")
    import numpy as np
    from stable_baselines3.common.vec_env import DummyVecEnv

    import warehouse

    spec = importlib.util.spec_from_file_location("sb3_vector", EXAMPLES / "sb3_vector.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    kwargs = dict(layouts="generated:5-6x5-6:p1-2:w0.2:n32", max_steps=12)
    ours = module.WarehouseVecEnv(4, **kwargs)
    theirs = DummyVecEnv([lambda: warehouse.PieceCollectEnv(**kwargs) for _ in range(4)])
    ours.seed(3)
    theirs.seed(3)
    assert np.array_equal(ours.reset(), theirs.reset())
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(60):
        actions = rng.integers(0, 4, 4)
        a, b = ours.step(actions), theirs.step(actions)
        for x, y in zip(a[:3], b[:3]):
            assert np.array_equal(x, y)
        for info_a, info_b in zip(a[3], b[3]):
            assert ("terminal_observation" in info_a) == ("terminal_observation" in info_b)
            if "terminal_observation" in info_b:
                last_a, last_b = info_a["terminal_observation"], info_b["terminal_observation"]
                assert np.array_equal(last_a, last_b)
                assert info_a["TimeLimit.truncated"] == info_b["TimeLimit.truncated"]
        ends += int(a[2].sum())
    assert ends > 4


@pytest.mark.parametrize(
    "path",
    sorted((Path(__file__).resolve().parents[1] / "examples" / "configs").glob("*.toml")),
    ids=lambda p: p.name,
)
def test_example_config_files_load_into_a_fleet_qmix_config(path):
    """Every config file in examples/configs/ loads into a valid config holding the file's
    own values (its ``[world]`` table's too): a file that names its agent as it is, the others
    under the fleets preset, as the fleets suite's --config reads them, as QMIX's."""
    import tomllib

    from trainers import TrainConfig
    from trainers.config import command_line_values, flatten_world

    written = flatten_world(tomllib.loads(path.read_text()), path)
    assert written, path
    _, values = command_line_values(None, path, "fleets")
    if "agent" not in written:
        values = {**values, "agent": "qmix", "map": "fleet_3"}
    config = TrainConfig(**values).validate()
    for field, value in written.items():
        if field != "preset":
            assert getattr(config, field) == value, field
