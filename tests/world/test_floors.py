"""What the oldest admitted gymnasium and pettingzoo still give (``.ci/floors`` runs this file
in an environment with them, its CleanRL-style example test after torch joins it; here it
runs on the newest)."""

from __future__ import annotations

import re
import runpy
import sys
from pathlib import Path

import gymnasium
import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test

import warehouse


def test_the_envs_work_on_this_gymnasium_and_pettingzoo():
    env = gymnasium.make("warehouse:warehouse/simple_3-v2")  # as CleanRL's --env-id takes it
    obs, _ = env.reset(seed=0)
    assert obs.shape == (32,)
    check_env(gymnasium.make(warehouse.ENV_ID, layouts="generated:5x5:p1-2").unwrapped)
    parallel_api_test(warehouse.parallel_env(map="fleet_3"), num_cycles=100)


def test_the_vector_env_says_what_it_needs():
    if hasattr(gymnasium.vector, "AutoresetMode"):
        assert warehouse.vector_env(2).num_envs == 2
    else:
        with pytest.raises(ImportError, match="gymnasium >= 1.1"):
            warehouse.vector_env(2)


@pytest.mark.slow
def test_the_cleanrl_style_example_runs_on_this_gymnasium(tmp_path, monkeypatch, capsys):
    """``examples/ppo_vector.py`` end to end, as a CleanRL user at CleanRL's pin (gymnasium
    0.29: Gymnasium's ``SyncVectorEnv`` over the single env) or on the newest (the vector env)
    runs it; a budget too small to learn, the held-out grade read from its last line."""
    script = Path(__file__).resolve().parents[2] / "examples" / "ppo_vector.py"
    args = ["--total-steps", "2048", "--num-envs", "4", "--num-steps", "32"]
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "argv", [str(script), *args, "--eval-episodes", "3"])
    names = runpy.run_path(str(script), run_name="__main__")
    assert names["NEXT_STEP_AUTORESET"] == hasattr(gymnasium.vector, "AutoresetMode")
    last = capsys.readouterr().out.strip().splitlines()[-1]
    pattern = r"held-out: optimally performed \d of 3, all pieces delivered \d of 3, .*"
    assert re.fullmatch(pattern, last), last
