"""The episode runner over several envs in lockstep plays each env's own episode."""

from __future__ import annotations

import hashlib

import pytest

import warehouse
from warehouse.episodes import run_episode, run_episodes


class Recording:
    """A policy that acts on what one env showed it alone (each observation's bytes and the
    step, hashed) and records every env's observations, step by step."""

    def __init__(self):
        self.seen: dict[int, list[bytes]] = {}

    def __call__(self, env, observations: dict) -> dict:
        seen = self.seen.setdefault(id(env), [])
        actions = {}
        for a, o in observations.items():
            seen.append(a.encode() + o.tobytes())
            digest = hashlib.sha1(seen[-1] + len(seen).to_bytes(4, "little")).digest()
            actions[a] = digest[0] % warehouse.N_ACTIONS
        return actions

    def trajectories(self, envs) -> list[list[bytes]]:
        return [self.seen[id(env)] for env in envs]


def _worlds():
    return [
        warehouse.parallel_env(map="simple_1", max_steps=60),
        warehouse.parallel_env(map="simple_3", vision=3, max_steps=40),
        warehouse.parallel_env(map="fleet_corridor", max_steps=50),
        warehouse.parallel_env(map="complex_2", max_steps=80, piece_motion=0.3),
        warehouse.parallel_env(map="simple_1", max_steps=7),
    ]


def test_each_env_of_a_lockstep_run_plays_the_episode_it_plays_alone():
    calls, lockstep, apart = [], Recording(), Recording()

    def many(envs, observations):
        calls.append(len(envs))
        assert len(envs) == len(observations)
        return [lockstep(env, obs) for env, obs in zip(envs, observations)]

    seeds = [0, 1, 2, 3, 4]
    worlds, others = _worlds(), _worlds()
    together = run_episodes(worlds, many, seeds)
    alone = [run_episode(env, apart, seed=s) for env, s in zip(others, seeds)]
    assert together == alone
    assert lockstep.trajectories(worlds) == apart.trajectories(others), "step by step"
    assert calls[0] == 5 and calls[-1] < 5, "finished envs are no longer asked"
    assert len(calls) == max(e.steps for e in alone), "one policy call per step for all"
    assert len({e.steps for e in alone}) > 1, "the envs end at different steps"
    assert any(e.pieces or any(e.reached) for e in alone), "some pieces or the goal reached"
    # the moving pieces follow each env's own seed: another seed, another episode
    other, moved = Recording(), _worlds()[3]
    run_episode(moved, other, seed=5)
    assert other.trajectories([moved]) != apart.trajectories([others[3]])


def test_lockstep_needs_a_seed_per_env():
    with pytest.raises(ValueError, match="2 envs but 1 seeds"):
        run_episodes(_worlds()[:2], lambda envs, obs: [], [0])
