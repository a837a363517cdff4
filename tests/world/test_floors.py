"""What the oldest admitted gymnasium and pettingzoo still give (``.ci/floors`` runs this file
in an environment with them; here it runs on the newest)."""

from __future__ import annotations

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
