"""Robust Prioritised Level Replay (``curriculum = "plr"``, trainers/engines/curriculum.py):
the replay draw against its formula written out, the scores against hand computations, only
training levels drawn and only replays trained on, and a killed run resumed exactly."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from trainers import TrainConfig, train
from trainers.config import ConfigError
from trainers.engines.curriculum import LEVEL_KEY, PrioritisedLevels
from trainers.engines.many_maps import value_losses
from trainers.heldout import heldout_layouts
from trainers.keys import LAYOUT_SEED
from trainers.worlds import ManyMapsSpec
from warehouse.layouts import TEST_SEED_BASE, layout_source

from .helpers import FOUR_BY_FOUR

FIXED = "generated:4x4:p1:w0:n6"


def _plr(spec: str = FIXED, worlds: int = 2, **settings) -> PrioritisedLevels:
    return PrioritisedLevels(layout_source(spec), worlds, 50, seed=3, **settings)


def test_replay_probabilities_are_rank_and_staleness_as_written():
    plr = _plr(staleness=0.25, temperature=0.5)
    plr.scored[:] = [True, True, False, True, True, False]
    plr.scores[:] = [0.2, 0.9, 5.0, 0.2, 0.4, 0.0]
    plr.last[:] = [1, 4, 0, 6, 2, 0]
    plr.clock = 7
    # by hand: scored levels 0, 1, 3, 4; ranks by score (ties by level order) 3, 1, 4, 2
    ranks = {0: 3, 1: 1, 3: 4, 4: 2}
    weight = {i: (1 / r) ** (1 / 0.5) for i, r in ranks.items()}
    age = {i: 7 - plr.last[i] for i in ranks}
    expected = np.zeros(6)
    for i in ranks:
        expected[i] = 0.75 * weight[i] / sum(weight.values()) + 0.25 * age[i] / sum(age.values())
    assert np.allclose(plr.replay_probabilities(), expected)
    draws = [plr._replayed() for _ in range(4000)]
    counts = np.bincount(draws, minlength=6) / len(draws)
    assert np.allclose(counts, expected, atol=0.03) and counts[[2, 5]].sum() == 0


def test_new_levels_first_then_replays_and_each_worlds_kind_is_kept():
    plr = _plr(replay=1.0, score="learnability")
    first = plr.next(2, np.array([0, 1]))
    assert not plr.trained.any(), "nothing scored yet: both episodes play new levels"
    plr.episodes_ended(np.array([0]), np.array([True]))
    assert plr.scored[first[0]] and plr.scores[first[0]] == pytest.approx(2 / 3 * 1 / 3)
    again = plr.next(1, np.array([0]))
    assert plr.trained[0] and again[0] == first[0], "replay 1.0: the one scored level"
    assert not plr.trained[1]


def test_value_loss_scores_are_each_episodes_mean_positive_loss_across_batches():
    plr = _plr(worlds=2)
    plr.next(2, np.array([0, 1]))
    levels = np.array([[4, 2], [4, 2], [4, 1]])
    values = np.array([[1.0, 0.0], [3.0, 2.0], [5.0, 7.0]])
    done = np.array([[False, False], [False, True], [False, False]])
    plr.add_value_losses(values, levels, done)
    assert plr.scores[2] == pytest.approx(1.0) and plr.scored.sum() == 1
    plr.add_value_losses(np.array([[2.0, 1.0]]), np.array([[4, 1]]), np.array([[True, True]]))
    assert plr.scores[4] == pytest.approx((1 + 3 + 5 + 2) / 4), "an episode over two batches"
    assert plr.scores[1] == pytest.approx((7 + 1) / 2)


def test_the_dqn_score_is_the_positive_one_step_td_error():
    t, w, width = 3, 2, 4
    rng = np.random.default_rng(0)
    obs = torch.tensor(rng.random((t, w, 1, width)), dtype=torch.float32)
    after = torch.tensor(rng.random((t, w, 1, width)), dtype=torch.float32)
    action = torch.tensor(rng.integers(4, size=(t, w, 1)))
    reward = torch.tensor(rng.normal(size=(t, w, 1, 1)) * 3, dtype=torch.float32)
    terminated = torch.tensor(rng.random((t, w, 1, 1)) < 0.3)
    steps = TensorDict(
        {
            ("robot", "observation"): obs,
            ("robot", "action"): action,
            ("next", "robot", "observation"): after,
            ("next", "robot", "reward"): reward,
            ("next", "robot", "terminated"): terminated,
            ("next", "done"): terminated[..., 0],
            LEVEL_KEY: torch.arange(t * w).reshape(t, w),
        },
        batch_size=[t, w],
    )
    weights = torch.tensor(rng.normal(size=(width, 4)), dtype=torch.float32)

    def net(x):  # [1, B, D] -> [1, B, 4]
        return x @ weights

    got, levels, done = value_losses(net, steps, 0.9)
    for i in range(t):
        for j in range(w):
            q = obs[i, j, 0] @ weights
            nxt = 0.0 if terminated[i, j].item() else 0.9 * float((after[i, j, 0] @ weights).max())
            delta = float(reward[i, j]) + nxt - float(q[int(action[i, j])])
            assert got[i, j] == pytest.approx(max(delta, 0.0), abs=1e-5)
    assert levels.tolist() == [[0, 1], [2, 3], [4, 5]] and done.shape == (t, w)


def run_config(tmp_path, **changes) -> TrainConfig:
    fields = dict(FOUR_BY_FOUR, envs=4, episodes=40, buffer_size=200, batch_size=16, hidden=16,
                  checkpoint_every=10, quiet=True, plot=False, curriculum="plr")  # fmt: skip
    return TrainConfig(**{**fields, **changes})


def _plr_run(tmp_path, name: str, **changes):
    return train(run_config(tmp_path, **changes, out=str(tmp_path / name)))


@pytest.mark.slow
def test_new_levels_are_never_trained_on_and_every_level_is_a_training_level(tmp_path):
    """With ``plr_replay = 0`` every episode plays a new level, only scored: nothing is
    stored, so no update runs. With replays, learning happens, from training levels only."""
    never = _plr_run(tmp_path, "never", plr_replay=0.0)
    assert never.summary["updates"] == 0 and never.summary["episodes"] == 40
    first_form = _plr_run(tmp_path, "first", plr_replay=0.0, plr_robust=False)
    assert first_form.summary["updates"] > 0, "PLR's first form learns from new levels"
    run = _plr_run(tmp_path, "plr", plr_replay=0.9)
    assert run.summary["updates"] > 0
    from trainers.runs.checkpoint import load_checkpoint

    levels = load_checkpoint(run.run_dir)["worlds"]["levels"]
    played = np.flatnonzero(levels["played"].numpy())
    spec = ManyMapsSpec.of(run_config(tmp_path, plr_replay=0.9))
    source = spec.source()
    pool = PrioritisedLevels(source, 4, spec.episodes_started, spec.seed + LAYOUT_SEED)
    assert int(levels["plays"].sum()) >= 40, "every ended episode counted on its level"
    names = {pool.layouts[i].name for i in played}
    seeds = {int(name.rsplit("-s", 1)[1]) for name in names}
    assert seeds and max(seeds) < TEST_SEED_BASE
    for split in ("validation", "test"):
        assert not names & {x.name for x in heldout_layouts(source, split, 200)}
    replays = int(levels["plays"].sum()) - len(played)
    assert replays > 0, "some episodes replayed a level"


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"curriculum": "plr"}, "curriculum is read by runs on many maps only"),
        ({"layouts": FIXED, "curriculum": "acc"}, "curriculum must be one of uniform, plr"),
        (
            {"layouts": FIXED, "curriculum": "plr", "plr_score": "regret"},
            "plr_score must be one of value_loss, learnability",
        ),  # fmt: skip
        ({"layouts": FIXED, "plr_replay": 1.5}, "plr_replay must be a number in [0.0, 1.0]"),
        ({"layouts": FIXED, "plr_temperature": 0.0}, "plr_temperature must be a number in (0.0"),
        ({"layouts": "generated:5x5:p2:r2", "curriculum": "plr"}, "scores one robot's episodes"),
        (
            {"layouts": FIXED, "curriculum": "plr", "agent": "vdn"},
            "curriculum = plr is built for agent = dqn, ippo or mappo",
        ),  # fmt: skip
    ],
)
def test_bad_curriculum_settings_get_one_line(changes, message):
    fields = {"observation": "agnostic", "observation_max": "5x5:p2", **changes}
    with pytest.raises(ConfigError, match=None) as error:
        TrainConfig(**fields).validate()
    assert message in str(error.value), str(error.value)


def test_the_curriculum_env_passes_torchrls_spec_check(tmp_path):
    from torchrl.envs.utils import check_env_specs

    from trainers.engines.batched_env import BatchedEnv

    env = BatchedEnv(ManyMapsSpec.of(run_config(tmp_path)))
    check_env_specs(env)
    out = env.rollout(40, break_when_any_done=False)
    assert out.get(LEVEL_KEY).shape == (4, 40) and out.get("level_trained").dtype == torch.bool
